// MediaPipe Hands' pre- and post-processing (see palm_decode.hpp).
#include "core/detect/palm_decode.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace digiteyes::detect {

const std::vector<Anchor>& palmAnchors() {
  static const std::vector<Anchor> anchors = [] {
    std::vector<Anchor> a;
    // (stride, anchors per cell): the three stride-16 layers of MediaPipe's
    // options share one feature map, 2 anchors each.
    const std::pair<int, int> layers[] = {{8, 2}, {16, 6}};
    for (const auto& [stride, per_cell] : layers) {
      const int n = 128 / stride;
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x)
          for (int k = 0; k < per_cell; ++k)
            a.push_back({(static_cast<float>(x) + 0.5f) / static_cast<float>(n),
                         (static_cast<float>(y) + 0.5f) / static_cast<float>(n)});
    }
    return a;
  }();
  return anchors;
}

Letterbox Letterbox::fit(int width, int height, int size) {
  Letterbox lb;
  lb.size = size;
  lb.scale = static_cast<double>(size) / std::max(width, height);
  lb.pad_x = 0.5 * (size - width * lb.scale);
  lb.pad_y = 0.5 * (size - height * lb.scale);
  return lb;
}

cv::Mat Letterbox::imageToInput() const {
  // Continuous: u = s x + pad; indices are continuous minus 0.5 on both sides.
  cv::Mat m = (cv::Mat_<double>(2, 3) << scale, 0, pad_x + 0.5 * scale - 0.5, 0, scale, pad_y + 0.5 * scale - 0.5);
  return m;
}

std::vector<Palm> decodePalms(const float* logits, const float* boxes, int n, const Letterbox& lb,
                              float min_score) {
  const auto& anchors = palmAnchors();
  std::vector<Palm> out;
  const int count = std::min<int>(n, static_cast<int>(anchors.size()));
  const double s = lb.size;
  for (int i = 0; i < count; ++i) {
    const float logit = std::clamp(logits[i], -100.0f, 100.0f);
    if (!std::isfinite(logit)) continue;
    const float score = 1.0f / (1.0f + std::exp(-logit));
    if (score < min_score) continue;
    const float* b = boxes + 18 * static_cast<size_t>(i);
    bool finite = true;
    for (int k = 0; k < 18; ++k) finite = finite && std::isfinite(b[k]);
    if (!finite) continue;
    const Eigen::Vector2d a(anchors[i].cx * s, anchors[i].cy * s);  // anchor centre, input pixels
    Palm p;
    p.score = score;
    p.center = lb.toImage(a + Eigen::Vector2d(b[0], b[1]));
    p.width = b[2] / lb.scale;
    p.height = b[3] / lb.scale;
    if (!(p.width > 0 && p.height > 0)) continue;
    for (int k = 0; k < 7; ++k) p.keypoints[k] = lb.toImage(a + Eigen::Vector2d(b[4 + 2 * k], b[5 + 2 * k]));
    out.push_back(p);
  }
  return out;
}

double boxIou(const Palm& a, const Palm& b) {
  const double ax0 = a.center.x() - a.width / 2, ax1 = a.center.x() + a.width / 2;
  const double ay0 = a.center.y() - a.height / 2, ay1 = a.center.y() + a.height / 2;
  const double bx0 = b.center.x() - b.width / 2, bx1 = b.center.x() + b.width / 2;
  const double by0 = b.center.y() - b.height / 2, by1 = b.center.y() + b.height / 2;
  const double iw = std::max(0.0, std::min(ax1, bx1) - std::max(ax0, bx0));
  const double ih = std::max(0.0, std::min(ay1, by1) - std::max(ay0, by0));
  const double inter = iw * ih;
  const double uni = a.width * a.height + b.width * b.height - inter;
  return uni > 0 ? inter / uni : 0;
}

std::vector<Palm> weightedNms(std::vector<Palm> palms, float iou) {
  std::stable_sort(palms.begin(), palms.end(), [](const Palm& a, const Palm& b) { return a.score > b.score; });
  std::vector<Palm> kept;
  std::vector<bool> used(palms.size(), false);
  for (size_t i = 0; i < palms.size(); ++i) {
    if (used[i]) continue;
    const Palm& best = palms[i];
    double wsum = 0;
    Eigen::Vector2d c(0, 0);
    double w = 0, h = 0;
    std::array<Eigen::Vector2d, 7> kp;
    kp.fill(Eigen::Vector2d::Zero());
    for (size_t j = i; j < palms.size(); ++j) {
      if (used[j]) continue;
      if (j != i && boxIou(best, palms[j]) <= iou) continue;
      used[j] = true;
      const double sw = palms[j].score;
      wsum += sw;
      c += sw * palms[j].center;
      w += sw * palms[j].width;
      h += sw * palms[j].height;
      for (int k = 0; k < 7; ++k) kp[k] += sw * palms[j].keypoints[k];
    }
    Palm m = best;
    m.center = c / wsum;
    m.width = w / wsum;
    m.height = h / wsum;
    for (int k = 0; k < 7; ++k) m.keypoints[k] = kp[k] / wsum;
    kept.push_back(m);
  }
  return kept;
}

namespace {
double normaliseRadians(double a) {
  const double two_pi = 2 * std::numbers::pi;
  return a - two_pi * std::floor((a + std::numbers::pi) / two_pi);
}

// MediaPipe's RectTransformationCalculator on a rect in pixels.
HandRect transformRect(HandRect r, double scale, double shift_y) {
  const double c = std::cos(r.rotation), s = std::sin(r.rotation);
  r.center += Eigen::Vector2d(-r.height * shift_y * s, r.height * shift_y * c);
  const double side = std::max(r.width, r.height) * scale;
  r.width = r.height = side;
  return r;
}
}  // namespace

double handRotation(const Eigen::Vector2d& from, const Eigen::Vector2d& to) {
  return normaliseRadians(std::numbers::pi / 2 - std::atan2(-(to.y() - from.y()), to.x() - from.x()));
}

HandRect rectFromPalm(const Palm& palm) {
  HandRect r;
  r.center = palm.center;
  r.width = palm.width;
  r.height = palm.height;
  r.rotation = handRotation(palm.keypoints[0], palm.keypoints[2]);
  return transformRect(r, 2.6, -0.5);
}

HandRect rectFromLandmarks(const std::array<Eigen::Vector2d, 21>& lm) {
  // The palm and finger-base landmarks (MediaPipe's partial set).
  static constexpr int kSubset[] = {0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18};
  const Eigen::Vector2d axis_end = 0.5 * (0.5 * (lm[5] + lm[13]) + lm[9]);
  HandRect r;
  r.rotation = handRotation(lm[0], axis_end);
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  for (int i : kSubset) {
    lo = lo.cwiseMin(lm[i]);
    hi = hi.cwiseMax(lm[i]);
  }
  const Eigen::Vector2d aligned_center = 0.5 * (lo + hi);
  const double rc = std::cos(-r.rotation), rs = std::sin(-r.rotation);
  Eigen::Vector2d plo(1e300, 1e300), phi(-1e300, -1e300);
  for (int i : kSubset) {
    const Eigen::Vector2d d = lm[i] - aligned_center;
    const Eigen::Vector2d p(d.x() * rc - d.y() * rs, d.x() * rs + d.y() * rc);
    plo = plo.cwiseMin(p);
    phi = phi.cwiseMax(p);
  }
  const Eigen::Vector2d pc = 0.5 * (plo + phi);
  const double c = std::cos(r.rotation), s = std::sin(r.rotation);
  r.center = aligned_center + Eigen::Vector2d(pc.x() * c - pc.y() * s, pc.x() * s + pc.y() * c);
  r.width = phi.x() - plo.x();
  r.height = phi.y() - plo.y();
  return transformRect(r, 2.0, -0.1);
}

Eigen::Vector2d cropPointToImage(const HandRect& r, int size, const Eigen::Vector2d& crop_px) {
  const double c = std::cos(r.rotation), s = std::sin(r.rotation);
  const Eigen::Vector2d p((crop_px.x() / size - 0.5) * r.width, (crop_px.y() / size - 0.5) * r.height);
  return r.center + Eigen::Vector2d(p.x() * c - p.y() * s, p.x() * s + p.y() * c);
}

cv::Mat cropToImage(const HandRect& r, int size) {
  // Continuous image = center + R diag(w/size, h/size) (u - size/2), u = index + 0.5;
  // image index = continuous - 0.5.
  const double c = std::cos(r.rotation), s = std::sin(r.rotation);
  const double kx = r.width / size, ky = r.height / size;
  const double a = c * kx, b = -s * ky, d = s * kx, e = c * ky;
  const double u0 = 0.5 - size / 2.0;  // index 0 -> u - size/2
  const double tx = r.center.x() + a * u0 + b * u0 - 0.5;
  const double ty = r.center.y() + d * u0 + e * u0 - 0.5;
  return (cv::Mat_<double>(2, 3) << a, b, tx, d, e, ty);
}

}  // namespace digiteyes::detect
