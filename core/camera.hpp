// Pinhole camera with OpenCV's radial-tangential distortion (k1, k2, p1, p2, k3),
// read from and written to OpenCV's calibration YAML; projection with its
// analytic Jacobian, and the per-link affine approximation of perspective
// (method.md §2) with its Jacobian. Value type.
#pragma once

#include <array>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace digiteyes {

struct Camera {
  double fx = 500, fy = 500, cx = 320, cy = 240;
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0;
  int width = 640, height = 480;

  // From a horizontal field of view (degrees) and an image size; no distortion.
  static Camera fromFov(double hfov_deg, int width, int height);
  // The same camera for an image scaled by `s` (pyramid levels).
  Camera scaled(double s) const;
  bool hasDistortion() const { return k1 != 0 || k2 != 0 || p1 != 0 || p2 != 0 || k3 != 0; }

  // Pixel of a camera-frame point (z > 0). J (optional) = d pixel / d p.
  Eigen::Vector2d project(const Eigen::Vector3d& p, Eigen::Matrix<double, 2, 3>* J = nullptr) const;
  // Ray direction (z = 1) of a pixel, undoing distortion iteratively.
  Eigen::Vector3d unproject(const Eigen::Vector2d& px) const;
};

// OpenCV calibration YAML: camera_matrix, distortion_coefficients, image_width,
// image_height. Throws InputError naming the file and field.
Camera loadCamera(const std::string& path);
void saveCamera(const Camera& c, const std::string& path);

// Affine map from template coordinates (u, v) on a link's plane to the image:
// w = A [u v 1]^T. It interpolates the exact projection of the template centre
// s0 and of s0 + (hu, 0), s0 + (0, hv): a secant (not tangent) approximation, so
// its derivative needs only first derivatives of the projection.
struct AffineMap {
  Eigen::Matrix<double, 2, 3> A;
  Eigen::Vector2d apply(const Eigen::Vector2d& s) const { return A.leftCols<2>() * s + A.col(2); }
};

struct AffineSupport {
  Eigen::Vector2d s0;   // template centre
  double hu = 10, hv = 10;  // offsets of the two other support points, mm
};

// The three support points in template coordinates, in the order used by the map.
inline std::array<Eigen::Vector2d, 3> affineSupportPoints(const AffineSupport& sup) {
  return {sup.s0, sup.s0 + Eigen::Vector2d(sup.hu, 0), sup.s0 + Eigen::Vector2d(0, sup.hv)};
}
// From the pixels of the three support points.
AffineMap affineFromSupportPixels(const AffineSupport& sup, const Eigen::Vector2d& w0,
                                  const Eigen::Vector2d& w1, const Eigen::Vector2d& w2);
AffineMap affineApproximation(const Camera& cam, const Eigen::Isometry3d& camera_T_link,
                              const AffineSupport& sup);

// The camera file when `camera_path` is given (--camera), else a pinhole of
// `fov_deg` (--fov, degrees in (1, 179)) for frames of width x height.
Camera cameraFromOptions(const std::string& camera_path, double fov_deg, int width, int height);

}  // namespace digiteyes
