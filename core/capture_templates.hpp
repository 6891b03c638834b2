// Capturing link templates from a frame at a known state (method.md §2): for
// every texel of each link's template plane, the LoG-filtered frame is
// sampled where the deformation puts it (inverse warp of the projected
// region); texels hidden by a link earlier in the visibility order are marked
// unknown.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.hpp"
#include "core/model.hpp"
#include "core/state.hpp"
#include "core/templates.hpp"
#include "core/warp.hpp"

namespace digiteyes {

struct CaptureConfig {
  double texel_px = 1.0;   // texel size in image pixels at capture
  double margin_px = 3.0;  // captured beyond the boundary (the window ramp needs it)
};

// Captures one level's views (appended as a new view when `views` already has some).
void captureLevel(const HandModel& model, const Camera& pinhole_level, const HandState& state,
                  Deformation mode, const cv::Mat& log_image, const std::vector<int>& order,
                  double ramp_px, const CaptureConfig& cfg, TemplateLevel& level,
                  const std::vector<bool>* only_links = nullptr,
                  const std::vector<double>* plane_z_mm = nullptr);

// The link at pixel w: the first link in `order` whose window covers it more
// than half, or -1.
int topLinkAt(const std::vector<LinkWarp>& warps, const std::vector<int>& order,
              const Eigen::Vector2d& w, double ramp_px);

}  // namespace digiteyes
