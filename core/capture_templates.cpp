#include "core/capture_templates.hpp"

#include <algorithm>
#include <cmath>

namespace digiteyes {

int topLinkAt(const std::vector<LinkWarp>& warps, const std::vector<int>& order,
              const Eigen::Vector2d& w, double ramp_px) {
  for (int j : order) {
    const LinkWarp& W = warps[j];
    if (!W.valid) continue;
    if (w.x() < W.bbox.x || w.y() < W.bbox.y || w.x() >= W.bbox.br().x || w.y() >= W.bbox.br().y) continue;
    const double d = insideDistance(W.poly, w);  // signedDistance's d where inside
    if (d >= 0 && 0.5 + d / ramp_px > 0.5) return j;
  }
  return -1;
}

namespace {

float bilinear(const cv::Mat& img, double x, double y, bool& ok) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  ok = x0 >= 0 && y0 >= 0 && x0 + 1 < img.cols && y0 + 1 < img.rows;
  if (!ok) return 0.f;
  const double ax = x - x0, ay = y - y0;
  const float* r0 = img.ptr<float>(y0) + x0;
  const float* r1 = img.ptr<float>(y0 + 1) + x0;
  return float((r0[0] * (1 - ax) + r0[1] * ax) * (1 - ay) + (r1[0] * (1 - ax) + r1[1] * ax) * ay);
}

// Unknown texels take the mean of their known (or already filled) 8-neighbours,
// ring by ring outward from the captured region: each ring is the unknown
// texels next to the known ones, valued from those only, then known itself.
// The ring is kept as a list (the next one: the unknown neighbours of the
// texels just filled), so a pass costs its ring, not the whole template.
void fillUnknown(cv::Mat& value, const cv::Mat& valid) {
  cv::Mat known = valid.clone();
  cv::Mat queued = valid.clone();  // known, or in the ring being built
  std::vector<cv::Point> ring, next;
  auto enqueueNeighbours = [&](int r, int c, std::vector<cv::Point>& out) {
    for (int dr = -1; dr <= 1; ++dr)
      for (int dc = -1; dc <= 1; ++dc) {
        const int rr = r + dr, cc = c + dc;
        if (rr < 0 || cc < 0 || rr >= value.rows || cc >= value.cols || queued.at<uchar>(rr, cc)) continue;
        queued.at<uchar>(rr, cc) = 1;
        out.emplace_back(cc, rr);
      }
  };
  for (int r = 0; r < value.rows; ++r)
    for (int c = 0; c < value.cols; ++c)
      if (known.at<uchar>(r, c)) enqueueNeighbours(r, c, ring);
  while (!ring.empty()) {
    for (const cv::Point& p : ring) {
      double sum = 0;
      int cnt = 0;
      for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc) {
          const int rr = p.y + dr, cc = p.x + dc;
          if (rr < 0 || cc < 0 || rr >= value.rows || cc >= value.cols || !known.at<uchar>(rr, cc)) continue;
          sum += value.at<float>(rr, cc);
          ++cnt;
        }
      value.at<float>(p.y, p.x) = float(sum / cnt);  // cnt >= 1: the ring touches the known texels
    }
    next.clear();
    for (const cv::Point& p : ring) known.at<uchar>(p.y, p.x) = 1;
    for (const cv::Point& p : ring) enqueueNeighbours(p.y, p.x, next);
    ring.swap(next);
  }
}

}  // namespace

void captureLevel(const HandModel& model, const Camera& cam, const HandState& state, Deformation mode,
                  const cv::Mat& log_image, const std::vector<int>& order, double ramp_px,
                  const CaptureConfig& cfg, TemplateLevel& level, const std::vector<bool>* only_links,
                  const std::vector<double>* plane_z_mm) {
  const std::vector<LinkWarp> warps = computeWarps(model, cam, state, mode, ramp_px, plane_z_mm);
  const Pose pose = forwardKinematics(model, state);
  if (level.views.size() != model.links.size()) level.views.resize(model.links.size());
  // The links before each in the order (those that can hide it): a texel of j
  // is hidden where the first link of the order over it comes before j, that
  // is where one of these is over it (topLinkAt's answer, without the links
  // behind j).
  std::vector<std::vector<int>> in_front(model.links.size());
  for (size_t jj = 0; jj < model.links.size(); ++jj) {
    const auto at = std::find(order.begin(), order.end(), static_cast<int>(jj));
    in_front[jj].assign(order.begin(), at);
  }
  for (size_t jj = 0; jj < model.links.size(); ++jj) {
    const int j = static_cast<int>(jj);
    if (only_links && !(*only_links)[jj]) continue;
    const Link& l = model.links[j];
    LinkTemplate t;
    t.link = j;
    Eigen::Vector2d lo = l.boundary[0], hi = l.boundary[0];
    for (const auto& b : l.boundary) lo = lo.cwiseMin(b), hi = hi.cwiseMax(b);
    const Eigen::Vector3d centre = pose.camera_T_link[j] * Eigen::Vector3d((lo.x() + hi.x()) / 2, (lo.y() + hi.y()) / 2, 0);
    t.view_dir_link = pose.camera_T_link[j].linear().transpose() * centre.normalized();
    if (!warps[j].valid || centre.z() <= 1) {
      // Not capturable from this view: an all-unknown template keeps indices aligned.
      t.texel_mm = 1;
      t.value = cv::Mat::zeros(2, 2, CV_32F);
      t.valid = cv::Mat::zeros(2, 2, CV_8U);
      level.views[j].push_back(t);
      continue;
    }
    // Texel size: texel_px image pixels at the link's depth, from the local scale of f.
    Eigen::Matrix2d dfds = warps[j].dfds((lo + hi) / 2);
    double px_per_mm = std::sqrt(std::max(std::abs(dfds.determinant()), 1e-6));
    px_per_mm = std::max(px_per_mm, dfds.colwise().norm().maxCoeff() * 0.5);
    t.texel_mm = cfg.texel_px / px_per_mm;
    const double margin_mm = (cfg.margin_px + ramp_px) / px_per_mm;
    t.origin_uv = lo - Eigen::Vector2d(margin_mm, margin_mm);
    const int cols = static_cast<int>(std::ceil((hi.x() - lo.x() + 2 * margin_mm) / t.texel_mm)) + 2;
    const int rows = static_cast<int>(std::ceil((hi.y() - lo.y() + 2 * margin_mm) / t.texel_mm)) + 2;
    t.value = cv::Mat::zeros(rows, cols, CV_32F);
    t.valid = cv::Mat::zeros(rows, cols, CV_8U);
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        Eigen::Vector2d s = t.origin_uv + t.texel_mm * Eigen::Vector2d(c, r);
        Eigen::Vector2d w = warps[j].toImage(s);
        bool ok = false;
        float v = bilinear(log_image, w.x(), w.y(), ok);
        if (!ok) continue;
        // Hidden by a link in front of j at capture: unknown.
        if (topLinkAt(warps, in_front[jj], w, ramp_px) >= 0) continue;
        t.value.at<float>(r, c) = v;
        t.valid.at<uchar>(r, c) = 1;
      }
    fillUnknown(t.value, t.valid);
    level.views[j].push_back(t);
  }
}

}  // namespace digiteyes
