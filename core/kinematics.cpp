#include "core/kinematics.hpp"

namespace digiteyes {

Pose forwardKinematics(const HandModel& model, const HandState& state) {
  Pose pose;
  const size_t n = model.links.size();
  pose.camera_T_link.resize(n);
  pose.joint_axis_camera.resize(model.joints.size());
  pose.joint_origin_camera.resize(model.joints.size());
  for (size_t i = 0; i < n; ++i) {
    const Link& l = model.links[i];
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    if (l.parent < 0) {
      T.linear() = state.camera_R_palm.normalized().toRotationMatrix();
      T.translation() = state.camera_t_palm_mm;
    } else {
      T = pose.camera_T_link[l.parent];
      T.translation() += T.linear() * l.anchor_mm;
      T.linear() = T.linear() * l.parent_R_rest;
      for (int j : l.joints) {
        const Joint& jt = model.joints[j];
        pose.joint_axis_camera[j] = T.linear() * jt.axis;
        pose.joint_origin_camera[j] = T.translation();
        T.linear() = T.linear() * Eigen::AngleAxisd(state.joints_rad[j], jt.axis).toRotationMatrix();
      }
    }
    pose.camera_T_link[i] = T;
  }
  return pose;
}

void pointJacobianCamera(const HandModel& model, const HandState& state, const Pose& pose,
                         int link, const Eigen::Vector3d& p, Matrix3X& J) {
  J.setZero(3, model.numDofs());
  if (model.palm_rotation_free) {
    // R <- R exp(w): dp/dw = -R [p_palm]x
    const Eigen::Matrix3d R = state.camera_R_palm.normalized().toRotationMatrix();
    Eigen::Vector3d p_palm = R.transpose() * (p - state.camera_t_palm_mm);
    J.block<3, 3>(0, model.rotationOffset()) = -R * skew(p_palm);
  }
  if (model.palm_translation_free)
    J.block<3, 3>(0, model.translationOffset()).setIdentity();
  const int off = model.jointOffset();
  for (int l = link; l > 0; l = model.links[l].parent) {
    for (int j : model.links[l].joints)
      J.col(off + j) = pose.joint_axis_camera[j].cross(p - pose.joint_origin_camera[j]);
  }
}

Matrix3X pointJacobian(const HandModel& model, const HandState& state, const Pose& pose, int link,
                       const Eigen::Vector3d& p_link) {
  Matrix3X J;
  pointJacobianCamera(model, state, pose, link, pose.camera_T_link[link] * p_link, J);
  return J;
}

std::vector<Eigen::Vector3d> keypoints3d(const HandModel& model, const Pose& pose) {
  std::vector<Eigen::Vector3d> out;
  for (const auto& n : model.keypointNames()) {
    auto [l, p] = model.keypoint(n);
    out.push_back(pose.camera_T_link[l] * p);
  }
  return out;
}

}  // namespace digiteyes

namespace digiteyes {

AffineMap linkAffine(const HandModel& model, const HandState& state, const Pose& pose,
                     const Camera& cam, int link, const AffineSupport& sup,
                     Eigen::Matrix<double, 6, Eigen::Dynamic>* dA) {
  auto s = affineSupportPoints(sup);
  Eigen::Vector2d w[3];
  Eigen::Matrix<double, 2, Eigen::Dynamic> dw[3];
  for (int i = 0; i < 3; ++i) {
    Eigen::Vector3d p = pose.camera_T_link[link] * Eigen::Vector3d(s[i].x(), s[i].y(), 0);
    Eigen::Matrix<double, 2, 3> Jc;
    w[i] = cam.project(p, dA ? &Jc : nullptr);
    if (dA) {
      Matrix3X Jp;
      pointJacobianCamera(model, state, pose, link, p, Jp);
      dw[i] = Jc * Jp;
    }
  }
  return affineFromSupportMotion(sup, w, dw, dA);
}

AffineMap affineFromSupportMotion(const AffineSupport& sup, const Eigen::Vector2d (&w)[3],
                                  const Eigen::Matrix<double, 2, Eigen::Dynamic> (&dw)[3],
                                  Eigen::Matrix<double, 6, Eigen::Dynamic>* dA) {
  AffineMap m = affineFromSupportPixels(sup, w[0], w[1], w[2]);
  if (dA) {
    dA->resize(6, dw[0].cols());
    Eigen::Matrix<double, 2, Eigen::Dynamic> c0 = (dw[1] - dw[0]) / sup.hu;
    Eigen::Matrix<double, 2, Eigen::Dynamic> c1 = (dw[2] - dw[0]) / sup.hv;
    dA->topRows<2>() = c0;
    dA->middleRows<2>(2) = c1;
    dA->bottomRows<2>() = dw[0] - c0 * sup.s0.x() - c1 * sup.s0.y();
  }
  return m;
}

}  // namespace digiteyes
