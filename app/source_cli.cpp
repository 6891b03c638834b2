// --fps and --loop for `track` and `live`; see source_cli.hpp.
#include "app/source_cli.hpp"

#include <cmath>
#include <functional>

#include "app/common.hpp"
#include "app/source_schemes.hpp"
#include "core/error.hpp"

namespace digiteyes::app {
namespace {

// --loop: plays a file source again from the start at its end; frame numbers
// and times continue across the passes. Runs on the capture thread, so a
// failure to reopen becomes a read error, never an exception.
class LoopingSource final : public FrameSource {
 public:
  using Reopen = std::function<std::unique_ptr<FrameSource>()>;
  LoopingSource(std::unique_ptr<FrameSource> first, Reopen reopen)
      : inner_(std::move(first)), reopen_(std::move(reopen)) {}
  void open() override {}
  void start() override { inner_->start(); }
  void stop() override { inner_->stop(); }
  ReadStatus read(Frame& out, std::chrono::milliseconds timeout) override {
    ReadStatus st = inner_->read(out, timeout);
    if (st == ReadStatus::kEnd && served_this_pass_ > 0) {
      inner_->stop();
      const int64_t period_ns = last_index_ > 0 ? last_t_ns_ / last_index_ : 33'333'333;
      frame_offset_ += last_index_ + 1;
      t_offset_ns_ += last_t_ns_ + period_ns;
      served_this_pass_ = 0;
      try {
        inner_ = reopen_();
        inner_->start();
      } catch (const InputError& e) {
        error_ = std::string("--loop: reopening failed: ") + e.what();
        return ReadStatus::kError;
      }
      st = inner_->read(out, timeout);
    }
    if (st == ReadStatus::kError) error_ = inner_->error();
    if (st == ReadStatus::kFrame) {
      ++served_this_pass_;
      last_index_ = out.index;
      last_t_ns_ = out.t_ns;
      out.index += frame_offset_;
      out.sequence += static_cast<uint64_t>(frame_offset_);
      out.t_ns += t_offset_ns_;
    }
    return st;
  }
  bool isLive() const override { return inner_->isLive(); }
  bool monotonicTimestamps() const override { return false; }
  std::string description() const override { return inner_->description() + ", looped"; }
  int width() const override { return inner_->width(); }
  int height() const override { return inner_->height(); }
  double frameRate() const override { return inner_->frameRate(); }

 private:
  std::unique_ptr<FrameSource> inner_;
  Reopen reopen_;
  int64_t served_this_pass_ = 0, last_index_ = 0, last_t_ns_ = 0, frame_offset_ = 0, t_offset_ns_ = 0;
};

}  // namespace

void SourceCliOptions::add(CLI::App& c) {
  c.add_option("--fps", fps,
               "Cameras: requested frame rate; synth:: its rate; folders: timestamps (default 30)")
      ->check(numberIn(0.01, 1000, "frames/s in [0.01, 1000]"));
  c.add_flag("--loop", loop,
             "Files and folders (live: synth: too): start again at the end (until --max-frames, q or a "
             "signal)");
  c.add_flag("--realtime", realtime,
             "Files and folders: delivered at their frame rate on their own clock, as a camera delivers "
             "frames (the run is live: frames the tracker has no time for are dropped, the detector is not "
             "waited for as with a file); the camera case measured on a recording");
}

void SourceCliOptions::apply(SourceOptions& options) const {
  if (!(fps >= 0) || !std::isfinite(fps)) throw InputError("--fps: expected a positive rate");
  options.fps = fps;
  options.realtime = realtime;
}

std::unique_ptr<FrameSource> SourceCliOptions::wrap(std::unique_ptr<FrameSource> source,
                                                    bool replayable, const std::string& uri,
                                                    const SourceOptions& options,
                                                    const std::string& data_dir) const {
  if (!loop || !replayable) return source;
  return std::make_unique<LoopingSource>(
      std::move(source), [uri, options, data_dir] { return openAppSource(uri, options, data_dir); });
}

}  // namespace digiteyes::app
