// Frame sources behind one interface, chosen by a URI (`--source`):
//   v4l2:/dev/videoN  (or v4l2:N)   a V4L2 capture device, mmap streaming
//   libcamera:<index or id>         a libcamera camera (index as `digiteyes devices` lists)
//   file:<path> or a plain path     a video file (OpenCV) or a folder of numbered images
//   <scheme>:<rest>                 any scheme the caller registers (app adds synth:)
// Threads: a source is opened and started by whoever creates it, then read()
// only by the one capture thread that owns it (CaptureThread); thread-bound.
// Errors: open()/start() throw InputError with a message naming the source and
// the problem; read() reports failures as ReadStatus::kError with error().
#pragma once

#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/frame.hpp"

namespace digiteyes {

// What the caller asks for; sources take what applies to them.
struct SourceOptions {
  int width = 0;         // 0 = the device's default (V4L2: 640x480 when offered)
  int height = 0;
  double fps = 0;        // live: requested rate (0 = device default); folders/functions: frame rate
                         // used for timestamps and pacing (0 = 30 for timestamps, no pacing)
  std::string format;    // preferred pixel format: "", "yuyv", "mjpeg", "nv12", "grey"
  int buffers = 4;       // V4L2 mmap buffers / libcamera requests
  bool realtime = false; // files and folders: pace at their rate instead of as fast as consumed (then live)
  bool gray = false;     // image folders: 8-bit one-channel frames, cv::COLOR_BGR2GRAY of the colour
                         // image, converted on the capture thread (the tracker's own conversion, moved)
  std::function<void(const std::string&)> log;  // one-line notes (format fallback...); default stderr
};

enum class ReadStatus {
  kFrame,    // `out` holds a new frame (possibly with skipped = true and a note)
  kTimeout,  // nothing within the timeout; call again
  kEnd,      // end of stream (files); no frame
  kError,    // the source failed (device vanished, I/O error); error() says why
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // Opens the device or file and negotiates the format; throws InputError.
  virtual void open() = 0;
  // Starts streaming (live sources); throws InputError.
  virtual void start() {}
  // Stops streaming and returns device buffers; safe to call twice.
  virtual void stop() {}
  // Fills `out` in place (its image buffer is reused when the size matches),
  // waiting up to `timeout` for a frame.
  virtual ReadStatus read(Frame& out, std::chrono::milliseconds timeout) = 0;
  // Live sources produce frames on their own clock and never wait for the
  // consumer (the ring drops the oldest); file sources are consumed at will.
  virtual bool isLive() const = 0;
  // True when Frame::t_ns is CLOCK_MONOTONIC (== std::chrono::steady_clock),
  // so latency can be measured from the driver's timestamp.
  virtual bool monotonicTimestamps() const { return false; }
  // The URI and, after open(), what was negotiated ("v4l2:/dev/video0 vivid 640x480 YUYV 25 fps").
  virtual std::string description() const = 0;
  // The message after read() returned kError.
  const std::string& error() const { return error_; }
  // Negotiated image size (after open()); 0x0 when not known in advance.
  virtual int width() const { return 0; }
  virtual int height() const { return 0; }
  // Frames per second of the stream, the rate its timestamps step by (video
  // files: the container's; folders: --fps or 30); 0 when not known.
  virtual double frameRate() const { return 0; }

 protected:
  std::string error_;
};

// A further scheme for openSource: gets the text after "scheme:".
using SourceFactory =
    std::function<std::unique_ptr<FrameSource>(const std::string& rest, const SourceOptions& options)>;
using SourceSchemes = std::map<std::string, SourceFactory>;

// Chooses the implementation from the URI and opens it (throws InputError).
std::unique_ptr<FrameSource> openSource(const std::string& uri, const SourceOptions& options,
                                        const SourceSchemes& extra = {});

// ---- implementations (usually made through openSource) ----

std::unique_ptr<FrameSource> makeV4l2Source(const std::string& device_path, const SourceOptions& options);
std::unique_ptr<FrameSource> makeLibcameraSource(const std::string& id_or_index, const SourceOptions& options);
std::unique_ptr<FrameSource> makeVideoFileSource(const std::string& path, const SourceOptions& options);
std::unique_ptr<FrameSource> makeImageFolderSource(const std::string& path, const SourceOptions& options);

// Pulls frames from a function: `produce(out, index)` fills `out` (image, and
// t_ns if it has its own clock) and returns false at the end of the sequence.
// With rate_hz > 0 it paces itself at that rate and is live (its frames may be
// dropped by the ring); with rate_hz == 0 it is a file-like source.
class FunctionSource : public FrameSource {
 public:
  using Produce = std::function<bool(Frame& out, int64_t index)>;
  // width/height: the frames' size when known in advance (lets the ring
  // preallocate), else 0.
  FunctionSource(std::string description, Produce produce, double rate_hz, int width = 0, int height = 0);
  void open() override {}
  void start() override;
  ReadStatus read(Frame& out, std::chrono::milliseconds timeout) override;
  bool isLive() const override { return rate_hz_ > 0; }
  bool monotonicTimestamps() const override { return rate_hz_ > 0; }
  std::string description() const override { return description_; }
  int width() const override { return width_; }
  int height() const override { return height_; }
  double frameRate() const override { return rate_hz_; }

 private:
  std::string description_;
  Produce produce_;
  double rate_hz_;
  int width_ = 0, height_ = 0;
  int64_t index_ = 0;
  bool ended_ = false;
  std::chrono::steady_clock::time_point next_;
};

// Sorted image file names of a folder: numbered frames in numeric order
// ("f2.png" before "f10.png"); only image extensions. Throws InputError.
std::vector<std::string> listImageFolder(const std::string& folder);

// ---- device listing (`digiteyes devices`) ----

struct V4l2FrameSize {
  // discrete: min == max; stepwise/continuous: a range with a step
  int min_width = 0, min_height = 0, max_width = 0, max_height = 0, step_width = 0, step_height = 0;
  std::vector<double> fps;           // discrete intervals as rates
  std::string interval_range;        // stepwise/continuous intervals, as text
};
struct V4l2Format {
  std::string fourcc;       // "YUYV"
  std::string description;  // "YUYV 4:2:2"
  bool compressed = false;
  std::vector<V4l2FrameSize> sizes;
};
struct V4l2DeviceInfo {
  std::string path;
  std::string driver, card, bus_info;
  uint32_t capabilities = 0;   // device_caps
  bool is_capture = false;     // single-planar video capture with streaming
  std::string problem;         // why it cannot be used ("" when it can)
  std::vector<V4l2Format> formats;
};
// The /dev/video* nodes in numeric order.
std::vector<std::string> listV4l2Nodes();
// Queries one node; never throws (problems go in `problem`).
V4l2DeviceInfo queryV4l2Device(const std::string& path);

struct LibcameraFormat {
  std::string pixel_format;       // "BGR888"
  std::vector<std::string> sizes; // "640x480", or a range "48x48-4096x2160/+1,+1"
};
struct LibcameraInfo {
  int index = 0;
  std::string id, model;
  std::vector<LibcameraFormat> formats;  // of the viewfinder role
};
// All cameras libcamera sees; `problem` is set when the manager cannot start.
std::vector<LibcameraInfo> listLibcameras(std::string* problem = nullptr);

}  // namespace digiteyes
