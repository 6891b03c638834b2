#include "core/align_refine.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/kinematics.hpp"
#include "core/warp.hpp"

namespace digiteyes {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr float kLogRatioClip = 3.0f;  // a pixel's colour evidence, nats, either way
constexpr int kBinShift = 4;           // 16 bins per channel
constexpr int kBins = 256 >> kBinShift;
constexpr double kChamferTruncPx =
    8;  // an outline pixel farther than this from an edge costs the most

// The palm's move in the image: its centre's pixel offset (full-resolution
// px), a turn about the viewing ray through it (rad) and log of the image
// scale (the depth divided by exp of it).
struct PalmMove {
  double dx = 0, dy = 0, rot = 0, log_scale = 0;
};

// The palm centre: its template outline's mean, on the palm's plane.
Eigen::Vector3d palmCentreLink(const HandModel& model) {
  const Link& palm = model.links[0];
  Eigen::Vector2d c(0, palm.length_mm * 0.5);
  if (!palm.boundary.empty()) {
    c.setZero();
    for (const auto& p : palm.boundary) c += p;
    c /= double(palm.boundary.size());
  }
  return {c.x(), c.y(), 0};
}

HandState movePalm(const HandModel& model, const Camera& cam, const HandState& rough,
                   const PalmMove& m) {
  const Eigen::Vector3d c_link = palmCentreLink(model);
  const Eigen::Matrix3d R0 = rough.camera_R_palm.toRotationMatrix();
  const Eigen::Vector3d P0 = R0 * c_link + rough.camera_t_palm_mm;
  const Eigen::Vector2d px0 = cam.project(P0);
  const double z1 = P0.z() / std::exp(m.log_scale);
  const Eigen::Vector3d P1 = cam.unproject(px0 + Eigen::Vector2d(m.dx, m.dy)) * z1;
  const Eigen::Matrix3d R1 = Eigen::AngleAxisd(m.rot, P1.normalized()).toRotationMatrix() * R0;
  HandState s = rough;
  s.camera_R_palm = Eigen::Quaterniond(R1).normalized();
  s.camera_t_palm_mm = P1 - R1 * c_link;
  return s;
}

// The frame around the rough pose at one resolution: colour log-ratio map,
// edge distances, and the silhouette of a pose rasterised into it.
class Scorer {
 public:
  Scorer(const HandModel& model, const Camera& camera, const cv::Mat& bgr, cv::Rect roi,
         double scale, double edge_weight)
      : model_(model), camera_(camera), roi_(roi), scale_(scale), edge_weight_(edge_weight) {
    pinhole_ = camera;
    pinhole_.k1 = pinhole_.k2 = pinhole_.p1 = pinhole_.p2 = pinhole_.k3 = 0;
    cv::Mat crop = bgr(roi);
    if (scale_ != 1.0)
      cv::resize(crop, image_, cv::Size(), scale_, scale_, cv::INTER_AREA);
    else
      image_ = crop.clone();
    cv::GaussianBlur(image_, image_, cv::Size(3, 3), 0);
    bins_.create(image_.size(), CV_16U);
    for (int y = 0; y < image_.rows; ++y) {
      const cv::Vec3b* p = image_.ptr<cv::Vec3b>(y);
      uint16_t* b = bins_.ptr<uint16_t>(y);
      for (int x = 0; x < image_.cols; ++x)
        b[x] = uint16_t(((p[x][0] >> kBinShift) * kBins + (p[x][1] >> kBinShift)) * kBins +
                        (p[x][2] >> kBinShift));
    }
    cv::Mat grey, edges;
    cv::cvtColor(image_, grey, cv::COLOR_BGR2GRAY);
    cv::Canny(grey, edges, 40, 100);
    cv::Mat not_edges = edges == 0;
    cv::distanceTransform(not_edges, edge_dist_, cv::DIST_L2, 3);
    mask_.create(image_.size(), CV_8U);
    arm_.create(image_.size(), CV_8U);
    arm_.setTo(0);
    eroded_.create(image_.size(), CV_8U);
    kernel_ = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3));
  }

  // The pose's silhouette (the union of its links' template outlines) into mask_; its bounding box.
  cv::Rect rasterise(const HandState& s, cv::Mat& mask) {
    mask.setTo(0);
    const auto warps = computeWarps(model_, pinhole_, s, Deformation::Perspective, 0.0);
    std::vector<std::vector<cv::Point>> polys;
    cv::Rect box;
    constexpr int kShift = 3;
    for (const auto& w : warps) {
      if (!w.valid || w.poly.size() < 3) continue;
      std::vector<cv::Point> p;
      p.reserve(w.poly.size());
      for (const auto& v : w.poly) {
        Eigen::Vector2d q = v;
        if (camera_.hasDistortion())  // the frame is raw: the outline where the lens puts it
          q = camera_.project(Eigen::Vector3d((v.x() - pinhole_.cx) / pinhole_.fx,
                                              (v.y() - pinhole_.cy) / pinhole_.fy, 1.0));
        const Eigen::Vector2d w_px =
            ((q - Eigen::Vector2d(roi_.x, roi_.y)).array() + 0.5) * scale_ - 0.5;
        if (!w_px.allFinite() || std::abs(w_px.x()) > 1e5 || std::abs(w_px.y()) > 1e5) {
          p.clear();
          break;
        }
        p.emplace_back(int(std::lround(w_px.x() * (1 << kShift))),
                       int(std::lround(w_px.y() * (1 << kShift))));
      }
      if (p.size() < 3) continue;
      cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{p}, cv::Scalar(255), cv::LINE_8,
                   kShift);
      cv::Rect b = cv::boundingRect(p);
      b = cv::Rect(b.x >> kShift, b.y >> kShift, (b.width >> kShift) + 2, (b.height >> kShift) + 2);
      box = box.area() == 0 ? b : (box | b);
    }
    box &= cv::Rect(0, 0, mask.cols, mask.rows);
    return box;
  }

  // The forearm, if any: a strip from the wrist away from the fingers (the
  // palm's -y turned by `arm_rad` in the image), as wide as the wrist and out
  // to about three palm lengths, in kArmSegments pieces labelled 1.. along it.
  // A hand alone has no arm in view; an arm in view is skin that the hand's
  // silhouette would otherwise slide onto.
  static constexpr int kArmSegments = 4;
  void rasteriseArm(const HandState& s, double arm_rad, cv::Mat& arm) {
    arm.setTo(0);
    const Eigen::Isometry3d T = Eigen::Translation3d(s.camera_t_palm_mm) * s.camera_R_palm;
    const Link& palm = model_.links[0];
    const double half_w = 0.5 * std::max(palm.width_base_mm, 10.0);
    const Eigen::Vector3d w3 = T * Eigen::Vector3d(0, 0, 0),
                          top3 = T * Eigen::Vector3d(0, palm.length_mm, 0),
                          side3 = T * Eigen::Vector3d(half_w, 0, 0);
    if (w3.z() <= 1 || top3.z() <= 1 || side3.z() <= 1) return;
    auto toWork = [&](const Eigen::Vector2d& q) {
      return Eigen::Vector2d(((q - Eigen::Vector2d(roi_.x, roi_.y)).array() + 0.5) * scale_ - 0.5);
    };
    const Eigen::Vector2d w = toWork(camera_.project(w3)), top = toWork(camera_.project(top3)),
                          side = toWork(camera_.project(side3));
    const double len = (top - w).norm(), half = std::max((side - w).norm(), 0.25 * len) * 0.9;
    if (!(len > 2) || !std::isfinite(half)) return;
    Eigen::Vector2d dir = -(top - w) / len;
    dir = Eigen::Rotation2Dd(arm_rad) * dir;
    const Eigen::Vector2d nrm(-dir.y(), dir.x());
    const double seg = 3.0 * len / kArmSegments;
    constexpr int kShift = 3;
    for (int k = 0; k < kArmSegments; ++k) {
      const Eigen::Vector2d a = w + dir * (k * seg), b = w + dir * ((k + 1) * seg);
      const Eigen::Vector2d q[4] = {a - nrm * half, a + nrm * half, b + nrm * half, b - nrm * half};
      std::vector<cv::Point> p;
      for (const auto& v : q)
        p.emplace_back(int(std::lround(v.x() * (1 << kShift))),
                       int(std::lround(v.y() * (1 << kShift))));
      cv::fillConvexPoly(arm, p, cv::Scalar(k + 1), cv::LINE_8, kShift);
    }
  }

  // Learns the colour model from the silhouette of `s` (eroded) against a band around it.
  void learn(const HandState& s, double arm_rad) {
    cv::Mat mask(image_.size(), CV_8U);
    rasterise(s, mask);
    rasteriseArm(s, arm_rad, arm_);
    const int area = cv::countNonZero(mask);
    const int erode_px = std::max(1, int(std::lround(0.03 * std::sqrt(double(std::max(area, 1))))));
    const int band_px = std::max(4, int(std::lround(0.18 * std::sqrt(double(std::max(area, 1))))));
    cv::Mat fg, near, far;
    cv::erode(
        mask, fg,
        cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * erode_px + 1, 2 * erode_px + 1)));
    cv::dilate(
        mask, near,
        cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * erode_px + 1, 2 * erode_px + 1)));
    cv::dilate(
        mask, far,
        cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * band_px + 1, 2 * band_px + 1)));
    cv::Mat band = far & ~near & (arm_ == 0);
    std::vector<double> hf(kBins * kBins * kBins, 0.0), hb(hf.size(), 0.0);
    double nf = 0, nb = 0;
    for (int y = 0; y < image_.rows; ++y) {
      const uint16_t* b = bins_.ptr<uint16_t>(y);
      const uint8_t* f = fg.ptr<uint8_t>(y);
      const uint8_t* g = band.ptr<uint8_t>(y);
      for (int x = 0; x < image_.cols; ++x) {
        if (f[x]) hf[b[x]] += 1, nf += 1;
        if (g[x]) hb[b[x]] += 1, nb += 1;
      }
    }
    fg_samples_ = int(nf);
    bg_samples_ = int(nb);
    smooth(hf);
    smooth(hb);
    // A small prior (a uniform colour) so that unseen colours say little.
    const double K = double(hf.size());
    const double af = std::max(nf, 1.0) * 0.05 / K, ab = std::max(nb, 1.0) * 0.05 / K;
    std::vector<float> ratio(hf.size());
    for (size_t i = 0; i < hf.size(); ++i) {
      const double pf = (hf[i] + af) / (std::max(nf, 1.0) * 1.05);
      const double pb = (hb[i] + ab) / (std::max(nb, 1.0) * 1.05);
      ratio[i] = std::clamp(float(std::log(pf / pb)), -kLogRatioClip, kLogRatioClip);
    }
    log_ratio_.create(image_.size(), CV_32F);
    for (int y = 0; y < image_.rows; ++y) {
      const uint16_t* b = bins_.ptr<uint16_t>(y);
      float* l = log_ratio_.ptr<float>(y);
      for (int x = 0; x < image_.cols; ++x) l[x] = ratio[b[x]];
    }
  }

  // Higher is better: the colour log ratio summed over the silhouette, less
  // the outline's chamfer cost.
  double score(const HandState& s, double arm_rad) {
    ++evaluations_;
    const cv::Rect box = rasterise(s, mask_);
    if (box.area() == 0) return -1e30;
    double region = 0;
    for (int y = box.y; y < box.y + box.height; ++y) {
      const uint8_t* m = mask_.ptr<uint8_t>(y);
      const float* l = log_ratio_.ptr<float>(y);
      for (int x = box.x; x < box.x + box.width; ++x)
        if (m[x]) region += l[x];
    }
    // The arm counts where it is skin-like, piece by piece from the wrist
    // (an arm seen up to some length, or none): max(0, its sum).
    rasteriseArm(s, arm_rad, arm_);
    {
      double pieces[kArmSegments + 1] = {0};
      for (int y = 0; y < arm_.rows; ++y) {
        const uint8_t* a = arm_.ptr<uint8_t>(y);
        const uint8_t* m = mask_.ptr<uint8_t>(y);
        const float* l = log_ratio_.ptr<float>(y);
        for (int x = 0; x < arm_.cols; ++x)
          if (a[x] && !m[x]) pieces[a[x]] += l[x];
      }
      for (int k = 1; k <= kArmSegments; ++k) {
        if (pieces[k] <= 0) break;  // the arm ends (or was never there)
        region += pieces[k];
      }
    }
    double edge = 0;
    if (edge_weight_ > 0) {
      const cv::Rect grown = cv::Rect(box.x - 1, box.y - 1, box.width + 2, box.height + 2) &
                             cv::Rect(0, 0, mask_.cols, mask_.rows);
      cv::erode(mask_(grown), eroded_(grown), kernel_);
      for (int y = grown.y; y < grown.y + grown.height; ++y) {
        const uint8_t* m = mask_.ptr<uint8_t>(y);
        const uint8_t* e = eroded_.ptr<uint8_t>(y);
        const float* d = edge_dist_.ptr<float>(y);
        const uint8_t* a = arm_.ptr<uint8_t>(y);
        for (int x = grown.x; x < grown.x + grown.width; ++x)
          if (m[x] && !e[x] && !a[x] && !(x > 0 && a[x - 1]) && !(x + 1 < arm_.cols && a[x + 1]))
            edge += std::min<double>(d[x], kChamferTruncPx) / kChamferTruncPx;
      }
    }
    return region - edge_weight_ * kLogRatioClip * edge;
  }

  // How well the colours under `s` separate from those around it, 0..1: the
  // mean probability of "hand" under the silhouette less that in the band.
  double contrast(const HandState& s, double arm_rad) {
    cv::Mat mask(image_.size(), CV_8U);
    rasterise(s, mask);
    rasteriseArm(s, arm_rad, arm_);
    const int area = cv::countNonZero(mask);
    if (area == 0) return 0;
    const int band_px = std::max(4, int(std::lround(0.18 * std::sqrt(double(area)))));
    const int gap = std::max(1, int(std::lround(0.03 * std::sqrt(double(area)))));
    cv::Mat inner, near, far;
    cv::erode(mask, inner,
              cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * gap + 1, 2 * gap + 1)));
    cv::dilate(mask, near,
               cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * gap + 1, 2 * gap + 1)));
    cv::dilate(
        mask, far,
        cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * band_px + 1, 2 * band_px + 1)));
    cv::Mat band = far & ~near & (arm_ == 0);
    double pin = 0, pout = 0;
    int nin = 0, nout = 0;
    for (int y = 0; y < image_.rows; ++y) {
      const uint8_t* a = inner.ptr<uint8_t>(y);
      const uint8_t* b = band.ptr<uint8_t>(y);
      const float* l = log_ratio_.ptr<float>(y);
      for (int x = 0; x < image_.cols; ++x) {
        const double p = 1.0 / (1.0 + std::exp(-double(l[x])));
        if (a[x]) pin += p, ++nin;
        if (b[x]) pout += p, ++nout;
      }
    }
    if (nin == 0 || nout == 0) return 0;
    return pin / nin - pout / nout;
  }

  int area(const HandState& s) {
    cv::Mat mask(image_.size(), CV_8U);
    rasterise(s, mask);
    return cv::countNonZero(mask);
  }
  int evaluations() const { return evaluations_; }
  int fgSamples() const { return fg_samples_; }
  int bgSamples() const { return bg_samples_; }

 private:
  // A [1 2 1] blur along each colour axis: neighbouring bins share counts.
  static void smooth(std::vector<double>& h) {
    std::vector<double> t(h.size());
    const int strides[3] = {1, kBins, kBins * kBins};
    for (int axis = 0; axis < 3; ++axis) {
      const int st = strides[axis];
      for (int i = 0; i < int(h.size()); ++i) {
        const int c = (i / st) % kBins;
        double v = 2 * h[i], w = 2;
        if (c > 0) v += h[i - st], w += 1;
        if (c < kBins - 1) v += h[i + st], w += 1;
        t[i] = v / w;
      }
      h.swap(t);
    }
  }

  const HandModel& model_;
  Camera camera_, pinhole_;
  cv::Rect roi_;
  double scale_;
  double edge_weight_;
  cv::Mat image_, bins_, log_ratio_, edge_dist_, mask_, arm_, eroded_, kernel_;
  int evaluations_ = 0, fg_samples_ = 0, bg_samples_ = 0;
};

// Coordinate search, coarse to fine: each coordinate tried one step either
// way, a gain taken at once; the steps halve when nothing gains.
void coordinateSearch(std::vector<double>& x, std::vector<double> step,
                      const std::vector<double>& lo, const std::vector<double>& hi, int levels,
                      double& best, const std::function<double(const std::vector<double>&)>& f) {
  for (int level = 0; level < levels; ++level) {
    for (int sweep = 0; sweep < 12; ++sweep) {
      bool gained = false;
      for (size_t i = 0; i < x.size(); ++i) {
        for (double sign : {1.0, -1.0}) {
          std::vector<double> y = x;
          y[i] = std::clamp(x[i] + sign * step[i], lo[i], hi[i]);
          if (y[i] == x[i]) continue;
          const double v = f(y);
          if (v > best + 1e-9) {
            best = v;
            x = y;
            gained = true;
            break;
          }
        }
      }
      if (!gained) break;
    }
    for (auto& s : step) s *= 0.5;
  }
}

std::vector<Eigen::Vector2d> keypointPixels(const HandModel& model, const Camera& cam,
                                            const HandState& s) {
  std::vector<Eigen::Vector2d> out;
  for (const auto& p : keypoints3d(model, forwardKinematics(model, s)))
    out.push_back(p.z() > 1 ? cam.project(p) : Eigen::Vector2d(-1e6, -1e6));
  return out;
}

}  // namespace

std::string RefineReport::summary() const {
  char buf[256];
  if (accepted)
    std::snprintf(buf, sizeof buf,
                  "refined: moved %.1f px, turned %.1f deg, scale %.2f, score %.2f -> %.2f",
                  moved_px, rotated_deg, scale, score_before, score_after);
  else if (already_aligned)
    std::snprintf(buf, sizeof buf, "kept as aligned (%s)", reason.c_str());
  else
    std::snprintf(buf, sizeof buf, "not refined (%s)", reason.c_str());
  return buf;
}

RefineResult refineAlignment(const HandModel& model, const Camera& camera, const cv::Mat& bgr,
                             const HandState& rough, const RefineConfig& cfg) {
  const auto t0 = std::chrono::steady_clock::now();
  if (bgr.empty()) throw InputError("align refinement: the image is empty");
  if (bgr.type() != CV_8UC3 && bgr.type() != CV_8UC1)
    throw InputError("align refinement: the image must be 8-bit BGR or grey, not depth " +
                     std::to_string(bgr.depth()) + " with " + std::to_string(bgr.channels()) +
                     " channels");
  if (bgr.cols != camera.width || bgr.rows != camera.height)
    throw InputError("align refinement: the image is " + std::to_string(bgr.cols) + "x" +
                     std::to_string(bgr.rows) + " but the camera is " +
                     std::to_string(camera.width) + "x" + std::to_string(camera.height));
  if (rough.joints_rad.size() != int(model.joints.size()))
    throw InputError("align refinement: the state has " + std::to_string(rough.joints_rad.size()) +
                     " joints but the model " + model.name + " has " +
                     std::to_string(model.joints.size()));
  if (!rough.allFinite() || rough.camera_R_palm.norm() < 1e-9)
    throw InputError("align refinement: the rough state is not finite");
  if (model.links.empty()) throw InputError("align refinement: the model has no links");

  cv::Mat colour = bgr;
  if (bgr.type() == CV_8UC1) cv::cvtColor(bgr, colour, cv::COLOR_GRAY2BGR);
  RefineResult res;
  res.state = rough;
  res.candidate = rough;
  RefineReport& rep = res.report;
  auto finish = [&](const std::string& why) {
    rep.reason = why;
    rep.accepted = why.empty();
    if (rep.accepted) res.state = res.candidate;
    rep.ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return res;
  };
  const Eigen::Vector3d c_link = palmCentreLink(model);
  const Eigen::Vector3d P0 = rough.camera_R_palm * c_link + rough.camera_t_palm_mm;
  if (P0.z() <= 1) return finish("the palm is behind the camera");

  // The region searched: the rough silhouette's box, grown by the largest move and the band.
  cv::Rect box;
  {
    Camera pin = camera;
    pin.k1 = pin.k2 = pin.p1 = pin.p2 = pin.k3 = 0;
    for (const auto& w : computeWarps(model, pin, rough, Deformation::Perspective, 0.0)) {
      if (!w.valid) continue;
      for (const auto& v : w.poly) {
        if (!v.allFinite()) continue;
        const cv::Rect p(int(std::floor(std::clamp(v.x(), -1e5, 1e5))),
                         int(std::floor(std::clamp(v.y(), -1e5, 1e5))), 1, 1);
        box = box.area() == 0 ? p : (box | p);
      }
    }
  }
  const cv::Rect image_rect(0, 0, bgr.cols, bgr.rows);
  if ((box & image_rect).area() < 64) return finish("the model is outside the image");
  const int grow =
      int(std::ceil(cfg.max_move_px + 0.5 * cfg.max_scale_change * std::max(box.width, box.height) +
                    0.25 * std::sqrt(double(box.area()))));
  const cv::Rect roi =
      cv::Rect(box.x - grow, box.y - grow, box.width + 2 * grow, box.height + 2 * grow) &
      image_rect;

  // Palm parameters: dx, dy (full-resolution px), rotation (rad), log scale.
  const double rot_max = cfg.max_rotation_deg * kPi / 180;
  const double ls_max = std::log(1 + cfg.max_scale_change);
  // The forearm's turn from the palm's axis in the image (rad), searched with the palm.
  constexpr double kArmMaxRad = 45 * kPi / 180;
  const std::vector<double> palm_lo = {-1.2 * cfg.max_move_px, -1.2 * cfg.max_move_px,
                                       -1.2 * rot_max, -ls_max, -kArmMaxRad};
  const std::vector<double> palm_hi = {1.2 * cfg.max_move_px, 1.2 * cfg.max_move_px, 1.2 * rot_max,
                                       ls_max, kArmMaxRad};
  // The joints, by finger (chains in model order).
  std::vector<std::vector<int>> fingers;
  {
    std::vector<std::string> chains;
    for (size_t j = 0; j < model.joints.size(); ++j) {
      const std::string& ch = model.links[model.joints[j].link].chain;
      auto it = std::find(chains.begin(), chains.end(), ch);
      if (it == chains.end()) {
        chains.push_back(ch);
        fingers.emplace_back();
        it = chains.end() - 1;
      }
      fingers[size_t(it - chains.begin())].push_back(int(j));
    }
  }
  constexpr double kJointReachRad = 0.7;  // the joints stay this near the rough pose

  std::vector<double> palm = {0, 0, 0, 0, 0};
  Eigen::VectorXd joints = rough.joints_rad;
  auto compose = [&](const std::vector<double>& p, const Eigen::VectorXd& q) {
    HandState s = movePalm(model, camera, rough, {p[0], p[1], p[2], p[3]});
    s.joints_rad = q;
    clampToLimits(model, s);
    return s;
  };

  // Half resolution for the search of 640x480 frames, full for the last polish.
  const double coarse_scale = std::max(roi.width, roi.height) > 240 ? 0.5 : 1.0;
  struct Stage {
    double scale;
    double palm_step_px, rot_step_deg, scale_step;
    int palm_levels;
    double joint_step_rad;
    int joint_levels;
  };
  std::vector<Stage> stages;
  stages.push_back({coarse_scale, 16, 8, 0.08, 5, 0.24, 4});
  for (int r = 1; r < std::max(1, cfg.rounds); ++r)
    stages.push_back({coarse_scale, 4, 2, 0.02, 3, 0.06, 3});
  stages.push_back({1.0, 1, 0.5, 0.005, 2, 0.02, 2});

  double score_before = 0, score_after = 0, norm = 1;
  for (size_t si = 0; si < stages.size(); ++si) {
    const Stage& st = stages[si];
    Scorer scorer(model, camera, colour, roi, st.scale, cfg.edge_weight);
    const HandState here = compose(palm, joints);
    scorer.learn(here, palm[4]);
    if (scorer.fgSamples() < 30 || scorer.bgSamples() < 30) {
      rep.evaluations += scorer.evaluations();
      return finish("too little of the model lies in the image");
    }
    // A prior on the joints: a finger seen from the front bends toward the
    // camera with little change of its silhouette, so a change of the joints
    // the image does not clearly ask for is not taken.
    const double prior = cfg.joint_prior * std::max(1, scorer.area(rough));
    auto jointCost = [&](const Eigen::VectorXd& q) {
      return prior * (q - rough.joints_rad).squaredNorm();
    };
    double best = scorer.score(here, palm[4]) - jointCost(joints);
    auto palm_f = [&](const std::vector<double>& p) {
      return scorer.score(compose(p, joints), p[4]) - jointCost(joints);
    };
    const double k = kPi / 180;
    const std::vector<double> palm_steps = {st.palm_step_px, st.palm_step_px, st.rot_step_deg * k,
                                            st.scale_step, 2 * st.rot_step_deg * k};
    if (si == 0) {
      // The first search from the pose given and from it turned either way
      // (a turn of 15 degrees puts the fingers beside their image, where the
      // colours alone give little slope); the best of the three goes on.
      std::vector<double> best_palm = palm;
      double best_score = -1e300;
      for (double turn : {0.0, -16.0, 16.0}) {
        std::vector<double> p = palm;
        p[2] = std::clamp(turn * k, palm_lo[2], palm_hi[2]);
        double v = palm_f(p);
        coordinateSearch(p, palm_steps, palm_lo, palm_hi, st.palm_levels, v, palm_f);
        if (v > best_score) best_score = v, best_palm = p;
      }
      palm = best_palm;
      best = best_score;
    } else {
      coordinateSearch(palm, palm_steps, palm_lo, palm_hi, st.palm_levels, best, palm_f);
    }
    if (cfg.joints) {
      for (const auto& f : fingers) {
        std::vector<double> x, lo, hi;
        for (int j : f) {
          x.push_back(joints[j]);
          lo.push_back(
              std::max(model.joints[size_t(j)].min_rad, rough.joints_rad[j] - kJointReachRad));
          hi.push_back(
              std::min(model.joints[size_t(j)].max_rad, rough.joints_rad[j] + kJointReachRad));
        }
        auto joint_f = [&](const std::vector<double>& y) {
          Eigen::VectorXd q = joints;
          for (size_t i = 0; i < f.size(); ++i) q[f[i]] = y[i];
          return scorer.score(compose(palm, q), palm[4]) - jointCost(q);
        };
        coordinateSearch(x, std::vector<double>(f.size(), st.joint_step_rad), lo, hi,
                         st.joint_levels, best, joint_f);
        for (size_t i = 0; i < f.size(); ++i) joints[f[i]] = x[i];
      }
      // The palm once more, finely, with the fingers where they are now.
      const double d = std::pow(2.0, st.palm_levels - 2);
      coordinateSearch(palm,
                       {st.palm_step_px / d, st.palm_step_px / d, st.rot_step_deg / d * k,
                        st.scale_step / d, 2 * st.rot_step_deg / d * k},
                       palm_lo, palm_hi, 2, best, palm_f);
    }
    if (si + 1 == stages.size()) {
      // The verdict with the last colour model: the rough pose (its arm
      // angle searched alone, so the arm gives it no gain) and the found one.
      norm = std::max(1, scorer.area(rough));
      std::vector<double> arm = {palm[4]};
      double rough_best = scorer.score(rough, arm[0]);
      coordinateSearch(arm, {8 * k}, {-kArmMaxRad}, {kArmMaxRad}, 4, rough_best,
                       [&](const std::vector<double>& a) { return scorer.score(rough, a[0]); });
      score_before = rough_best / norm;
      score_after = best / norm;
      res.candidate = compose(palm, joints);
      rep.contrast = scorer.contrast(res.candidate, palm[4]);
    }
    rep.evaluations += scorer.evaluations();
  }
  rep.score_before = score_before;
  rep.score_after = score_after;
  rep.moved_px = std::hypot(palm[0], palm[1]);
  rep.rotated_deg = palm[2] * 180 / kPi;
  rep.scale = std::exp(palm[3]);
  {
    const auto a = keypointPixels(model, camera, rough),
               b = keypointPixels(model, camera, res.candidate);
    for (size_t k = 0; k < a.size(); ++k)
      rep.max_keypoint_px = std::max(rep.max_keypoint_px, (a[k] - b[k]).norm());
  }
  if (!res.candidate.allFinite()) return finish("the search left the valid states");
  char buf[200];
  if (rep.contrast < cfg.min_contrast) {
    std::snprintf(buf, sizeof buf, "no hand under the model: colour contrast %.2f < %.2f",
                  rep.contrast, cfg.min_contrast);
    return finish(buf);
  }
  if (rep.moved_px > cfg.max_move_px) {
    std::snprintf(buf, sizeof buf, "the fit moved %.0f px, more than %.0f", rep.moved_px,
                  cfg.max_move_px);
    return finish(buf);
  }
  if (std::abs(rep.rotated_deg) > cfg.max_rotation_deg) {
    std::snprintf(buf, sizeof buf, "the fit turned %.0f deg, more than %.0f",
                  std::abs(rep.rotated_deg), cfg.max_rotation_deg);
    return finish(buf);
  }
  if (score_after - score_before < cfg.min_gain) {
    std::snprintf(buf, sizeof buf, "no clear gain: score %.3f -> %.3f", score_before, score_after);
    rep.already_aligned = true;
    return finish(buf);
  }
  return finish("");
}

}  // namespace digiteyes
