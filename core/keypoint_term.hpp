// The detector's 2D keypoints as a term of the tracker's energy (issue 17):
// E_kp(q) = sum_k w_k rho(max(0, |f_k(q) - d_k| - tau_k)), f_k the model
// keypoint's pixel (kinematics, then the camera), d_k the detector's, tau_k a
// tolerance (a dead zone: within it the keypoint does not pull; the
// detector's own uncertainty), rho Huber with threshold delta (e^2 / 2
// inside, delta (e - delta / 2) outside). Its Gauss-Newton
// curvature and exact gradient are added to the same H and b as the template
// SSD (method.md §3: one linear system, one solve), in the tracker's update
// parameters (state.hpp's applyUpdate delta). Pure functions.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "core/camera.hpp"
#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes {

struct KeypointObservation {
  int link = -1;             // the model link carrying the keypoint
  Eigen::Vector3d p_link{0, 0, 0};  // its point in the link frame, mm
  Eigen::Vector2d px{0, 0};  // the detector's pixel, in `cam`'s image
  double weight = 1;         // w_k: the detector's confidence times the occlusion factor
  double tolerance_px = 0;   // tau_k, in `cam`'s pixels
};

// E_kp at `s` (pixels of `cam`; delta in the same pixels).
double keypointEnergy(const HandModel& model, const Camera& cam, const HandState& s,
                      const std::vector<KeypointObservation>& obs, double delta_px);

// Adds scale * (J^T W J) to H and scale * (dE_kp/ddelta) to b (W: the Huber
// weights at s, IRLS) and returns scale * E_kp(s). H is n x n, b n.
double addKeypointTerm(const HandModel& model, const Camera& cam, const HandState& s,
                       const std::vector<KeypointObservation>& obs, double delta_px, double scale,
                       Eigen::MatrixXd& H, Eigen::VectorXd& b);

// The weighted mean distance (pixels of `cam`) between the model's keypoints
// at `s` and the observations on the links `links` (all links when empty);
// -1 when none of them is in front of the camera.
double meanKeypointDistance(const HandModel& model, const Camera& cam, const HandState& s,
                            const std::vector<KeypointObservation>& obs, const std::vector<int>& links = {});

// The diagonal of the keypoint term's plain curvature J^T J (unit weights, no
// Huber, no tolerance).
Eigen::VectorXd keypointCurvatureDiagonal(const HandModel& model, const Camera& cam, const HandState& s,
                                          const std::vector<KeypointObservation>& obs, int n);

}  // namespace digiteyes
