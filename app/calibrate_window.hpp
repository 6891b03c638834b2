// The window of `digiteyes calibrate` (app/cmd_calibrate.cpp decides when it
// is used): the frames with the detected corners, the view count, the coverage
// and the steadiness, drawn by ui/calibrate_view.hpp in the live view's window.
//
// Threads: a worker thread calls `step` once per frame (read, detect, offer to
// the view selector: the command's own per-frame code) and, when collecting
// ends, `finish` (report, calibrate, write the file); it owns every piece of
// calibration state. The main thread owns the window: it draws copies of the
// newest step and turns keys into commands (finish, calibrate now) that the
// worker reads between frames. The main thread writes stdout only while the
// worker collects (the worker's lines are handed over with each step) and after
// it has finished, so the two never interleave.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/calib/calibration.hpp"

namespace digiteyes::app {

struct CalibrateWindowOptions {
  std::string title = "digiteyes calibrate";
  cv::Size pattern;
  int min_views = 6, max_views = 40;
  bool sequence = true;
  // Files: every frame is drawn (the worker waits for the window). Cameras: the
  // newest frame is, and the worker never waits.
  bool every_frame = false;
  bool test_mode = false;  // GL debug output, exit 4 on GL errors, JSON events on stdout
  std::string test_shots;  // test mode: framebuffer PNGs here when what is shown changes
  std::vector<int> window_pos;
};

// One frame, as the worker hands it to the window.
struct CalibrationStep {
  int64_t index = -1;
  std::string label;
  bool unreadable = false;
  cv::Mat image;  // the step's own copy
  calib::FrameVerdict verdict;
  int views = 0;
  calib::Coverage coverage;
  std::vector<std::vector<cv::Point2f>> view_corners;  // of the views taken so far
  std::string log;                                     // lines for stdout
};

// Fills one step; false when no more frames come or are wanted (the step is then
// still shown if it has an image). `cancelled` is true once the user finished.
using CalibrationStepFn =
    std::function<bool(CalibrationStep&, const std::function<bool()>& cancelled)>;
// Reports, calibrates and writes the file; returns a one-line summary or throws.
using CalibrationFinishFn = std::function<std::string()>;

// Runs the window until the calibration is written (exit status 0; 4 in test
// mode after GL errors) or fails (rethrows finish's InputError).
int runCalibrateWindow(const CalibrateWindowOptions& options, const CalibrationStepFn& step,
                       const CalibrationFinishFn& finish);

}  // namespace digiteyes::app
