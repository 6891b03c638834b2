// Chessboard camera calibration: corner detection, the choice of which frames
// become calibration views (board found, sharp, steady, different enough from the
// views so far), image coverage, OpenCV's calibrateCamera with outlier views
// removed, and the calibration YAML written atomically. Its own library
// (digiteyes_calib) because it links opencv_calib3d, which the tracker library
// does not; `digiteyes calibrate` (app/cmd_calibrate.cpp) and its window
// (app/calibrate_window.cpp) only wire it to a source and a view.
//
// Threads: no shared state. A ViewSelector belongs to the one thread that feeds it
// frames: the calibrate command's loop headless, the window's worker thread with a
// window (app/calibrate_window.hpp). detectChessboard takes 5-150 ms on a 640x480
// frame, so the window runs it off its drawing thread and draws copies of the
// results (the corners coloured by the verdict, views().size(), coverage()).
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/camera.hpp"

namespace digiteyes::calib {

// Inner corners per row (cols) and per column (rows): OpenCV's patternSize. A board
// printed with 10 x 7 squares has 9 x 6 inner corners.
struct BoardGeometry {
  int cols = 0, rows = 0;
  double square_mm = 0;
  cv::Size patternSize() const { return {cols, rows}; }
  int cornerCount() const { return cols * rows; }
  std::vector<cv::Point3f> objectPoints() const;  // row by row, z = 0, mm
};

// "9x6" -> cols 9, rows 6. Throws InputError naming `option` on anything else.
void parseBoardSize(const std::string& text, const std::string& option, BoardGeometry& board);

struct DetectionConfig {
  // Above this image side, find the board on a downscaled copy (findChessboardCorners
  // is slow on large frames without a board) and refine the corners at full size.
  int max_detect_side_px = 1000;
};

struct BoardDetection {
  bool found = false;
  std::vector<cv::Point2f> corners;  // full-resolution pixels, row by row
  // Median 10%-90% rise width of the black-white edges between the corners: about
  // 1.5 px for a sharp image, grows with defocus and motion blur. NaN if unknown.
  double edge_width_px = 0;
  // Not found because the board has more inner corners than asked: its size.
  cv::Size larger_board;
};

// Finds the inner corners (findChessboardCorners, else findChessboardCornersSB; then
// cornerSubPix with a window sized to the corner spacing). `image` is BGR or gray, 8-bit.
BoardDetection detectChessboard(const cv::Mat& image, cv::Size pattern,
                                const DetectionConfig& cfg = {});

enum class ViewVerdict { Accepted, NoBoard, Blurred, Moving, TooSimilar, Full };
const char* verdictText(ViewVerdict v);  // "accepted", "no board", "blurred", ...

// What became of one frame in the calibrate command.
struct FrameVerdict {
  bool unreadable = false;
  BoardDetection detection;
  ViewVerdict verdict = ViewVerdict::NoBoard;
  std::string why;  // as reported: verdictText(verdict), "larger board (10x7)", "unreadable"
  double detect_ms = 0;
};

struct ViewSelectionConfig {
  double max_edge_width_px = 5.0;  // Blurred above this
  // Sequences (video, live): the board must have moved less than this (max over
  // corners) since the previous frame, which must also show the board. <= 0: off.
  double steady_px = 3.0;
  // A view is too similar to an earlier one when it differs from it in none of:
  double min_centre_shift = 0.10;   // board centre moved, fraction of the image diagonal
  double min_scale_change = 0.15;   // board size in the image changed, relative
  double min_tilt_change_deg = 10;  // board tilted differently (from foreshortening)
  int max_views = 40;               // Full after this many
};

// What tells two views apart: where the board is, how big, and how it is tilted.
struct ViewDescriptor {
  Eigen::Vector2d centre_px;
  double size_px = 0;  // sqrt of the area of the outer corners' quadrilateral
  // About sin(tilt) times the image direction toward the board's nearer side, from
  // the foreshortening of the outer quadrilateral (a nominal focal length).
  Eigen::Vector2d tilt = Eigen::Vector2d::Zero();
};

struct CalibrationView {
  std::string label;  // file name or "frame N"
  std::vector<cv::Point2f> corners;
  ViewDescriptor descriptor;
};

// 3 x 3 grid over the image; a cell counts as covered when corners of the views
// fall in it.
struct Coverage {
  std::array<int, 9> corners_per_cell{};  // row-major, top-left first
  int coveredCells() const;
  std::string emptyCellNames() const;  // "top-left, bottom-right" (empty if all covered)
};

// Decides, frame by frame, which detections become calibration views. Offer every
// frame of a sequence in order (with found == false when no board was seen) so that
// steadiness is judged against the frame just before.
class ViewSelector {
 public:
  ViewSelector(cv::Size image_size, cv::Size pattern, ViewSelectionConfig cfg, bool sequence);

  ViewVerdict offer(const BoardDetection& d, const std::string& label);

  const std::vector<CalibrationView>& views() const { return views_; }
  Coverage coverage() const;
  bool full() const { return static_cast<int>(views_.size()) >= cfg_.max_views; }
  ViewDescriptor describe(const std::vector<cv::Point2f>& corners) const;

 private:
  bool similar(const ViewDescriptor& a, const ViewDescriptor& b) const;

  cv::Size image_size_, pattern_;
  ViewSelectionConfig cfg_;
  bool sequence_;
  std::vector<cv::Point2f> previous_corners_;  // of the frame just offered; empty if none
  std::vector<CalibrationView> views_;
};

struct CalibrationConfig {
  int min_views = 6;
  // A view whose RMS error exceeds max(outlier_factor x median, outlier_min_px) is
  // dropped and the calibration rerun (at most outlier_rounds times).
  double outlier_factor = 3.0;
  double outlier_min_px = 0.5;
  int outlier_rounds = 3;
};

struct CalibrationResult {
  Camera camera;
  double rms_px = 0;                      // over all corners of the kept views
  std::vector<CalibrationView> views;     // kept
  std::vector<double> view_rms_px;        // per kept view
  std::vector<CalibrationView> outliers;  // dropped, with their error in the last fit
  std::vector<double> outlier_rms_px;
};

// Runs cv::calibrateCamera (k1 k2 p1 p2 k3) on the views, drops outlier views.
// Throws InputError when fewer than min_views views remain or the fit fails.
CalibrationResult calibrateViews(const std::vector<CalibrationView>& views,
                                 const BoardGeometry& board, cv::Size image_size,
                                 const CalibrationConfig& cfg = {});

// RMS reprojection error (px) of detected corners under `cam`, with the board pose
// fitted by solvePnP: how well a calibration explains a view it was not fitted to.
double reprojectionRmsPx(const Camera& cam, const BoardGeometry& board,
                         const std::vector<cv::Point2f>& corners);

// Writes OpenCV's calibration YAML (core's saveCamera) plus the keys OpenCV's
// calibration sample adds (nr_of_frames, avg_reprojection_error,
// per_view_reprojection_errors, board_width, board_height, square_size,
// calibration_time) to a temporary file beside `path`, reads it back, then renames
// it over `path`: a failed run never leaves a file that looks complete.
void writeCalibrationYaml(const std::string& path, const CalibrationResult& r,
                          const BoardGeometry& board);

// Throws InputError unless `path` ends in .yaml or .yml and its folder exists.
void checkCalibrationOutPath(const std::string& path, const std::string& option);

}  // namespace digiteyes::calib
