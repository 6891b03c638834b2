// Forward kinematics and the analytic Jacobian of points on links with respect
// to the state update (state.hpp). Pure functions of (model, state).
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes {

using Matrix3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;

struct Pose {
  std::vector<Eigen::Isometry3d> camera_T_link;  // one per link
  // Per joint: its axis and origin in the camera frame (for Jacobians).
  std::vector<Eigen::Vector3d> joint_axis_camera;
  std::vector<Eigen::Vector3d> joint_origin_camera;
};

Pose forwardKinematics(const HandModel& model, const HandState& state);

// d p_camera / d delta for the point p_link fixed on `link`, 3 x numDofs.
Matrix3X pointJacobian(const HandModel& model, const HandState& state, const Pose& pose, int link,
                       const Eigen::Vector3d& p_link);
// Same, given the point already in the camera frame (it must lie on `link`).
void pointJacobianCamera(const HandModel& model, const HandState& state, const Pose& pose,
                         int link, const Eigen::Vector3d& p_camera, Matrix3X& J);

// All keypoints of the model (keypointNames order), camera frame, mm.
std::vector<Eigen::Vector3d> keypoints3d(const HandModel& model, const Pose& pose);

}  // namespace digiteyes

#include "core/camera.hpp"

namespace digiteyes {

// The per-link affine approximation of perspective (camera.hpp) and its
// derivative: dA (6 x numDofs) holds d vec(A) / d delta, vec column-major.
AffineMap linkAffine(const HandModel& model, const HandState& state, const Pose& pose,
                     const Camera& cam, int link, const AffineSupport& sup,
                     Eigen::Matrix<double, 6, Eigen::Dynamic>* dA = nullptr);

// The same from the support points' pixels w[i] and their velocities dw[i]
// (2 x numDofs), for callers that move the template plane themselves.
AffineMap affineFromSupportMotion(const AffineSupport& sup, const Eigen::Vector2d (&w)[3],
                                  const Eigen::Matrix<double, 2, Eigen::Dynamic> (&dw)[3],
                                  Eigen::Matrix<double, 6, Eigen::Dynamic>* dA);

}  // namespace digiteyes
