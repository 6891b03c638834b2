// Drawing the model over an image with OpenCV (pose pictures, overlays of
// headless runs). The GLFW view has its own shader overlays; this is for files.
#pragma once

#include <opencv2/core.hpp>

#include "core/camera.hpp"
#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes {

struct DrawOptions {
  bool outlines = true;        // template boundaries, projected exactly
  bool skeleton = true;
  bool keypoint_names = false;
  int thickness = 1;
  // Per link colour (BGR); empty = a colour per chain.
  std::vector<cv::Scalar> link_colors;
};

cv::Scalar chainColor(const std::string& chain);
// Draws into `image` (8-bit BGR) at its own size; the camera is scaled to it.
void drawModel(cv::Mat& image, const HandModel& model, const Camera& camera, const HandState& state,
               const DrawOptions& opt = {});

}  // namespace digiteyes

namespace digiteyes {

// The headless overlay of a tracked frame (like the report's Fig. 15): a tint
// per link over the pixels it owns in the segmentation, the template
// boundaries coloured by visibility rank (most visible brightest), the
// skeleton, a status line, and the legend (drawLinkLegend) bottom left.
void drawTrackOverlay(cv::Mat& image, const HandModel& model, const Camera& camera,
                      const HandState& state, const std::vector<int>& order, bool lost,
                      const std::string& status);

// A legend of the links' colours (chainColor): one row per chain, its colour
// and its links' names ("index: proximal, middle, distal"), and a note that
// brighter outlines are nearer the front, on a dark box with its lower left
// corner at `corner`. Drawn only where it fits in the image; returns the box
// (empty when it did not fit).
cv::Rect drawLinkLegend(cv::Mat& image, const HandModel& model, cv::Point corner);

}  // namespace digiteyes
