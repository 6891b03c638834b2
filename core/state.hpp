// The hand's state: palm pose in the camera frame (unit quaternion + translation)
// and joint angles; plus the local update used by the solvers (3-parameter
// rotation, translation, joint deltas) and joint limits. Value type.
#pragma once

#include <map>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/model.hpp"

namespace digiteyes {

struct HandState {
  Eigen::Quaterniond camera_R_palm = Eigen::Quaterniond::Identity();
  Eigen::Vector3d camera_t_palm_mm{0, 0, 400};
  Eigen::VectorXd joints_rad;  // one per model joint, in DOF order

  static HandState rest(const HandModel& model);  // default palm pose, rest angles
  bool allFinite() const;
};

// State as named numbers: palm_qw, palm_qx, palm_qy, palm_qz, palm_tx, palm_ty,
// palm_tz (mm), then each joint (rad). The 28 numbers of the full hand.
std::vector<std::string> stateNames(const HandModel& model);
std::vector<std::pair<std::string, double>> stateToNamed(const HandModel& model,
                                                         const HandState& s);
// Names not in the model throw InputError naming `origin` and the name; missing
// names keep the values of `base`. The quaternion is normalised.
HandState stateFromNamed(const HandModel& model, const std::map<std::string, double>& named,
                         const HandState& base, const std::string& origin);

// x <- x [+] delta: palm rotation R <- R exp(delta_rot) (palm frame), t <- t + delta_t,
// joints += delta_joints; then joints clamped to their limits.
HandState applyUpdate(const HandModel& model, const HandState& s, const Eigen::VectorXd& delta);
// The inverse: delta such that applyUpdate(a, delta) == b (without clamping).
Eigen::VectorXd stateDifference(const HandModel& model, const HandState& a, const HandState& b);
void clampToLimits(const HandModel& model, HandState& s);

Eigen::Matrix3d skew(const Eigen::Vector3d& v);
Eigen::Matrix3d expSO3(const Eigen::Vector3d& w);
Eigen::Vector3d logSO3(const Eigen::Matrix3d& R);

}  // namespace digiteyes
