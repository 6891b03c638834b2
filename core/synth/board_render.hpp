// Ground-truth renderer of a planar chessboard seen by a Camera (with its
// distortion): for every output pixel, sub-samples are undistorted to rays,
// intersected with the board plane and coloured by the board's pattern, then
// averaged (box-filter anti-aliasing). Used by the calibration tests and by
// any synthetic sequence that needs a board. Pure function; any thread.
#pragma once

#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/camera.hpp"

namespace digiteyes {

// A chessboard of inner_cols x inner_rows inner corners (OpenCV's patternSize),
// i.e. (inner_cols + 1) x (inner_rows + 1) squares, on white paper.
// Board frame: origin at the first inner corner, +x along a row of corners,
// +y along a column, +z into the board (the printed side faces -z).
struct ChessboardSpec {
  int inner_cols = 9, inner_rows = 6;
  double square_mm = 25;
  double margin_mm = 25;  // white paper around the outer squares (detectors need a quiet zone)
};

// Board-frame positions (z = 0) of the inner corners, row by row: the order of
// OpenCV's findChessboardCorners and the object points calibrateCamera expects.
std::vector<Eigen::Vector3d> chessboardCorners(const ChessboardSpec& board);

struct BoardRenderOptions {
  int supersample = 4;  // n x n sub-samples per pixel
  uint8_t black = 25, white = 225;
  // Background (rays that miss the paper): a smooth, low-contrast pattern around
  // `background` grey so it is not a flat field a detector could treat specially.
  uint8_t background = 110;
};

// 8-bit gray image of cam.width x cam.height. Pixel (i, j) covers
// [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5] (OpenCV's pixel-centre convention).
cv::Mat renderChessboard(const Camera& cam, const ChessboardSpec& board,
                         const Eigen::Isometry3d& camera_T_board,
                         const BoardRenderOptions& opt = {});

}  // namespace digiteyes
