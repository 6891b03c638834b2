// V4L2 capture: capability query, format/size/interval enumeration and
// negotiation, mmap streaming, poll with timeout, conversion to BGR into the
// caller's preallocated frame, and the device listing for `digiteyes devices`.
#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <dirent.h>
#include <iostream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/source.hpp"
#include "core/error.hpp"

namespace digiteyes {
namespace {

std::string fourccText(uint32_t f) {
  std::string s;
  for (int i = 0; i < 4; ++i) {
    char c = static_cast<char>((f >> (8 * i)) & 0xff);
    s += (c >= 32 && c < 127) ? c : '?';
  }
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

// ioctl that retries on EINTR; returns 0 or -1 with errno.
int xioctl(int fd, unsigned long request, void* arg) {
  int r;
  do {
    r = ::ioctl(fd, request, arg);
  } while (r == -1 && errno == EINTR);
  return r;
}

std::string errnoText(int e) { return std::string(std::strerror(e)); }

std::string capsText(uint32_t caps) {
  static const std::pair<uint32_t, const char*> kNames[] = {
      {V4L2_CAP_VIDEO_CAPTURE, "video capture"},
      {V4L2_CAP_VIDEO_CAPTURE_MPLANE, "video capture (multi-planar)"},
      {V4L2_CAP_VIDEO_OUTPUT, "video output"},
      {V4L2_CAP_VIDEO_OUTPUT_MPLANE, "video output (multi-planar)"},
      {V4L2_CAP_VIDEO_M2M, "memory-to-memory"},
      {V4L2_CAP_VIDEO_M2M_MPLANE, "memory-to-memory (multi-planar)"},
      {V4L2_CAP_VIDEO_OVERLAY, "overlay"},
      {V4L2_CAP_VBI_CAPTURE, "VBI capture"},
      {V4L2_CAP_VBI_OUTPUT, "VBI output"},
      {V4L2_CAP_SLICED_VBI_CAPTURE, "sliced VBI capture"},
      {V4L2_CAP_RDS_CAPTURE, "RDS capture"},
      {V4L2_CAP_TUNER, "tuner"},
      {V4L2_CAP_AUDIO, "audio"},
      {V4L2_CAP_RADIO, "radio"},
      {V4L2_CAP_MODULATOR, "modulator"},
      {V4L2_CAP_SDR_CAPTURE, "SDR capture"},
      {V4L2_CAP_SDR_OUTPUT, "SDR output"},
      {V4L2_CAP_META_CAPTURE, "metadata capture"},
      {V4L2_CAP_META_OUTPUT, "metadata output"},
      {V4L2_CAP_TOUCH, "touch"},
      {V4L2_CAP_READWRITE, "read/write"},
      {V4L2_CAP_STREAMING, "streaming"},
      {V4L2_CAP_IO_MC, "media-controller"},
  };
  std::string s;
  for (const auto& [bit, name] : kNames)
    if (caps & bit) s += (s.empty() ? "" : ", ") + std::string(name);
  return s.empty() ? "none" : s;
}

// The pixel formats we convert to BGR, in the order we prefer them when the
// caller has no preference (uncompressed first: no decode cost, no artefacts).
struct KnownFormat {
  uint32_t fourcc;
  const char* name;  // as in SourceOptions::format
};
const KnownFormat kKnownFormats[] = {
    {V4L2_PIX_FMT_YUYV, "yuyv"},  {V4L2_PIX_FMT_NV12, "nv12"},  {V4L2_PIX_FMT_MJPEG, "mjpeg"},
    {V4L2_PIX_FMT_UYVY, "uyvy"},  {V4L2_PIX_FMT_BGR24, "bgr24"}, {V4L2_PIX_FMT_RGB24, "rgb24"},
    {V4L2_PIX_FMT_GREY, "grey"},
};

uint32_t fourccForName(const std::string& name) {
  std::string n;
  for (char c : name) n += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (n == "mjpg" || n == "jpeg") n = "mjpeg";
  if (n == "gray" || n == "y8") n = "grey";
  for (const auto& k : kKnownFormats)
    if (n == k.name) return k.fourcc;
  return 0;
}

std::vector<V4l2FrameSize> enumSizes(int fd, uint32_t fourcc) {
  std::vector<V4l2FrameSize> out;
  v4l2_frmsizeenum fs{};
  fs.pixel_format = fourcc;
  for (fs.index = 0; xioctl(fd, VIDIOC_ENUM_FRAMESIZES, &fs) == 0; ++fs.index) {
    V4l2FrameSize s;
    if (fs.type == V4L2_FRMSIZE_TYPE_DISCRETE) {
      s.min_width = s.max_width = static_cast<int>(fs.discrete.width);
      s.min_height = s.max_height = static_cast<int>(fs.discrete.height);
    } else {
      s.min_width = static_cast<int>(fs.stepwise.min_width);
      s.max_width = static_cast<int>(fs.stepwise.max_width);
      s.min_height = static_cast<int>(fs.stepwise.min_height);
      s.max_height = static_cast<int>(fs.stepwise.max_height);
      s.step_width = fs.type == V4L2_FRMSIZE_TYPE_CONTINUOUS ? 1 : static_cast<int>(fs.stepwise.step_width);
      s.step_height = fs.type == V4L2_FRMSIZE_TYPE_CONTINUOUS ? 1 : static_cast<int>(fs.stepwise.step_height);
    }
    v4l2_frmivalenum fi{};
    fi.pixel_format = fourcc;
    fi.width = static_cast<uint32_t>(s.max_width);  // intervals of the largest size of a range
    fi.height = static_cast<uint32_t>(s.max_height);
    for (fi.index = 0; xioctl(fd, VIDIOC_ENUM_FRAMEINTERVALS, &fi) == 0; ++fi.index) {
      if (fi.type == V4L2_FRMIVAL_TYPE_DISCRETE) {
        if (fi.discrete.numerator > 0)
          s.fps.push_back(static_cast<double>(fi.discrete.denominator) / fi.discrete.numerator);
      } else {
        std::ostringstream r;
        r << fi.stepwise.min.numerator << "/" << fi.stepwise.min.denominator << "s to "
          << fi.stepwise.max.numerator << "/" << fi.stepwise.max.denominator << "s";
        s.interval_range = r.str();
        break;
      }
    }
    out.push_back(s);
    if (fs.type != V4L2_FRMSIZE_TYPE_DISCRETE) break;
  }
  return out;
}

std::vector<V4l2Format> enumFormats(int fd) {
  std::vector<V4l2Format> out;
  v4l2_fmtdesc fd_desc{};
  fd_desc.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  for (fd_desc.index = 0; xioctl(fd, VIDIOC_ENUM_FMT, &fd_desc) == 0; ++fd_desc.index) {
    V4l2Format f;
    f.fourcc = fourccText(fd_desc.pixelformat);
    f.description = reinterpret_cast<const char*>(fd_desc.description);
    f.compressed = (fd_desc.flags & V4L2_FMT_FLAG_COMPRESSED) != 0;
    f.sizes = enumSizes(fd, fd_desc.pixelformat);
    out.push_back(std::move(f));
  }
  return out;
}

bool sizeOffered(const std::vector<V4l2FrameSize>& sizes, int w, int h) {
  for (const auto& s : sizes) {
    if (w < s.min_width || w > s.max_width || h < s.min_height || h > s.max_height) continue;
    if (s.step_width > 0 && (w - s.min_width) % s.step_width) continue;
    if (s.step_height > 0 && (h - s.min_height) % s.step_height) continue;
    return true;
  }
  return false;
}

std::string sizesText(const std::vector<V4l2FrameSize>& sizes) {
  std::ostringstream o;
  for (const auto& s : sizes) {
    if (o.tellp() > 0) o << " ";
    if (s.min_width == s.max_width && s.min_height == s.max_height)
      o << s.min_width << "x" << s.min_height;
    else
      o << s.min_width << "x" << s.min_height << "-" << s.max_width << "x" << s.max_height << "/+" << s.step_width
        << ",+" << s.step_height;
  }
  return o.str();
}

// Opens a node and checks it is a V4L2 single-planar capture device with
// streaming. Returns the fd, or -1 with `problem` set.
int openCaptureNode(const std::string& path, v4l2_capability& cap, uint32_t& caps, std::string& problem) {
  int fd = ::open(path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    int e = errno;
    if (e == ENOENT || e == ENXIO || e == ENODEV)
      problem = "no such device (" + errnoText(e) + "; `digiteyes devices` lists the cameras)";
    else if (e == EACCES || e == EPERM)
      problem = "permission denied (is the user in group 'video'?)";
    else
      problem = "cannot open: " + errnoText(e);
    return -1;
  }
  struct stat st {};
  if (fstat(fd, &st) == 0 && !S_ISCHR(st.st_mode)) {
    problem = "not a V4L2 device (not a character device node)";
    ::close(fd);
    return -1;
  }
  std::memset(&cap, 0, sizeof cap);
  if (xioctl(fd, VIDIOC_QUERYCAP, &cap) != 0) {
    problem = "not a V4L2 video device (VIDIOC_QUERYCAP: " + errnoText(errno) + ")";
    ::close(fd);
    return -1;
  }
  caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
  std::string who = std::string("driver ") + reinterpret_cast<const char*>(cap.driver) + ", card '" +
                    reinterpret_cast<const char*>(cap.card) + "'";
  if (!(caps & V4L2_CAP_VIDEO_CAPTURE)) {
    if (caps & V4L2_CAP_VIDEO_CAPTURE_MPLANE)
      problem = "multi-planar video capture is not supported (" + who + ")";
    else
      problem = "not a video capture device (" + who + "; capabilities: " + capsText(caps) + ")";
  } else if (!(caps & V4L2_CAP_STREAMING)) {
    problem = "no streaming I/O (" + who + "; capabilities: " + capsText(caps) + ")";
  }
  return fd;
}

class V4l2Source final : public FrameSource {
 public:
  V4l2Source(std::string path, SourceOptions options) : path_(std::move(path)), options_(std::move(options)) {}
  ~V4l2Source() override {
    stop();
    if (fd_ >= 0) ::close(fd_);
  }

  void open() override {
    std::string problem;
    v4l2_capability cap{};
    uint32_t caps = 0;
    fd_ = openCaptureNode(path_, cap, caps, problem);
    if (fd_ < 0 || !problem.empty()) fail(problem);
    driver_ = reinterpret_cast<const char*>(cap.driver);
    card_ = reinterpret_cast<const char*>(cap.card);
    has_timeperframe_ = false;
    negotiateFormat();
    negotiateRate();
  }

  void start() override {
    if (streaming_) return;
    v4l2_requestbuffers req{};
    req.count = static_cast<uint32_t>(std::max(2, options_.buffers));
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    if (xioctl(fd_, VIDIOC_REQBUFS, &req) != 0) fail("VIDIOC_REQBUFS (mmap) failed: " + errnoText(errno));
    if (req.count < 2) fail("the driver gave only " + std::to_string(req.count) + " buffer(s)");
    buffers_.resize(req.count);
    for (uint32_t i = 0; i < req.count; ++i) {
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      b.index = i;
      if (xioctl(fd_, VIDIOC_QUERYBUF, &b) != 0) fail("VIDIOC_QUERYBUF failed: " + errnoText(errno));
      void* p = ::mmap(nullptr, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
      if (p == MAP_FAILED) fail("mmap of buffer " + std::to_string(i) + " failed: " + errnoText(errno));
      buffers_[i] = {p, b.length};
    }
    for (uint32_t i = 0; i < req.count; ++i) {
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      b.index = i;
      if (xioctl(fd_, VIDIOC_QBUF, &b) != 0) fail("VIDIOC_QBUF failed: " + errnoText(errno));
    }
    v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_STREAMON, &type) != 0) fail("VIDIOC_STREAMON failed: " + errnoText(errno));
    streaming_ = true;
  }

  void stop() override {
    if (fd_ < 0) return;
    if (streaming_) {
      v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      xioctl(fd_, VIDIOC_STREAMOFF, &type);  // fails harmlessly when the device vanished
      streaming_ = false;
    }
    for (auto& b : buffers_)
      if (b.data) ::munmap(b.data, b.length);
    if (!buffers_.empty()) {
      buffers_.clear();
      v4l2_requestbuffers req{};
      req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      req.memory = V4L2_MEMORY_MMAP;
      xioctl(fd_, VIDIOC_REQBUFS, &req);
    }
  }

  ReadStatus read(Frame& out, std::chrono::milliseconds timeout) override {
    if (!streaming_) return setError("read before start");
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      auto now = std::chrono::steady_clock::now();
      // Poll in short slices so a vanished device (which may never wake the
      // poll) is noticed within ~100 ms by the liveness check below.
      auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - now).count();
      int slice = static_cast<int>(std::clamp<long long>(left, 0, 100));
      pollfd p{fd_, POLLIN, 0};
      int r = ::poll(&p, 1, slice);
      if (r < 0) {
        if (errno == EINTR) continue;
        return setError("poll failed: " + errnoText(errno));
      }
      if (r == 0) {
        if (!deviceAlive()) return vanished(ENODEV);
        if (std::chrono::steady_clock::now() >= deadline) return ReadStatus::kTimeout;
        continue;
      }
      if (p.revents & (POLLERR | POLLHUP | POLLNVAL)) {
        if (!deviceAlive()) return vanished(ENODEV);
        if (p.revents & POLLNVAL) return setError("poll: file descriptor no longer valid");
        // POLLERR while alive: the queue has an error; DQBUF below says which.
      }
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      if (xioctl(fd_, VIDIOC_DQBUF, &b) != 0) {
        int e = errno;
        if (e == EAGAIN) continue;  // woken without a buffer (spurious or an event)
        if (!deviceAlive() || e == ENODEV) return vanished(e);
        if (e == EIO && ++eio_count_ < 10) continue;  // transient (signal loss); the driver requeues
        return setError("VIDIOC_DQBUF failed: " + errnoText(e));
      }
      eio_count_ = 0;
      if (b.index >= buffers_.size()) return setError("driver returned an unknown buffer index");
      monotonic_ = (b.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
      convert(b, out);
      // Give the buffer straight back to the driver; `out` owns its own pixels.
      if (xioctl(fd_, VIDIOC_QBUF, &b) != 0) {
        int e = errno;
        if (!deviceAlive() || e == ENODEV) return vanished(e);
        return setError("VIDIOC_QBUF failed: " + errnoText(e));
      }
      return ReadStatus::kFrame;
    }
  }

  bool isLive() const override { return true; }
  bool monotonicTimestamps() const override { return monotonic_; }
  int width() const override { return width_; }
  int height() const override { return height_; }
  std::string description() const override {
    std::ostringstream o;
    o << "v4l2:" << path_;
    if (!driver_.empty()) {
      o << " (" << driver_ << ", '" << card_ << "') " << width_ << "x" << height_ << " " << fourccText(fourcc_);
      if (fps_ > 0) o << " " << fps_ << " fps";
    }
    return o.str();
  }

 private:
  struct Mapped {
    void* data = nullptr;
    size_t length = 0;
  };

  [[noreturn]] void fail(const std::string& what) const { throw InputError("v4l2:" + path_ + ": " + what); }
  ReadStatus setError(const std::string& what) {
    error_ = "v4l2:" + path_ + ": " + what;
    return ReadStatus::kError;
  }
  ReadStatus vanished(int e) {
    return setError("device vanished (" + errnoText(e == ENODEV ? ENODEV : e) + ") after " + std::to_string(frames_) +
                    " frames");
  }
  // A cheap ioctl that a removed device answers with ENODEV.
  bool deviceAlive() const {
    v4l2_capability cap{};
    return !(xioctl(fd_, VIDIOC_QUERYCAP, &cap) != 0 && errno == ENODEV);
  }
  void log(const std::string& msg) const {
    if (options_.log)
      options_.log(msg);
    else
      std::cerr << "digiteyes: " << msg << "\n";
  }

  void negotiateFormat() {
    const std::vector<V4l2Format> offered = enumFormats(fd_);
    auto sizesOf = [&](uint32_t fourcc) -> const std::vector<V4l2FrameSize>* {
      for (const auto& f : offered)
        if (f.fourcc == fourccText(fourcc)) return &f.sizes;
      return nullptr;
    };
    std::vector<uint32_t> order;
    uint32_t wanted = 0;
    if (!options_.format.empty()) {
      wanted = fourccForName(options_.format);
      if (!wanted) {
        std::string names;
        for (const auto& k : kKnownFormats) names += std::string(names.empty() ? "" : ", ") + k.name;
        fail("unknown pixel format '" + options_.format + "' (supported: " + names + ")");
      }
      order.push_back(wanted);
    }
    for (const auto& k : kKnownFormats)
      if (k.fourcc != wanted) order.push_back(k.fourcc);

    int w = options_.width, h = options_.height;
    if ((w > 0) != (h > 0)) fail("give both width and height (got " + std::to_string(w) + "x" + std::to_string(h) + ")");
    uint32_t chosen = 0;
    for (uint32_t f : order) {
      const auto* sizes = sizesOf(f);
      if (!sizes) continue;
      if (w > 0) {
        if (sizes->empty() || sizeOffered(*sizes, w, h)) {  // no size list: let S_FMT decide
          chosen = f;
          break;
        }
      } else {
        chosen = f;
        break;
      }
    }
    if (!chosen) {
      // Formats we convert, grouped by their size lists (drivers often offer
      // the same sizes for every format); the others are only counted.
      std::vector<std::pair<std::string, std::string>> groups;  // sizes -> fourccs
      std::string others;
      for (const auto& f : offered) {
        bool known = false;
        for (const auto& k : kKnownFormats) known = known || f.fourcc == fourccText(k.fourcc);
        if (!known) {
          others += (others.empty() ? "" : " ") + f.fourcc;
          continue;
        }
        const std::string sz = sizesText(f.sizes);
        auto g = std::find_if(groups.begin(), groups.end(), [&](const auto& p) { return p.first == sz; });
        if (g == groups.end())
          groups.emplace_back(sz, f.fourcc);
        else
          g->second += " " + f.fourcc;
      }
      std::string have;
      for (const auto& [sz, names] : groups) have += (have.empty() ? "" : "; ") + names + ": " + sz;
      if (have.empty()) have = "no format we can convert";
      if (!others.empty()) have += "; formats we cannot convert: " + others;
      if (w > 0) fail("unsupported size " + std::to_string(w) + "x" + std::to_string(h) + " (offered: " + have + ")");
      fail("no supported pixel format (offered: " + have + ")");
    }
    if (wanted && chosen != wanted) {
      log("v4l2:" + path_ + ": " + fourccText(wanted) + (sizesOf(wanted) ? " not offered at that size" : " not offered") +
          " by " + driver_ + "; using " + fourccText(chosen));
    }
    const auto* sizes = sizesOf(chosen);
    if (w <= 0) {
      // Default: 640x480 when offered (the tracker's usual size), else the current format.
      v4l2_format cur{};
      cur.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      xioctl(fd_, VIDIOC_G_FMT, &cur);
      if (sizes && sizeOffered(*sizes, 640, 480)) {
        w = 640, h = 480;
      } else if (cur.fmt.pix.width > 0 && (!sizes || sizes->empty() ||
                                           sizeOffered(*sizes, static_cast<int>(cur.fmt.pix.width),
                                                       static_cast<int>(cur.fmt.pix.height)))) {
        w = static_cast<int>(cur.fmt.pix.width), h = static_cast<int>(cur.fmt.pix.height);
      } else if (sizes && !sizes->empty()) {
        w = sizes->front().max_width, h = sizes->front().max_height;
      } else {
        fail("cannot choose a frame size (none enumerated)");
      }
    }
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.width = static_cast<uint32_t>(w);
    fmt.fmt.pix.height = static_cast<uint32_t>(h);
    fmt.fmt.pix.pixelformat = chosen;
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (xioctl(fd_, VIDIOC_S_FMT, &fmt) != 0) {
      if (errno == EBUSY) fail("device busy (another program is capturing from it)");
      fail("VIDIOC_S_FMT " + fourccText(chosen) + " " + std::to_string(w) + "x" + std::to_string(h) +
           " failed: " + errnoText(errno));
    }
    if (fmt.fmt.pix.pixelformat != chosen)
      fail("driver refused " + fourccText(chosen) + " (gave " + fourccText(fmt.fmt.pix.pixelformat) + ")");
    if (static_cast<int>(fmt.fmt.pix.width) != w || static_cast<int>(fmt.fmt.pix.height) != h)
      fail("unsupported size " + std::to_string(w) + "x" + std::to_string(h) + " (driver adjusted it to " +
           std::to_string(fmt.fmt.pix.width) + "x" + std::to_string(fmt.fmt.pix.height) + ")");
    if (fmt.fmt.pix.field != V4L2_FIELD_NONE && fmt.fmt.pix.field != V4L2_FIELD_ANY)
      log("v4l2:" + path_ + ": interlaced field order " + std::to_string(fmt.fmt.pix.field) +
          "; frames are used as delivered");
    fourcc_ = chosen;
    width_ = w;
    height_ = h;
    bytes_per_line_ = static_cast<int>(fmt.fmt.pix.bytesperline);
    size_image_ = fmt.fmt.pix.sizeimage;
    const int bpp = (chosen == V4L2_PIX_FMT_YUYV || chosen == V4L2_PIX_FMT_UYVY) ? 2
                    : (chosen == V4L2_PIX_FMT_BGR24 || chosen == V4L2_PIX_FMT_RGB24) ? 3
                                                                                     : 1;
    if (chosen != V4L2_PIX_FMT_MJPEG && bytes_per_line_ < w * bpp) bytes_per_line_ = w * bpp;
  }

  void negotiateRate() {
    v4l2_streamparm parm{};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_G_PARM, &parm) == 0)
      has_timeperframe_ = (parm.parm.capture.capability & V4L2_CAP_TIMEPERFRAME) != 0;
    if (options_.fps > 0) {
      if (!has_timeperframe_) {
        log("v4l2:" + path_ + ": the driver does not support setting the frame rate; using its own");
      } else {
        // Ask for the nearest enumerated rate; drivers round, G_PARM tells the truth.
        double want = options_.fps, best = want;
        for (const auto& s : enumSizes(fd_, fourcc_))
          if (s.min_width <= width_ && width_ <= s.max_width && s.min_height <= height_ && height_ <= s.max_height)
            for (double f : s.fps)
              if (std::abs(f - want) < std::abs(best - want) || best == want) best = f;
        parm = {};
        parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        parm.parm.capture.timeperframe.numerator = 1000;
        parm.parm.capture.timeperframe.denominator = static_cast<uint32_t>(std::lround(best * 1000));
        if (xioctl(fd_, VIDIOC_S_PARM, &parm) != 0) log("v4l2:" + path_ + ": VIDIOC_S_PARM failed: " + errnoText(errno));
      }
    }
    parm = {};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_G_PARM, &parm) == 0 && parm.parm.capture.timeperframe.numerator > 0)
      fps_ = static_cast<double>(parm.parm.capture.timeperframe.denominator) / parm.parm.capture.timeperframe.numerator;
    if (options_.fps > 0 && fps_ > 0 && std::abs(fps_ - options_.fps) > 0.01 * options_.fps)
      log("v4l2:" + path_ + ": " + std::to_string(options_.fps) + " fps not offered at " + std::to_string(width_) + "x" +
          std::to_string(height_) + "; using " + std::to_string(fps_) + " fps");
  }

  void convert(const v4l2_buffer& b, Frame& out) {
    auto* data = static_cast<uchar*>(buffers_[b.index].data);
    const size_t used = b.bytesused ? b.bytesused : buffers_[b.index].length;
    out.end_of_stream = false;
    out.skipped = false;
    out.note.clear();
    out.index = frames_++;
    out.sequence = b.sequence;
    out.t_ns = static_cast<int64_t>(b.timestamp.tv_sec) * 1000000000LL + static_cast<int64_t>(b.timestamp.tv_usec) * 1000;
    if (b.flags & V4L2_BUF_FLAG_ERROR) {
      // Data may be corrupt; still convert (frame sizes are right), but say so.
      out.note = "driver flagged buffer error";
    }
    const size_t need = fourcc_ == V4L2_PIX_FMT_NV12 ? static_cast<size_t>(bytes_per_line_) * height_ * 3 / 2
                        : fourcc_ == V4L2_PIX_FMT_MJPEG ? 1
                                                       : static_cast<size_t>(bytes_per_line_) * height_;
    if (used < need) {
      out.image.create(height_, width_, CV_8UC3);
      out.skipped = true;
      out.note = "short buffer (" + std::to_string(used) + " of " + std::to_string(need) + " bytes)";
      return;
    }
    const size_t step = static_cast<size_t>(bytes_per_line_);
    switch (fourcc_) {
      case V4L2_PIX_FMT_YUYV:
        cv::cvtColor(cv::Mat(height_, width_, CV_8UC2, data, step), out.image, cv::COLOR_YUV2BGR_YUYV);
        break;
      case V4L2_PIX_FMT_UYVY:
        cv::cvtColor(cv::Mat(height_, width_, CV_8UC2, data, step), out.image, cv::COLOR_YUV2BGR_UYVY);
        break;
      case V4L2_PIX_FMT_NV12:
        cv::cvtColor(cv::Mat(height_ * 3 / 2, width_, CV_8UC1, data, step), out.image, cv::COLOR_YUV2BGR_NV12);
        break;
      case V4L2_PIX_FMT_GREY:
        cv::cvtColor(cv::Mat(height_, width_, CV_8UC1, data, step), out.image, cv::COLOR_GRAY2BGR);
        break;
      case V4L2_PIX_FMT_BGR24:
        cv::Mat(height_, width_, CV_8UC3, data, step).copyTo(out.image);
        break;
      case V4L2_PIX_FMT_RGB24:
        cv::cvtColor(cv::Mat(height_, width_, CV_8UC3, data, step), out.image, cv::COLOR_RGB2BGR);
        break;
      case V4L2_PIX_FMT_MJPEG: {
        cv::Mat encoded(1, static_cast<int>(used), CV_8UC1, data);
        // Decoded into a fresh Mat: imdecode(..., &dst) hides a bad header by
        // leaving the previous pixels in dst.
        cv::Mat decoded = cv::imdecode(encoded, cv::IMREAD_COLOR);
        if (!decoded.empty() && decoded.cols == width_ && decoded.rows == height_) {
          decoded.copyTo(out.image);
        } else {
          out.image.create(height_, width_, CV_8UC3);
          out.skipped = true;
          out.note = "MJPEG frame could not be decoded";
        }
        break;
      }
      default:
        break;
    }
  }

  std::string path_;
  SourceOptions options_;
  int fd_ = -1;
  std::string driver_, card_;
  uint32_t fourcc_ = 0;
  int width_ = 0, height_ = 0, bytes_per_line_ = 0;
  uint32_t size_image_ = 0;
  double fps_ = 0;
  bool has_timeperframe_ = false;
  bool streaming_ = false;
  bool monotonic_ = false;
  int eio_count_ = 0;
  int64_t frames_ = 0;
  std::vector<Mapped> buffers_;
};

}  // namespace

std::unique_ptr<FrameSource> makeV4l2Source(const std::string& device_path, const SourceOptions& options) {
  return std::make_unique<V4l2Source>(device_path, options);
}

std::vector<std::string> listV4l2Nodes() {
  std::vector<std::pair<int, std::string>> nodes;
  if (DIR* d = ::opendir("/dev")) {
    while (dirent* e = ::readdir(d)) {
      std::string n = e->d_name;
      if (n.rfind("video", 0) != 0 || n.size() == 5) continue;
      if (!std::all_of(n.begin() + 5, n.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); }))
        continue;
      nodes.emplace_back(std::stoi(n.substr(5)), "/dev/" + n);
    }
    ::closedir(d);
  }
  std::sort(nodes.begin(), nodes.end());
  std::vector<std::string> out;
  for (auto& [num, path] : nodes) out.push_back(path);
  return out;
}

V4l2DeviceInfo queryV4l2Device(const std::string& path) {
  V4l2DeviceInfo info;
  info.path = path;
  v4l2_capability cap{};
  uint32_t caps = 0;
  int fd = openCaptureNode(path, cap, caps, info.problem);
  if (fd < 0) return info;
  info.driver = reinterpret_cast<const char*>(cap.driver);
  info.card = reinterpret_cast<const char*>(cap.card);
  info.bus_info = reinterpret_cast<const char*>(cap.bus_info);
  info.capabilities = caps;
  info.is_capture = info.problem.empty();
  if (info.is_capture) info.formats = enumFormats(fd);
  ::close(fd);
  return info;
}

}  // namespace digiteyes
