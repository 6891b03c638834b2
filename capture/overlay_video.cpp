// --overlay-video through OpenCV's VideoWriter; see overlay_video.hpp.
#include "capture/overlay_video.hpp"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "core/error.hpp"

namespace digiteyes {
namespace {

std::string lowerExtension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext;
}

}  // namespace

OverlayVideo::OverlayVideo(const std::string& path, double fps, const std::string& option)
    : path_(path), option_(option), fps_(fps) {
  const std::string who = option_ + " " + path_ + ": ";
  if (path_.empty()) throw InputError(option_ + ": empty file name");
  if (!(fps_ > 0 && fps_ <= 1000))
    throw InputError(who + "the frame rate must be in (0, 1000], got " + std::to_string(fps_));
  const std::string ext = lowerExtension(path_);
  if (ext == ".mp4")
    fourcc_ = cv::VideoWriter::fourcc('m', 'p', '4', 'v');
  else if (ext == ".avi")
    fourcc_ = cv::VideoWriter::fourcc('M', 'J', 'P', 'G');
  else
    throw InputError(who + "cannot write a video of type '" +
                     (ext.empty() ? std::string("(none)") : ext) +
                     "': use .mp4 (mp4v) or .avi (MJPG)");
  try {
    file_ = std::make_unique<OutputFile>(path_);  // a folder, or a missing folder: InputError
  } catch (const InputError& e) {
    throw InputError(option_ + " " + e.what());
  }
  const std::string dir = std::filesystem::path(file_->path()).parent_path().string();
  if (::access(dir.empty() ? "." : dir.c_str(), W_OK | X_OK) != 0)
    throw InputError(who + "cannot write into the folder " +
                     (dir.empty() ? std::string(".") : dir));
  // The codec and container open here (a small probe, removed): a missing
  // encoder is an error before any frame, not after the first.
  openWriter(cv::Size(64, 48));
  writer_.release();
  std::error_code ec;
  std::filesystem::remove(file_->path(), ec);
}

OverlayVideo::~OverlayVideo() {
  // Not closed (an error, an exception): the temporary goes with file_.
  if (writer_.isOpened()) writer_.release();
}

void OverlayVideo::openWriter(const cv::Size& size) {
  bool ok = false;
  try {
    ok = writer_.open(file_->path(), cv::CAP_FFMPEG, fourcc_, fps_, size, true);
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok)
    throw InputError(option_ + " " + path_ +
                     ": OpenCV cannot open a video writer for it here (FFmpeg)");
}

void OverlayVideo::write(const cv::Mat& bgr) {
  if (closed_) throw InputError(option_ + " " + path_ + ": written after close");
  if (bgr.empty() || bgr.type() != CV_8UC3)
    throw InputError(option_ + " " + path_ + ": expected a colour frame");
  if (frames_ == 0) {
    size_ = bgr.size();
    openWriter(size_);
  } else if (bgr.size() != size_) {
    throw InputError(option_ + " " + path_ + ": frame " + std::to_string(frames_) + " is " +
                     std::to_string(bgr.cols) + "x" + std::to_string(bgr.rows) + ", the video is " +
                     std::to_string(size_.width) + "x" + std::to_string(size_.height));
  }
  writer_.write(bgr);
  ++frames_;
}

void OverlayVideo::close() {
  if (closed_) return;
  closed_ = true;
  if (frames_ == 0) return;  // nothing written: no file (the temporary is gone already)
  writer_.release();
  file_->commit();  // renamed into place; InputError if nothing usable was written
}

void OverlayVideo::discard() {
  closed_ = true;
  frames_ = 0;
  if (writer_.isOpened()) writer_.release();
  file_.reset();  // removes the temporary
}

std::string OverlayVideo::report() const {
  char buf[300];
  std::snprintf(buf, sizeof buf, "%s: %lld frames at %.3g frames/s%s", path_.c_str(),
                static_cast<long long>(frames_), fps_,
                closed_ && frames_ > 0 ? "" : " (not completed)");
  return buf;
}

}  // namespace digiteyes
