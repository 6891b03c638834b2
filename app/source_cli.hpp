// Source options shared by `track` and `live`: --fps, --loop and --realtime, registered on
// a CLI11 subcommand and applied to SourceOptions and the opened source (the
// one place they are written; both commands call these).
#pragma once

#include <memory>
#include <string>

#include <CLI/CLI.hpp>

#include "capture/source.hpp"

namespace digiteyes::app {

struct SourceCliOptions {
  double fps = 0;     // --fps: cameras: the requested rate; synth:: its rate; folders: timestamps
  bool loop = false;  // --loop: files, folders (and, in `live`, synth:): start again at the end
  bool realtime = false;  // --realtime: files and folders delivered at their frame rate, as a camera

  void add(CLI::App& c);
  // Sets options.fps and options.realtime; throws InputError on a negative or non-finite rate.
  void apply(SourceOptions& options) const;
  // With --loop and a source that ends (`replayable`: a file, a folder, or a
  // synth: source played frame by frame), a source that starts again from
  // the beginning at its end (reopened by openAppSource), frame numbers and
  // times continuing; otherwise `source` unchanged.
  std::unique_ptr<FrameSource> wrap(std::unique_ptr<FrameSource> source, bool replayable,
                                    const std::string& uri, const SourceOptions& options,
                                    const std::string& data_dir) const;
};

}  // namespace digiteyes::app
