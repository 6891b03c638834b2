// The live view's run loop (app/live_view.cpp): source, pipeline, LiveSession (core/session)
// and the GLFW window, wired together. Called by `digiteyes live` on the main
// thread; returns the exit status (4 in test mode when GL reported errors).
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "app/source_cli.hpp"
#include "core/detect/guided_tracker.hpp"

namespace digiteyes {
struct TrackerConfig;
class HandModel;
}  // namespace digiteyes

namespace digiteyes::app {

struct LiveViewOptions {
  std::string source, camera, model, hand, init, record, save_dir = "out/live";
  std::vector<std::string> out;  // --out, each a file or udp://HOST:PORT
  bool save_dir_given = false;  // --save-dir on the command line: checked at the start
  double fov = 60;
  bool test_mode = false;
  bool exit_at_end = false;
  bool detector = true;  // --detector on: auto-alignment (a, and at the start) and re-acquisition
  std::string detector_models;  // --detector-models ("" = the shipped networks)
  std::string evidence_models;  // --evidence-models ("" = detect::evidenceNetworks' default)
  bool detector_flip = false;   // --detector-flip
  int detect_every = 0, detector_wait_ms = 0;  // --detect-every, --detector-wait (as `track`)
  detect::GuideConfig guide;                   // --evidence, --trust-frames, --shape-rate (as `track`)
  std::vector<int> window_pos;
  bool refine = true;  // --no-refine: a capture takes the pose as given (core/align_refine otherwise)
  SourceCliOptions source_options;  // --fps, --loop (as `track`)
};

// `configure` completes the tracker's settings for the model chosen at the
// first frame (TrackingOptions::applyOrder).
int runLiveView(const LiveViewOptions& options, std::shared_ptr<const TrackerConfig> tracker,
                std::function<void(TrackerConfig&, const HandModel&)> configure);

}  // namespace digiteyes::app
