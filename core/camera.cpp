#include "core/camera.hpp"

#include <cmath>

#include <opencv2/core.hpp>

#include "core/error.hpp"
#include "core/yaml_util.hpp"

namespace digiteyes {

Camera Camera::fromFov(double hfov_deg, int w, int h) {
  Camera c;
  c.width = w;
  c.height = h;
  c.fx = c.fy = 0.5 * w / std::tan(0.5 * hfov_deg * M_PI / 180.0);
  c.cx = 0.5 * w - 0.5;
  c.cy = 0.5 * h - 0.5;
  return c;
}

Camera Camera::scaled(double s) const {
  Camera c = *this;
  c.fx *= s;
  c.fy *= s;
  // Pixel centres: x_s = (x + 0.5) s - 0.5.
  c.cx = (cx + 0.5) * s - 0.5;
  c.cy = (cy + 0.5) * s - 0.5;
  c.width = static_cast<int>(std::lround(width * s));
  c.height = static_cast<int>(std::lround(height * s));
  return c;
}

Eigen::Vector2d Camera::project(const Eigen::Vector3d& p, Eigen::Matrix<double, 2, 3>* J) const {
  const double iz = 1.0 / p.z();
  const double x = p.x() * iz, y = p.y() * iz;
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
  const double yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  if (J) {
    // d radial / d r2
    const double dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2);
    Eigen::Matrix2d Dd;  // d (xd, yd) / d (x, y)
    Dd(0, 0) = radial + x * dradial * 2 * x + 2 * p1 * y + p2 * (6 * x);
    Dd(0, 1) = x * dradial * 2 * y + 2 * p1 * x + p2 * (2 * y);
    Dd(1, 0) = y * dradial * 2 * x + p1 * (2 * x) + 2 * p2 * y;
    Dd(1, 1) = radial + y * dradial * 2 * y + p1 * (6 * y) + 2 * p2 * x;
    Eigen::Matrix<double, 2, 3> Dn;  // d (x, y) / d p
    Dn << iz, 0, -x * iz, 0, iz, -y * iz;
    Eigen::Matrix2d Kd = Eigen::Vector2d(fx, fy).asDiagonal();
    *J = Kd * Dd * Dn;
  }
  return {fx * xd + cx, fy * yd + cy};
}

Eigen::Vector3d Camera::unproject(const Eigen::Vector2d& px) const {
  Eigen::Vector2d d((px.x() - cx) / fx, (px.y() - cy) / fy);
  Eigen::Vector2d u = d;
  for (int it = 0; it < 20 && hasDistortion(); ++it) {
    // Fixed-point iteration of OpenCV's undistortPoints.
    double r2 = u.squaredNorm();
    double radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    double dx = 2 * p1 * u.x() * u.y() + p2 * (r2 + 2 * u.x() * u.x());
    double dy = p1 * (r2 + 2 * u.y() * u.y()) + 2 * p2 * u.x() * u.y();
    u = Eigen::Vector2d((d.x() - dx) / radial, (d.y() - dy) / radial);
  }
  return {u.x(), u.y(), 1.0};
}

Camera loadCamera(const std::string& path) {
  cv::FileStorage fs = openYamlFile(path);
  const std::string o = path + ": ";
  Camera c;
  cv::FileNode km = fs["camera_matrix"];
  if (km.empty()) throw InputError(o + "camera_matrix: missing");
  cv::Mat K = readMatrix(km, o + "camera_matrix");
  if (K.rows != 3 || K.cols != 3 || K.channels() != 1) throw InputError(o + "camera_matrix: expected 3x3");
  K.convertTo(K, CV_64F);
  c.fx = K.at<double>(0, 0);
  c.fy = K.at<double>(1, 1);
  c.cx = K.at<double>(0, 2);
  c.cy = K.at<double>(1, 2);
  if (!(c.fx > 0) || !(c.fy > 0) || !std::isfinite(c.fx) || !std::isfinite(c.fy) || !std::isfinite(c.cx) ||
      !std::isfinite(c.cy))
    throw InputError(o + "camera_matrix: focal lengths must be positive and finite");
  cv::FileNode dn = fs["distortion_coefficients"];
  if (!dn.empty()) {
    cv::Mat D = readMatrix(dn, o + "distortion_coefficients");
    if (D.empty()) D = cv::Mat::zeros(1, 5, CV_64F);  // rows or cols 0: no coefficients (found by tests/fuzz)
    if (D.channels() != 1 || D.total() > 14)
      throw InputError(o + "distortion_coefficients: expected at most 14 numbers (OpenCV's model)");
    D.convertTo(D, CV_64F);
    D = D.reshape(1, 1);
    if (!cv::checkRange(D)) throw InputError(o + "distortion_coefficients: not finite numbers");
    double* d[5] = {&c.k1, &c.k2, &c.p1, &c.p2, &c.k3};
    if (D.cols > 5 && cv::norm(D.colRange(5, D.cols)) > 0)
      throw InputError(o + "distortion_coefficients: only k1 k2 p1 p2 k3 are supported");
    for (int i = 0; i < std::min(5, D.cols); ++i) *d[i] = D.at<double>(0, i);
  }
  // Checked before the conversion to int (out of range it is undefined).
  auto size = [&](const char* key) {
    const double v = readNumber(fs[key], o + key);
    if (!(v >= 1 && v <= 65536) || v != std::floor(v))
      throw InputError(o + key + ": expected a whole number of pixels from 1 to 65536");
    return static_cast<int>(v);
  };
  c.width = size("image_width");
  c.height = size("image_height");
  return c;
}

void saveCamera(const Camera& c, const std::string& path) {
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  if (!fs.isOpened()) throw InputError(path + ": cannot write camera file");
  fs << "image_width" << c.width << "image_height" << c.height;
  cv::Mat K = (cv::Mat_<double>(3, 3) << c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1);
  cv::Mat D = (cv::Mat_<double>(1, 5) << c.k1, c.k2, c.p1, c.p2, c.k3);
  fs << "camera_matrix" << K << "distortion_coefficients" << D;
}

AffineMap affineFromSupportPixels(const AffineSupport& sup, const Eigen::Vector2d& w0,
                                  const Eigen::Vector2d& w1, const Eigen::Vector2d& w2) {
  AffineMap m;
  m.A.col(0) = (w1 - w0) / sup.hu;
  m.A.col(1) = (w2 - w0) / sup.hv;
  m.A.col(2) = w0 - m.A.leftCols<2>() * sup.s0;
  return m;
}

AffineMap affineApproximation(const Camera& cam, const Eigen::Isometry3d& camera_T_link,
                              const AffineSupport& sup) {
  auto s = affineSupportPoints(sup);
  Eigen::Vector2d w[3];
  for (int i = 0; i < 3; ++i) w[i] = cam.project(camera_T_link * Eigen::Vector3d(s[i].x(), s[i].y(), 0));
  return affineFromSupportPixels(sup, w[0], w[1], w[2]);
}

Camera cameraFromOptions(const std::string& camera_path, double fov_deg, int width, int height) {
  if (!camera_path.empty()) return loadCamera(camera_path);
  if (!(fov_deg > 1 && fov_deg < 179)) throw InputError("--fov: expected degrees in (1, 179)");
  return Camera::fromFov(fov_deg, width, height);
}

}  // namespace digiteyes
