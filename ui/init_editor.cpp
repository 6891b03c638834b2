#include "ui/init_editor.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Geometry>

#include "core/ik.hpp"
#include "core/kinematics.hpp"
#include "core/tracker.hpp"

namespace digiteyes::ui {

const char* dragKindName(DragKind k) {
  switch (k) {
    case DragKind::kNone:
      return "none";
    case DragKind::kMovePalm:
      return "palm";
    case DragKind::kBendFinger:
      return "finger";
    case DragKind::kRotate:
      return "rotate";
    case DragKind::kRoll:
      return "roll";
  }
  return "?";
}

InitEditor::InitEditor(const HandModel& model, const Camera& camera, const HandState& start,
                       InitEditorConfig cfg)
    : model_(model), camera_(camera), cfg_(cfg), state_(start), start_(start) {
  camera_.k1 = camera_.k2 = camera_.p1 = camera_.p2 = camera_.k3 = 0;
}

void InitEditor::setState(const HandState& s) {
  state_ = s;
  drag_ = Pick{};
}

Eigen::Vector3d InitEditor::palmCentreCamera(const HandState& s) const {
  const auto& b = model_.links[0].boundary;
  Eigen::Vector2d c(0, 0);
  for (const auto& p : b) c += p;
  if (!b.empty()) c /= double(b.size());
  return s.camera_t_palm_mm + s.camera_R_palm * Eigen::Vector3d(c.x(), c.y(), 0);
}

Pick InitEditor::pickAt(const Eigen::Vector2d& px) const {
  Pick pick;
  const Pose pose = forwardKinematics(model_, state_);
  // 1. The nearest keypoint within reach. One that no joint can move (the
  //    wrist, a finger's base on the palm) moves the palm.
  const auto names = model_.keypointNames();
  const auto kp = keypoints3d(model_, pose);
  double best = cfg_.keypoint_pick_px;
  for (size_t k = 0; k < kp.size(); ++k) {
    if (kp[k].z() <= 1) continue;
    const double d = (camera_.project(kp[k]) - px).norm();
    if (d > best) continue;
    auto [link, p_link] = model_.keypoint(names[k]);
    if (link < 0) continue;
    Matrix3X J = pointJacobian(model_, state_, pose, link, p_link);
    const bool bends = model_.jointOffset() < J.cols() &&
                       J.rightCols(J.cols() - model_.jointOffset()).norm() > 1e-6;
    best = d;
    pick.keypoint = int(k);
    pick.what = names[k];
    pick.link = bends ? link : 0;
    pick.p_link = bends ? p_link : Eigen::Vector3d(pose.camera_T_link[0].inverse() * kp[k]);
    pick.kind = bends ? DragKind::kBendFinger : DragKind::kMovePalm;
  }
  if (pick.kind != DragKind::kNone) return pick;
  // 2. A finger phalanx under the cursor: the frontmost window that covers it.
  const auto warps = computeWarps(model_, camera_, state_, Deformation::Perspective, 1.0);
  for (int j : depthOrder(model_, state_)) {
    if (j == 0 || !warps[j].valid) continue;
    const auto& poly = warps[j].poly;
    bool inside = false;
    for (size_t a = 0, b = poly.size() - 1; a < poly.size(); b = a++)
      if ((poly[a].y() > px.y()) != (poly[b].y() > px.y()) &&
          px.x() <
              (poly[b].x() - poly[a].x()) * (px.y() - poly[a].y()) / (poly[b].y() - poly[a].y()) +
                  poly[a].x())
        inside = !inside;
    if (!inside) continue;
    const Eigen::Vector2d s = warps[j].toTemplate(px);
    pick.kind = DragKind::kBendFinger;
    pick.link = j;
    pick.p_link = Eigen::Vector3d(s.x(), s.y(), 0);
    pick.what = model_.links[j].name;
    return pick;
  }
  // 3. Anything else moves the hand; the grabbed point is where the ray meets
  //    the palm plane (or the palm origin's depth if it misses).
  pick.kind = DragKind::kMovePalm;
  pick.link = 0;
  pick.what = "palm";
  const Eigen::Vector3d ray((px.x() - camera_.cx) / camera_.fx, (px.y() - camera_.cy) / camera_.fy,
                            1);
  const Eigen::Vector3d n = state_.camera_R_palm * Eigen::Vector3d::UnitZ();
  const double denom = n.dot(ray);
  double depth = state_.camera_t_palm_mm.z();
  if (std::abs(denom) > 1e-6) {
    const double lambda = n.dot(state_.camera_t_palm_mm) / denom;
    if (lambda > 1) depth = lambda;
  }
  const Eigen::Vector3d p_cam = ray * depth;
  pick.p_link = pose.camera_T_link[0].inverse() * p_cam;
  return pick;
}

Pick InitEditor::press(int button, const Eigen::Vector2d& px, bool shift) {
  drag_ = Pick{};
  last_px_ = px;
  grab_px_ = px;
  if (button == 1) {
    drag_.kind = shift ? DragKind::kRoll : DragKind::kRotate;
    drag_.link = 0;
    drag_.what = "palm";
    return drag_;
  }
  if (button != 0) return drag_;
  drag_ = pickAt(px);
  if (drag_.kind == DragKind::kMovePalm) {
    const Pose pose = forwardKinematics(model_, state_);
    grab_camera_ = pose.camera_T_link[0] * drag_.p_link;
    grab_t_ = state_.camera_t_palm_mm;
  }
  return drag_;
}

bool InitEditor::move(const Eigen::Vector2d& px) {
  if (drag_.kind == DragKind::kNone) return false;
  const Eigen::Vector2d delta = px - last_px_;
  last_px_ = px;
  switch (drag_.kind) {
    case DragKind::kMovePalm: {
      // Exact: the grabbed point goes to the ray through the cursor at its own
      // depth, so it lands on the cursor's pixel; every point at that depth
      // moves by the same offset.
      const double z = grab_camera_.z();
      const Eigen::Vector3d target((px.x() - camera_.cx) / camera_.fx * z,
                                   (px.y() - camera_.cy) / camera_.fy * z, z);
      const Eigen::Vector3d t = grab_t_ + (target - grab_camera_);
      if (t == state_.camera_t_palm_mm) return false;
      state_.camera_t_palm_mm = t;
      return true;
    }
    case DragKind::kBendFinger: {
      if (delta.squaredNorm() == 0) return false;
      auto miss = [&](const HandState& s) {
        const Eigen::Vector3d p =
            forwardKinematics(model_, s).camera_T_link[drag_.link] * drag_.p_link;
        return p.z() > 1 ? (camera_.project(p) - px).norm() : 1e9;
      };
      // From the current pose: small steps stay on the branch the user sees.
      HandState s = dragPoint(model_, camera_, state_, drag_.link, drag_.p_link, px, false);
      double e = s.allFinite() ? miss(s) : 1e9;
      if (e > 0.5) {
        // A straight finger seen along its bending direction does not move in
        // the image to first order (the Jacobian is singular there); start
        // again from it bent a little into its range and keep the better.
        HandState bent = state_;
        for (size_t j = 0; j < model_.joints.size(); ++j) {
          const Joint& J = model_.joints[j];
          if (!model_.isAncestorOrSelf(J.link, drag_.link) || J.link == 0) continue;
          const double mid = 0.5 * (J.min_rad + J.max_rad), q = bent.joints_rad[j];
          if (std::abs(mid - q) < 1e-6) continue;
          bent.joints_rad[j] = std::clamp(q + std::copysign(0.25, mid - q), J.min_rad, J.max_rad);
        }
        HandState s2 = dragPoint(model_, camera_, bent, drag_.link, drag_.p_link, px, false);
        const double e2 = s2.allFinite() ? miss(s2) : 1e9;
        if (e2 < e - 0.25) s = s2, e = e2;
      }
      if (!s.allFinite()) return false;
      state_ = s;
      return true;
    }
    case DragKind::kRotate: {
      const double k = cfg_.rotate_deg_per_px * M_PI / 180;
      // The side facing the camera follows the cursor.
      if (delta.squaredNorm() == 0) return false;
      rotateCamera(-delta.x() * k, delta.y() * k, 0);
      return true;
    }
    case DragKind::kRoll: {
      const double k = cfg_.rotate_deg_per_px * M_PI / 180;
      if (delta.x() == 0) return false;
      rotateCamera(0, 0, delta.x() * k);
      return true;
    }
    case DragKind::kNone:
      break;
  }
  return false;
}

void InitEditor::release() { drag_ = Pick{}; }

bool InitEditor::scroll(double steps) {
  if (steps == 0) return false;
  const Eigen::Vector3d c = palmCentreCamera(state_);
  double f = std::pow(1.0 - cfg_.distance_step, steps);  // wheel away from the user: closer
  if (c.z() * f < cfg_.min_distance_mm) f = cfg_.min_distance_mm / c.z();
  if (f == 1.0) return false;
  // Scaling the hand's position about the camera centre keeps the palm centre's pixel.
  state_.camera_t_palm_mm += (f - 1.0) * c;
  return true;
}

void InitEditor::rotateCamera(double yaw_rad, double pitch_rad, double roll_rad) {
  const Eigen::Vector3d c = palmCentreCamera(state_);
  const Eigen::Matrix3d R = (Eigen::AngleAxisd(roll_rad, Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(pitch_rad, Eigen::Vector3d::UnitX()) *
                             Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitY()))
                                .toRotationMatrix();
  state_.camera_R_palm =
      Eigen::Quaterniond(R * state_.camera_R_palm.toRotationMatrix()).normalized();
  state_.camera_t_palm_mm = c + R * (state_.camera_t_palm_mm - c);
}

}  // namespace digiteyes::ui
