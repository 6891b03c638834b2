// capture/overlay_video: `--overlay-video FILE` for `track` and `detect`: the
// overlay pictures (the same as --overlay-dir's PNGs) as one video file
// through OpenCV's VideoWriter (FFmpeg on Debian 12). Here beside the
// sources because it needs OpenCV's videoio, which core does not link.
//
// Containers and codecs: .mp4 (MPEG-4 Part 2, fourcc mp4v) and .avi (Motion
// JPEG, fourcc MJPG); any other extension is an InputError before any work.
// The frame rate is given (--overlay-fps, else the source's, else 30).
// Written by core/output_file's rules: into a hidden temporary beside the
// target (same extension), renamed over the name by close() only, so a run
// that fails (discard()) leaves no video and one that is killed only the
// hidden temporary, never a video that looks complete; a run that wrote no
// frame leaves none. An interrupted run (SIGINT) or a camera that fails
// keeps its frames, as its JSON lines are kept. Thread-bound (the tracker thread writes;
// close() after the last frame).
#pragma once

#include <memory>
#include <string>

#include <opencv2/core/mat.hpp>
#include <opencv2/videoio.hpp>

#include "core/output_file.hpp"

namespace digiteyes {

class OverlayVideo : public ImageSink {
 public:
  static constexpr double kDefaultFps = 30;
  // Checks the path (extension, an existing writable folder, not a folder)
  // and that the codec opens here; InputError "OPTION PATH: ..." otherwise.
  OverlayVideo(const std::string& path, double fps, const std::string& option = "--overlay-video");
  ~OverlayVideo() override;
  // The first frame fixes the size; a frame of another size is an InputError.
  void write(const cv::Mat& bgr) override;
  void close() override;
  void discard() override;
  std::string report() const override;
  int64_t frames() const { return frames_; }

 private:
  void openWriter(const cv::Size& size);

  std::string path_, option_;
  double fps_;
  int fourcc_ = 0;
  std::unique_ptr<OutputFile> file_;
  cv::VideoWriter writer_;
  cv::Size size_;
  int64_t frames_ = 0;
  bool closed_ = false;
};

}  // namespace digiteyes
