// Per-link deformation f_j(q, s) from template coordinates s = (u, v) on the
// link's template plane to image pixels (method.md §2), at one state: the
// report's affine approximation or exact perspective (pinhole: the tracker
// works on undistorted images), with everything the passes need per pixel:
// the inverse map, df/ds, df/dq, and the template boundary in the image (the
// velocity of a vertex: dfdq at its template coordinates).
#pragma once

#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/camera.hpp"
#include "core/kinematics.hpp"
#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes {

enum class Deformation { Affine, Perspective };

using Matrix2X = Eigen::Matrix<double, 2, Eigen::Dynamic>;

struct LinkWarp {
  int link = -1;
  Deformation mode = Deformation::Perspective;
  bool valid = false;  // false when the link is behind the camera
  // Affine: w = A [u v 1]^T.
  Eigen::Matrix<double, 2, 3> A;
  Eigen::Matrix2d A_inv;
  // Perspective: p(s) = P0 + u Pu + v Pv (camera frame, mm); w = pinhole(p).
  Eigen::Vector3d P0, Pu, Pv;
  Eigen::Matrix3d H, H_inv;  // w ~ H [u v 1]^T
  double fx = 0, fy = 0, cx = 0, cy = 0;
  // df/dq(s): affine D0 u + D1 v + D2; perspective Jpi(p(s)) (B0 + u B1 + v B2).
  Matrix2X D[3];
  Matrix3X B[3];
  // Template boundary in the image (df/dq at a vertex: dfdq(poly_uv[k])).
  std::vector<Eigen::Vector2d> poly;
  std::vector<Eigen::Vector2d> poly_uv;  // the same vertices in template coordinates
  cv::Rect bbox;  // pixels the window can touch (includes the ramp)

  Eigen::Vector2d toImage(const Eigen::Vector2d& s) const;
  Eigen::Vector2d toTemplate(const Eigen::Vector2d& w) const;
  Eigen::Matrix2d dfds(const Eigen::Vector2d& s) const;
  void dfdq(const Eigen::Vector2d& s, Matrix2X& out) const;
};

// Warps of every link at `state` for a pinhole camera (distortion ignored).
// `ramp_px` widens each bbox by the window's soft edge.
// `plane_z_mm` (optional, per link) moves each template plane along the link's
// z axis, e.g. onto the skin surface the camera sees instead of the bone axis.
std::vector<LinkWarp> computeWarps(const HandModel& model, const Camera& pinhole,
                                   const HandState& state, Deformation mode, double ramp_px,
                                   const std::vector<double>* plane_z_mm = nullptr);

// Signed distance (px, positive inside) from pixel w to the warp's polygon,
// the closest boundary point's effective outward normal, and the velocity
// df/dq there (interpolated along the edge).
struct BoundaryDistance {
  double d = 0;
  Eigen::Vector2d normal{0, 0};
  int edge = 0;      // edge index (vertex i to i+1)
  double t = 0;      // position along the edge
};
// `orientation`: the sign of the polygon's signed area, or 0 to compute it.
BoundaryDistance signedDistance(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& w,
                                double orientation = 0);
double polygonOrientation(const std::vector<Eigen::Vector2d>& poly);
// signedDistance(poly, w).d where w is inside (the even-odd test), else -1:
// the distance only for inside pixels, and no normal (topLinkAt asks this of
// every texel of a template it captures; the same values as signedDistance's).
double insideDistance(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& w);

}  // namespace digiteyes
