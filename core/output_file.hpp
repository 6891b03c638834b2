// Writing whole output files so that a reader never sees half a file and a
// writer never replaces what is not a file of its own (issue 21):
//  - a regular file, or a name that does not exist yet: the bytes go to a
//    hidden temporary in the same folder, are flushed and checked, then the
//    temporary is renamed over the name (atomic on one filesystem);
//  - a symbolic link is followed: its target is written as above and the link
//    stays a link (a dangling link creates its target);
//  - a character device, a FIFO or a socket (/dev/stdout, /dev/full, a pipe):
//    written in place, never renamed over; its write errors are reported;
//  - a folder, or a folder of the name that does not exist: InputError.
// Every failure is an InputError naming the path and the reason; no
// temporary is left behind.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>

namespace digiteyes {

// For writers that want a file name (cv::FileStorage, cv::imwrite): write to
// path() (same extension as the target, so format-by-extension works), then
// commit(). Without commit() the temporary is removed.
class OutputFile {
 public:
  explicit OutputFile(const std::string& target);
  ~OutputFile();
  OutputFile(const OutputFile&) = delete;
  OutputFile& operator=(const OutputFile&) = delete;

  const std::string& path() const { return tmp_; }
  // Moves (or, for a device or FIFO, copies) the written temporary into the target.
  void commit();

 private:
  std::string target_;  // the name to write (a symlink resolved to its target)
  std::string shown_;   // the name as the user gave it, for messages
  std::string tmp_;
  bool special_ = false;  // a device, FIFO or socket: copied into, not renamed over
  bool done_ = false;
};

// The whole of `bytes` into `path` by the rules above.
void writeOutputFile(const std::string& path, const std::string& bytes);

// An image (cv::imwrite, format by the extension) by the same rules; an
// extension OpenCV cannot write is an InputError naming it.
void writeImageFile(const std::string& path, const cv::Mat& image, const std::vector<int>& params = {});

// Checks before any work that `path` could take an image: a known image
// extension, an existing folder, not a folder itself (InputError otherwise).
void checkImageOutput(const std::string& path);

// Creates the output folder `dir` (and its parents) for `option`, and checks
// that it is a writable folder: InputError "OPTION DIR: ..." otherwise.
void makeOutputFolder(const std::string& dir, const std::string& option);

// Writes `bytes` into an open-able existing special file (device, FIFO), in place.
void writeInPlace(const std::string& path, const std::string& bytes, const std::string& shown);

// Where frames go as pictures besides PNG folders: a video file
// (capture/overlay_video.hpp, --overlay-video). Thread-bound: one thread
// writes, close() after the last frame.
class ImageSink {
 public:
  virtual ~ImageSink() = default;
  virtual void write(const cv::Mat& bgr) = 0;
  // Completes the output (renamed into place); without it none is left that looks complete.
  virtual void close() = 0;
  // The run failed: nothing is left (the temporary is removed).
  virtual void discard() = 0;
  virtual std::string report() const { return ""; }  // a line for the summary ("" = none)
};

}  // namespace digiteyes
