// Ground-truth scenarios: named, deterministic hand motions with a camera,
// lighting and background, rendered by the independent renderer (render.hpp).
// A scenario is a function of the frame number; SyntheticSequence renders frame
// i of one at a chosen image size and seed. docs/ground-truth.md says what each
// scenario tests.
//
// A SyntheticSequence is immutable after construction; render(i) may be called
// from any thread (the capture thread of a `synth:` source, the synth command).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.hpp"
#include "core/model.hpp"
#include "core/record.hpp"
#include "core/synth/render.hpp"
#include "core/state.hpp"

namespace digiteyes {

// What a scenario says about one frame (cheap: no rendering).
struct ScenarioFrame {
  HandState state;
  std::vector<HandState> blur_states;  // sub-frame poses for motion blur; empty = none
  Lighting light;
  double t = 0;  // seconds
};

struct ScenarioInfo {
  std::string name;
  std::string description;  // one line: what it tests
  std::string model_file;   // relative to the data folder, e.g. "models/two-finger.yaml"
  int frames = 0;
  double fps = 0;
};

// The scenarios, in a fixed order: seed-curl, full-hand, stop-gesture, fast, clutter.
const std::vector<ScenarioInfo>& scenarios();
// Throws InputError "unknown scenario 'x' (valid: a, b, ...)".
const ScenarioInfo& scenarioInfo(const std::string& name);

// One rendered frame: the image and its truth.
struct RenderedFrame {
  cv::Mat image;   // CV_8UC3 BGR
  cv::Mat labels;  // CV_32SC1: link index nearest at each pixel, -1 none
  cv::Mat depth;   // CV_32FC1: mm along the optical axis, 0 where no link
  FrameRecord truth;
};

// How a sequence's hand looks beside the scenario's motion: the closest
// substitute here for hands rendered by others (docs/ground-truth.md "Other
// hands"). The defaults are the scenario as it always was.
struct SynthLook {
  bool plain_skin = false;  // no skin texture: a smooth hand, shading only
  // 0: the model's own hand. N > 0: another person's, drawn from N: the whole
  // hand scaled 0.92-1.08, each finger's bones 0.93-1.07 (each bone +-3% more),
  // its width and thickness 0.88-1.12, the palm 0.95-1.05 each way and its
  // finger anchors moved up to 3 mm in its plane. The truth is that hand's.
  uint64_t person = 0;
};

// The model as person N's hand (SynthLook::person; N = 0: the model itself).
HandModel personModel(const HandModel& model, uint64_t person);

class SyntheticSequence {
 public:
  // `data_dir` is the folder holding models/ (the shipped data folder). Throws
  // InputError for an unknown scenario or a bad size.
  SyntheticSequence(const std::string& scenario, cv::Size size, uint64_t seed,
                    const std::string& data_dir, const SynthLook& look = {});

  int numFrames() const { return info_.frames; }
  double fps() const { return info_.fps; }
  const ScenarioInfo& info() const { return info_; }
  const std::string& modelPath() const { return model_path_; }
  // The hand rendered (with SynthLook::person, not the model file's).
  const HandModel& model() const { return renderer_->model(); }
  const SynthLook& look() const { return look_; }
  Camera camera() const { return renderer_->camera(); }
  const HandRenderer& renderer() const { return *renderer_; }

  // The pose and lighting of frame i (0 <= i < numFrames()).
  ScenarioFrame frame(int i) const;
  RenderedFrame render(int i) const;

 private:
  ScenarioInfo info_;
  std::string model_path_;
  uint64_t seed_ = 0;
  SynthLook look_;
  std::shared_ptr<const HandRenderer> renderer_;
};

}  // namespace digiteyes
