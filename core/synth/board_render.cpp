#include "core/synth/board_render.hpp"

#include <cmath>

#include <Eigen/LU>

namespace digiteyes {

std::vector<Eigen::Vector3d> chessboardCorners(const ChessboardSpec& board) {
  std::vector<Eigen::Vector3d> p;
  p.reserve(static_cast<size_t>(board.inner_cols * board.inner_rows));
  for (int r = 0; r < board.inner_rows; ++r)
    for (int c = 0; c < board.inner_cols; ++c)
      p.emplace_back(c * board.square_mm, r * board.square_mm, 0);
  return p;
}

namespace {

// Undistorted ray (x, y) of a pixel and its Jacobian d ray / d pixel. Camera::unproject's
// fixed-point iteration is polished by Newton steps on project(): the renderer is the
// ground truth, so it must invert the projection to far below a pixel.
void rayOfPixel(const Camera& cam, const Eigen::Vector2d& px, Eigen::Vector2d& ray,
                Eigen::Matrix2d& dray_dpx) {
  Eigen::Vector3d r = cam.unproject(px);
  ray = r.head<2>();
  Eigen::Matrix<double, 2, 3> J;
  for (int it = 0; it < 4; ++it) {
    Eigen::Vector2d e = cam.project(Eigen::Vector3d(ray.x(), ray.y(), 1), &J) - px;
    // At z = 1, d pixel / d (x, y) is the first two columns of d pixel / d p.
    Eigen::Matrix2d Jxy = J.leftCols<2>();
    ray -= Jxy.inverse() * e;
    if (e.norm() < 1e-10) break;
  }
  cam.project(Eigen::Vector3d(ray.x(), ray.y(), 1), &J);
  dray_dpx = J.leftCols<2>().inverse();
}

}  // namespace

cv::Mat renderChessboard(const Camera& cam, const ChessboardSpec& board,
                         const Eigen::Isometry3d& camera_T_board, const BoardRenderOptions& opt) {
  // Board plane point (X, Y, 0) maps to the camera point H (X, Y, 1); a ray d meets
  // the plane at (X, Y, 1) / lambda = H^-1 d, with depth lambda > 0 in front.
  Eigen::Matrix3d H;
  H.col(0) = camera_T_board.linear().col(0);
  H.col(1) = camera_T_board.linear().col(1);
  H.col(2) = camera_T_board.translation();
  const Eigen::Matrix3d Hinv = H.inverse();

  const double s = board.square_mm;
  const double x_lo = -s - board.margin_mm, x_hi = board.inner_cols * s + board.margin_mm;
  const double y_lo = -s - board.margin_mm, y_hi = board.inner_rows * s + board.margin_mm;
  const int n = std::max(1, opt.supersample);

  cv::Mat img(cam.height, cam.width, CV_8UC1);
  for (int i = 0; i < cam.height; ++i) {
    auto* row = img.ptr<uint8_t>(i);
    for (int j = 0; j < cam.width; ++j) {
      Eigen::Vector2d ray;
      Eigen::Matrix2d D;
      rayOfPixel(cam, Eigen::Vector2d(j, i), ray, D);
      const double bg = opt.background + 20 * std::sin(0.05 * j) * std::cos(0.07 * i);
      double sum = 0;
      for (int a = 0; a < n; ++a) {
        for (int b = 0; b < n; ++b) {
          // The distortion is smooth over a pixel: first order is exact to ~1e-4 px.
          Eigen::Vector2d off((b + 0.5) / n - 0.5, (a + 0.5) / n - 0.5);
          Eigen::Vector2d d = ray + D * off;
          Eigen::Vector3d q = Hinv * Eigen::Vector3d(d.x(), d.y(), 1);
          double v = bg;
          if (q.z() > 0) {
            const double X = q.x() / q.z(), Y = q.y() / q.z();
            if (X >= x_lo && X < x_hi && Y >= y_lo && Y < y_hi) {
              v = opt.white;
              if (X >= -s && X < board.inner_cols * s && Y >= -s && Y < board.inner_rows * s) {
                const long ci = static_cast<long>(std::floor(X / s)) + 1;
                const long ri = static_cast<long>(std::floor(Y / s)) + 1;
                if ((ci + ri) % 2 == 0) v = opt.black;
              }
            }
          }
          sum += v;
        }
      }
      row[j] = cv::saturate_cast<uint8_t>(sum / (n * n));
    }
  }
  return img;
}

}  // namespace digiteyes
