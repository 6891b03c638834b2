#include "core/state.hpp"

#include <cmath>

#include "core/error.hpp"

namespace digiteyes {

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Eigen::Matrix3d expSO3(const Eigen::Vector3d& w) {
  double t = w.norm();
  if (t < 1e-12) return Eigen::Matrix3d::Identity() + skew(w);
  return Eigen::AngleAxisd(t, w / t).toRotationMatrix();
}

Eigen::Vector3d logSO3(const Eigen::Matrix3d& R) {
  Eigen::AngleAxisd aa(R);
  return aa.axis() * aa.angle();
}

HandState HandState::rest(const HandModel& model) {
  HandState s;
  s.camera_R_palm = model.default_camera_R_palm.normalized();
  s.camera_t_palm_mm = model.default_camera_t_palm_mm;
  s.joints_rad.resize(static_cast<int>(model.joints.size()));
  for (size_t i = 0; i < model.joints.size(); ++i) s.joints_rad[i] = model.joints[i].rest_rad;
  return s;
}

bool HandState::allFinite() const {
  return camera_R_palm.coeffs().allFinite() && camera_t_palm_mm.allFinite() &&
         joints_rad.allFinite();
}

std::vector<std::string> stateNames(const HandModel& model) {
  std::vector<std::string> n = {"palm_qw", "palm_qx", "palm_qy", "palm_qz",
                                "palm_tx", "palm_ty", "palm_tz"};
  for (const auto& j : model.joints) n.push_back(j.name);
  return n;
}

std::vector<std::pair<std::string, double>> stateToNamed(const HandModel& model,
                                                         const HandState& s) {
  const auto& q = s.camera_R_palm;
  std::vector<std::pair<std::string, double>> out = {
      {"palm_qw", q.w()}, {"palm_qx", q.x()}, {"palm_qy", q.y()}, {"palm_qz", q.z()},
      {"palm_tx", s.camera_t_palm_mm.x()}, {"palm_ty", s.camera_t_palm_mm.y()},
      {"palm_tz", s.camera_t_palm_mm.z()}};
  for (size_t i = 0; i < model.joints.size(); ++i)
    out.emplace_back(model.joints[i].name, s.joints_rad[static_cast<int>(i)]);
  return out;
}

HandState stateFromNamed(const HandModel& model, const std::map<std::string, double>& named,
                         const HandState& base, const std::string& origin) {
  HandState s = base;
  Eigen::Vector4d q(s.camera_R_palm.w(), s.camera_R_palm.x(), s.camera_R_palm.y(),
                    s.camera_R_palm.z());
  for (const auto& [name, v] : named) {
    if (!std::isfinite(v)) throw InputError(origin + ": state." + name + ": not a finite number");
    if (name == "palm_qw") q[0] = v;
    else if (name == "palm_qx") q[1] = v;
    else if (name == "palm_qy") q[2] = v;
    else if (name == "palm_qz") q[3] = v;
    else if (name == "palm_tx") s.camera_t_palm_mm.x() = v;
    else if (name == "palm_ty") s.camera_t_palm_mm.y() = v;
    else if (name == "palm_tz") s.camera_t_palm_mm.z() = v;
    else {
      int j = model.jointIndex(name);
      if (j < 0)
        throw InputError(origin + ": state." + name + ": unknown DOF name for model '" +
                         model.name + "'");
      s.joints_rad[j] = v;
    }
  }
  if (q.norm() < 1e-9) throw InputError(origin + ": state: palm quaternion is zero");
  q.normalize();
  s.camera_R_palm = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
  return s;
}

void clampToLimits(const HandModel& model, HandState& s) {
  for (size_t i = 0; i < model.joints.size(); ++i)
    s.joints_rad[i] = std::clamp(s.joints_rad[i], model.joints[i].min_rad, model.joints[i].max_rad);
}

HandState applyUpdate(const HandModel& model, const HandState& s, const Eigen::VectorXd& delta) {
  HandState o = s;
  if (model.palm_rotation_free) {
    o.camera_R_palm = Eigen::Quaterniond(s.camera_R_palm.toRotationMatrix() *
                                         expSO3(delta.segment<3>(model.rotationOffset())));
    o.camera_R_palm.normalize();
  }
  if (model.palm_translation_free) o.camera_t_palm_mm += delta.segment<3>(model.translationOffset());
  o.joints_rad += delta.segment(model.jointOffset(), static_cast<int>(model.joints.size()));
  clampToLimits(model, o);
  return o;
}

Eigen::VectorXd stateDifference(const HandModel& model, const HandState& a, const HandState& b) {
  Eigen::VectorXd d(model.numDofs());
  if (model.palm_rotation_free)
    d.segment<3>(model.rotationOffset()) =
        logSO3(a.camera_R_palm.toRotationMatrix().transpose() * b.camera_R_palm.toRotationMatrix());
  if (model.palm_translation_free)
    d.segment<3>(model.translationOffset()) = b.camera_t_palm_mm - a.camera_t_palm_mm;
  d.segment(model.jointOffset(), static_cast<int>(model.joints.size())) = b.joints_rad - a.joints_rad;
  return d;
}

}  // namespace digiteyes
