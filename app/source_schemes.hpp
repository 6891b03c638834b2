// The --source schemes that need more than capture knows: `synth:<scenario>`,
// the ground-truth renderer (core/synth/scenarios.hpp) played live at the scenario's
// rate (or SourceOptions::fps), frame size from SourceOptions (default 640x480),
// seed 1 as `digiteyes synth` uses, ending after the scenario's last frame.
// Threads: the factories run on the caller's thread; the synth source renders
// on the capture thread (SyntheticSequence::render is thread-safe).
#pragma once

#include <memory>
#include <string>

#include "capture/source.hpp"
#include "core/synth/scenarios.hpp"

namespace digiteyes::app {

// Schemes to pass to openSource; data_dir holds models/ (app::dataPath("")).
SourceSchemes appSourceSchemes(const std::string& data_dir);
// A regular file with an image extension (.png, .jpg, ...): a one-frame source.
bool isImageFile(const std::string& path);
// openSource with appSourceSchemes, and a single image as a one-frame source:
// what every command should call for --source.
std::unique_ptr<FrameSource> openAppSource(const std::string& uri, const SourceOptions& options,
                                           const std::string& data_dir);
// The sequence a `synth:` URI renders (for its camera, model and truth), or
// nullptr when `uri` is not a synth: URI. Throws InputError for an unknown scenario.
std::shared_ptr<const SyntheticSequence> synthSequenceFor(const std::string& uri, const SourceOptions& options,
                                                          const std::string& data_dir);

}  // namespace digiteyes::app
