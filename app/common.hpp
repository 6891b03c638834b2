// Shared option handling for the subcommands: data-folder defaults, output
// checks, number validators. (Model and camera loading with --hand and --fov:
// core/model.hpp loadModelForHand, core/camera.hpp cameraFromOptions.)
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <opencv2/core/types.hpp>

#include "core/camera.hpp"
#include "core/data_dir.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/model.hpp"

namespace digiteyes {
class FrameSource;
class ImageSink;
class SyntheticSequence;
}  // namespace digiteyes

namespace digiteyes::app {

// The hand detector's settings with the model files in `folder`
// (--detector-models), or the shipped ones when it is "" (the app's data
// folder bound to detect::detectorConfigFor).
detect::DetectorConfig detectorConfig(const std::string& folder, bool flip_average = false);
// The evidence's networks (--evidence-models, detect::evidenceNetworks) beside --detector-models'.
detect::DetectorConfig evidenceConfig(const std::string& evidence, const std::string& detector, bool flip_average);
// --detector-flip's help (track, live, detect).
inline constexpr const char* kDetectorFlipHelp =
    "Also run the landmark network on the crop mirrored left to right and average the two readings "
    "(one more network run per detection; better on asl-hand's real video, worse on rendered hands: "
    "docs/detection.md)";
// Outputs never destroy inputs: throws InputError when `output` (a file or a
// folder, named by `option`) is one of `inputs`, lies inside an input folder,
// or (a folder) contains an input file. Paths compared after resolving
// symlinks and `..`; inputs that are URIs (v4l2:, synth:) are ignored.
void refuseOverwritingInputs(const std::string& option, const std::string& output,
                             const std::vector<std::string>& inputs);
// Command-line numbers are refused, not replaced (issue 18): a CLI11 check
// that the option's text is one finite number in [lo, hi] (whole when
// `whole`), else "expected WHAT, got 'TEXT'". CLI errors exit 2 (app/main.cpp).
CLI::Validator numberIn(double lo, double hi, const std::string& what, bool whole = false);
// 0 (off) or a ratio in (1, hi]: e.g. --recrop-depth-ratio.
CLI::Validator zeroOrRatio(double hi);
// --size WIDTHxHEIGHT (32 to 8192 px each way); InputError naming --size otherwise.
cv::Size parseImageSize(const std::string& s);
// The field of view in degrees, (1, 179), as --fov takes it.
CLI::Validator fovDegrees();

// --overlay-video's frame rate: --overlay-fps when given (> 0), else the
// source's when it knows one, else OverlayVideo::kDefaultFps.
double overlayFps(double given, const FrameSource& source);
// --overlay-video PATH at that rate (nullptr when PATH is ""); InputError on a bad path.
std::unique_ptr<ImageSink> overlayVideoFor(const std::string& path, double overlay_fps, const FrameSource& source);
// The model a command uses: --model, else a synth: source's, else the
// model.yaml of a synth folder (the model its truth is in), else the full hand.
std::string modelPathFor(const std::string& given, const SyntheticSequence* synth, const std::string& source);

// `name` inside the folder `source` when the source is a folder that has it
// (camera.yaml, model.yaml, truth.jsonl of a synth folder), else "".
std::string folderFile(const std::string& source, const std::string& name);

}  // namespace digiteyes::app
