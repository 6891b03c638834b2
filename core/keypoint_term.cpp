// The keypoint term (see keypoint_term.hpp).
#include "core/keypoint_term.hpp"

#include <algorithm>
#include <cmath>

#include "core/kinematics.hpp"

namespace digiteyes {

namespace {
double huber(double r, double delta) { return r <= delta ? 0.5 * r * r : delta * (r - 0.5 * delta); }
}  // namespace

double keypointEnergy(const HandModel& model, const Camera& cam, const HandState& s,
                      const std::vector<KeypointObservation>& obs, double delta_px) {
  if (obs.empty()) return 0;
  const Pose pose = forwardKinematics(model, s);
  double e = 0;
  for (const auto& o : obs) {
    const Eigen::Vector3d p = pose.camera_T_link[o.link] * o.p_link;
    if (p.z() <= 1) continue;
    e += o.weight * huber(std::max(0.0, (cam.project(p) - o.px).norm() - o.tolerance_px), delta_px);
  }
  return e;
}

double addKeypointTerm(const HandModel& model, const Camera& cam, const HandState& s,
                       const std::vector<KeypointObservation>& obs, double delta_px, double scale,
                       Eigen::MatrixXd& H, Eigen::VectorXd& b) {
  if (obs.empty() || scale <= 0) return 0;
  const Pose pose = forwardKinematics(model, s);
  double e = 0;
  Eigen::Matrix<double, 2, 3> Jp;
  for (const auto& o : obs) {
    const Eigen::Vector3d p = pose.camera_T_link[o.link] * o.p_link;
    if (p.z() <= 1) continue;
    const Eigen::Vector2d r = cam.project(p, &Jp) - o.px;
    const double rn = r.norm();
    const double ex = rn - o.tolerance_px;  // the part beyond the tolerance
    if (ex <= 0 || rn <= 0) continue;
    // rho(e(r)), e = |r| - tau: gradient rho'(e) r / |r| = (rho'(e) / |r|) J^T r;
    // Gauss-Newton curvature with the same weight along J.
    const double psi = ex <= delta_px ? ex : delta_px;
    const double w = scale * o.weight * psi / rn;
    const Eigen::MatrixXd J = Jp * pointJacobian(model, s, pose, o.link, o.p_link);  // 2 x n
    H.noalias() += w * J.transpose() * J;
    b.noalias() += w * J.transpose() * r;
    e += scale * o.weight * huber(ex, delta_px);
  }
  return e;
}

double meanKeypointDistance(const HandModel& model, const Camera& cam, const HandState& s,
                            const std::vector<KeypointObservation>& obs, const std::vector<int>& links) {
  const Pose pose = forwardKinematics(model, s);
  double sum = 0, w = 0;
  for (const auto& o : obs) {
    if (!links.empty() && std::find(links.begin(), links.end(), o.link) == links.end()) continue;
    const Eigen::Vector3d p = pose.camera_T_link[o.link] * o.p_link;
    if (p.z() <= 1 || !(o.weight > 0)) continue;
    sum += o.weight * (cam.project(p) - o.px).norm();
    w += o.weight;
  }
  return w > 0 ? sum / w : -1;
}

Eigen::VectorXd keypointCurvatureDiagonal(const HandModel& model, const Camera& cam, const HandState& s,
                                          const std::vector<KeypointObservation>& obs, int n) {
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(n);
  std::vector<KeypointObservation> unit = obs;
  for (auto& o : unit) {
    o.weight = 1;
    o.tolerance_px = 0;
    o.px = cam.project(forwardKinematics(model, s).camera_T_link[o.link] * o.p_link) + Eigen::Vector2d(1, 0);
  }
  addKeypointTerm(model, cam, s, unit, 1e9, 1.0, H, b);  // no Huber: the plain curvature
  return H.diagonal();
}

}  // namespace digiteyes
