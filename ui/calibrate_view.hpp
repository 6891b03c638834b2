// What the calibration window shows (`digiteyes calibrate` with a window), as a
// Scene and Hud for View::draw: the frame; the 3 x 3 coverage grid with the
// cells that views' corners fall in tinted; faint outlines of the views taken
// so far; the detected chessboard corners as discs coloured by what the view
// selector made of this frame, with the board's outline (the first corner
// ringed, for its orientation); a green border flash when a view is taken; and
// the HUD: view count, coverage, steadiness, notices, keys.
//
// No GL and no calibration logic here: the app decides (app/calibrate_window.cpp
// feeds the view selector's results in), this only turns them into shapes.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "ui/scene.hpp"

namespace digiteyes::ui {

// The board in the frame shown, from the view selector's verdict.
enum class BoardState {
  kNone,        // no board found: no markers
  kTaken,       // this frame became a view
  kMoving,      // found, but moved since the frame before: hold still
  kBlurred,     // found, edges too soft
  kTooSimilar,  // steady and sharp, but like a view already taken
  kFull,        // enough views
};
const char* boardStateName(BoardState s);  // "none", "taken", "moving", ...
// Colour of the corner markers and outline (RGB 0..1), for the renderer and tests.
Eigen::Vector3f boardStateRgb(BoardState s);

struct CalibrateDisplay {
  FrameImage frame;
  std::string label;                 // "frame 12" or the file name
  cv::Size pattern;                  // inner corners
  std::vector<cv::Point2f> corners;  // image pixels, row by row; empty: none found
  BoardState state = BoardState::kNone;
  bool sequence = true;  // consecutive frames (steadiness judged), not stills
  int views = 0, min_views = 6, max_views = 40;
  std::vector<std::array<cv::Point2f, 4>> view_outlines;  // outer corners of the views taken
  std::array<int, 9> coverage{};                          // corners per cell, row-major
  std::string empty_cells;                                // "top-left, bottom" ("" if none)
  double since_taken_s = 1e9;  // since the last view was taken (the flash fades)
  std::string notice;          // a yellow line (a view taken, "need 3 more views")
  // When set (calibrating, the result): replaces the count and the board's state.
  std::string status;
  cv::Vec4f status_rgba{1, 1, 1, 1};
  double detect_ms = 0;
};

inline constexpr float kCornerMarkerRadiusPx = 3.5f;  // framebuffer pixels, solid colour
inline constexpr float kCornerRingRadiusPx = 5.0f;    // dark ring under it
inline constexpr double kFlashSeconds = 0.8;
// Tint of a covered cell: alpha grows with its corner count up to the maximum.
inline constexpr float kCoverageTintMaxAlpha = 0.30f;
Eigen::Vector3f coverageTintRgb();

// Fills scene (frame, overlay; no hand) and hud from `d` for a view of
// d.frame's size.
void buildCalibrateScene(const CalibrateDisplay& d, Scene& scene, Hud& hud);

}  // namespace digiteyes::ui
