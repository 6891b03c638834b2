// Detections to keypoints and fits (see detection_fit.hpp).
#include "core/detect/detection_fit.hpp"

#include <cmath>
#include <cstdio>

namespace digiteyes::detect {

std::map<std::string, Eigen::Vector2d> keypointMap(const HandDetection& d) {
  std::map<std::string, Eigen::Vector2d> kp;
  const auto& names = keypointConvention();
  for (size_t i = 0; i < names.size() && i < d.keypoints2d.size(); ++i) kp[names[i]] = d.keypoints2d[i];
  return kp;
}

std::string unusableReason(const HandDetection& d, int width, int height, double margin) {
  if (!d.found) return "no hand (presence " + std::to_string(d.presence).substr(0, 5) + ")";
  const double mx = margin * width, my = margin * height;
  for (const auto& p : d.keypoints2d) {
    if (!p.allFinite()) return "a keypoint is not a number";
    if (p.x() < -mx || p.y() < -my || p.x() > width + mx || p.y() > height + my) return "keypoints outside the frame";
  }
  return "";
}

FrameRecord detectionRecord(const HandDetection& d, int width, int height) {
  FrameRecord r;
  const std::string why = unusableReason(d, width, height);
  const bool ok = why.empty();
  r.lost = !ok;
  r.ms = d.ms;
  r.extra["presence"] = d.presence;
  r.extra["handedness"] = d.handedness;
  r.extra["palm_ms"] = d.palm_ms;
  r.extra["landmark_ms"] = d.landmark_ms;
  if (d.from_palm) r.events.push_back("palm detection (" + std::to_string(d.palms) + " palms)");
  if (!ok && d.found) r.events.push_back("ignored: " + why);
  if (ok) {
    const auto& names = keypointConvention();
    for (size_t i = 0; i < names.size(); ++i)
      r.keypoints2d.emplace_back(names[i], d.keypoints2d[i]);
  }
  return r;
}

HandModel modelForDetection(const HandModel& model, const HandDetection& d, bool keep_side) {
  if (keep_side) return model;
  const Side want = d.right() ? Side::Right : Side::Left;
  return model.side == want ? model : model.mirrored();
}

double fitShare(const HandDetection& d, double rms) {
  Eigen::Vector2d lo = d.keypoints2d[0], hi = d.keypoints2d[0];
  for (const auto& p : d.keypoints2d) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double diag = (hi - lo).norm();
  return diag > 1e-9 && std::isfinite(diag) ? rms / diag : 0.0;
}

std::string fitRefusal(const HandDetection& d, double rms, double max_share) {
  const double share = fitShare(d, rms);
  if (max_share <= 0 || share <= max_share) return "";
  char buf[200];
  std::snprintf(buf, sizeof buf,
                "the model does not fit the detected hand (RMS %.1f px, %.2f of its size; at most %.2f)", rms,
                share, max_share);
  return buf;
}

std::string doubtfulStart(const HandDetection& d, double min_presence) {
  if (!d.found || d.presence >= min_presence) return "";
  char buf[120];
  std::snprintf(buf, sizeof buf, "a doubtful hand (presence %.2f; a start needs %.2f)", d.presence, min_presence);
  return buf;
}

IkResult fitDetection(const HandModel& model, const Camera& cam, const HandDetection& d, const HandState* start,
                      const IkOptions& opt) {
  // Only the keypoints the model carries (a two-finger model carries a subset).
  std::map<std::string, Eigen::Vector2d> kp;
  for (const auto& [name, p] : keypointMap(d))
    if (model.keypoint(name).first >= 0) kp[name] = p;
  return fitKeypoints2d(model, cam, kp, opt, start);
}

}  // namespace digiteyes::detect
