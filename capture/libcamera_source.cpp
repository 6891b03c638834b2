// libcamera capture (API of libcamera 0.0.3, Debian 12): one CameraManager per
// process (libcamera allows no more), a viewfinder stream, a fixed pool of
// buffers and requests that are recycled. The request-completed callback runs
// on libcamera's own thread and only hands the request to read(), which
// converts the pixels and re-queues the request at once.
#include <sys/mman.h>

#include <algorithm>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <map>
#include <mutex>
#include <sstream>

#include <libcamera/libcamera.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/source.hpp"
#include "core/error.hpp"

namespace digiteyes {
namespace {

namespace lc = libcamera;

// The process-wide manager, shared by every user and stopped with the last one.
// A function-local static, not a setting: libcamera itself enforces one instance.
std::shared_ptr<lc::CameraManager> sharedManager(std::string& problem) {
  static std::mutex mutex;
  static std::weak_ptr<lc::CameraManager> weak;
  std::lock_guard<std::mutex> lock(mutex);
  if (auto m = weak.lock()) return m;
  // libcamera logs INFO/WARN lines (sensor database, IPA paths) to stderr; keep
  // errors only unless the user chose levels. Read once when its logger starts.
  ::setenv("LIBCAMERA_LOG_LEVELS", "*:ERROR", 0);
  auto m = std::shared_ptr<lc::CameraManager>(new lc::CameraManager, [](lc::CameraManager* c) {
    c->stop();
    delete c;
  });
  if (int r = m->start(); r != 0) {
    problem = "cannot start the libcamera camera manager: " + std::string(std::strerror(-r));
    return nullptr;
  }
  weak = m;
  return m;
}

struct LcFormat {
  lc::PixelFormat format;
  const char* name;
};
// Preferred order: formats that are BGR in memory first (no conversion).
// libcamera names follow DRM: RGB888 is B,G,R in memory, BGR888 is R,G,B.
const LcFormat kLcFormats[] = {
    {lc::formats::RGB888, "rgb888"},     {lc::formats::BGR888, "bgr888"}, {lc::formats::XRGB8888, "xrgb8888"},
    {lc::formats::XBGR8888, "xbgr8888"}, {lc::formats::YUYV, "yuyv"},     {lc::formats::NV12, "nv12"},
    {lc::formats::MJPEG, "mjpeg"},       {lc::formats::R8, "grey"},
};

bool allDigits(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); });
}

class LibcameraSource final : public FrameSource {
 public:
  LibcameraSource(std::string which, SourceOptions options) : which_(std::move(which)), options_(std::move(options)) {}
  ~LibcameraSource() override {
    stop();
    if (camera_) {
      camera_->requestCompleted.disconnect(this, &LibcameraSource::onRequestCompleted);
      camera_->disconnected.disconnect(this, &LibcameraSource::onDisconnected);
    }
    requests_.clear();
    for (auto& m : maps_) ::munmap(m.second.first, m.second.second);
    allocator_.reset();
    if (camera_ && acquired_) camera_->release();
    camera_.reset();
    manager_.reset();
  }

  void open() override {
    std::string problem;
    manager_ = sharedManager(problem);
    if (!manager_) fail(problem);
    auto cams = manager_->cameras();
    if (allDigits(which_)) {
      size_t i = std::stoul(which_);
      if (i < cams.size()) camera_ = cams[i];
    } else {
      camera_ = manager_->get(which_);
    }
    if (!camera_) {
      std::string have;
      for (size_t i = 0; i < cams.size(); ++i)
        have += (have.empty() ? "" : ", ") + std::to_string(i) + " '" + cams[i]->id() + "'";
      fail("no such camera (" + (have.empty() ? std::string("libcamera sees no cameras") : "cameras: " + have) + ")");
    }
    id_ = camera_->id();
    if (camera_->acquire() != 0) fail("camera busy (acquired by another program)");
    acquired_ = true;
    camera_->disconnected.connect(this, &LibcameraSource::onDisconnected);

    config_ = camera_->generateConfiguration({lc::StreamRole::Viewfinder});
    if (!config_ || config_->empty()) fail("no viewfinder configuration");
    lc::StreamConfiguration& sc = config_->at(0);
    const auto offered = sc.formats().pixelformats();
    auto isOffered = [&](const lc::PixelFormat& f) { return std::find(offered.begin(), offered.end(), f) != offered.end(); };
    lc::PixelFormat chosen;
    if (!options_.format.empty()) {
      for (const auto& k : kLcFormats)
        if (options_.format == k.name && isOffered(k.format)) chosen = k.format;
      if (!chosen.isValid()) log(uri() + ": pixel format '" + options_.format + "' not offered; choosing another");
    }
    if (!chosen.isValid())
      for (const auto& k : kLcFormats)
        if (isOffered(k.format)) {
          chosen = k.format;
          break;
        }
    if (!chosen.isValid()) {
      std::string have;
      for (const auto& f : offered) have += (have.empty() ? "" : " ") + f.toString();
      fail("no pixel format we can convert (offered: " + have + ")");
    }
    sc.pixelFormat = chosen;
    int w = options_.width, h = options_.height;
    if (w <= 0 || h <= 0) {
      w = 640, h = 480;  // the tracker's usual size, when the camera can
      if (!sc.formats().range(chosen).contains(lc::Size(640, 480))) w = h = 0;
    }
    if (w > 0) sc.size = lc::Size(static_cast<unsigned>(w), static_cast<unsigned>(h));
    sc.bufferCount = static_cast<unsigned>(std::max(2, options_.buffers));
    const lc::Size asked = sc.size;
    switch (config_->validate()) {
      case lc::CameraConfiguration::Invalid:
        fail("configuration " + sc.toString() + " is invalid");
      case lc::CameraConfiguration::Adjusted:
        if (options_.width > 0 && sc.size != asked)
          fail("unsupported size " + asked.toString() + " (camera adjusted it to " + sc.size.toString() + ")");
        if (sc.size != asked) log(uri() + ": " + asked.toString() + " adjusted by the camera to " + sc.size.toString());
        break;
      case lc::CameraConfiguration::Valid:
        break;
    }
    bool convertible = false;
    for (const auto& k : kLcFormats) convertible = convertible || sc.pixelFormat == k.format;
    if (!convertible) fail("camera chose pixel format " + sc.pixelFormat.toString() + ", which we cannot convert");
    if (camera_->configure(config_.get()) != 0) fail("cannot configure " + sc.toString());
    stream_ = sc.stream();
    format_ = sc.pixelFormat;
    width_ = static_cast<int>(sc.size.width);
    height_ = static_cast<int>(sc.size.height);
    stride_ = sc.stride;

    allocator_ = std::make_unique<lc::FrameBufferAllocator>(camera_);
    if (allocator_->allocate(stream_) < 0) fail("cannot allocate buffers");
    for (const auto& buffer : allocator_->buffers(stream_)) {
      mapBuffer(*buffer);
      std::unique_ptr<lc::Request> request = camera_->createRequest();
      if (!request) fail("cannot create a request");
      if (request->addBuffer(stream_, buffer.get()) != 0) fail("cannot add a buffer to a request");
      requests_.push_back(std::move(request));
    }
    completed_.assign(requests_.size() + 1, nullptr);
    camera_->requestCompleted.connect(this, &LibcameraSource::onRequestCompleted);
  }

  void start() override {
    if (running_) return;
    if (camera_->start() != 0) fail("cannot start the camera");
    running_ = true;
    for (auto& r : requests_)
      if (camera_->queueRequest(r.get()) != 0) fail("cannot queue a request");
  }

  void stop() override {
    if (!running_) return;
    running_ = false;
    camera_->stop();  // pending requests complete (cancelled) before this returns
    std::lock_guard<std::mutex> lock(mutex_);
    head_ = tail_ = 0;
  }

  ReadStatus read(Frame& out, std::chrono::milliseconds timeout) override {
    if (!running_) {
      error_ = uri() + ": read before start";
      return ReadStatus::kError;
    }
    lc::Request* request = nullptr;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      if (!cv_.wait_for(lock, timeout, [&] { return head_ != tail_ || disconnected_; })) return ReadStatus::kTimeout;
      if (disconnected_) {
        error_ = uri() + ": camera vanished (disconnected) after " + std::to_string(frames_) + " frames";
        return ReadStatus::kError;
      }
      request = completed_[head_];
      head_ = (head_ + 1) % completed_.size();
    }
    if (request->status() == lc::Request::RequestCancelled) return ReadStatus::kTimeout;
    const lc::FrameBuffer* buffer = request->findBuffer(stream_);
    const lc::FrameMetadata& md = buffer->metadata();
    out.end_of_stream = false;
    out.skipped = false;
    out.note.clear();
    out.index = frames_++;
    out.sequence = md.sequence;
    out.t_ns = static_cast<int64_t>(md.timestamp);
    if (md.status != lc::FrameMetadata::FrameSuccess) {
      out.image.create(height_, width_, CV_8UC3);
      out.skipped = true;
      out.note = "libcamera frame error";
    } else {
      convert(*buffer, out);
    }
    request->reuse(lc::Request::ReuseBuffers);
    if (running_ && camera_->queueRequest(request) != 0) {
      error_ = uri() + ": cannot re-queue a request (camera gone?)";
      return ReadStatus::kError;
    }
    return ReadStatus::kFrame;
  }

  bool isLive() const override { return true; }
  bool monotonicTimestamps() const override { return true; }
  int width() const override { return width_; }
  int height() const override { return height_; }
  std::string description() const override {
    std::ostringstream o;
    o << uri();
    if (!id_.empty()) o << " ('" << id_ << "') " << width_ << "x" << height_ << " " << format_.toString();
    return o.str();
  }

 private:
  std::string uri() const { return "libcamera:" + which_; }
  [[noreturn]] void fail(const std::string& what) const { throw InputError(uri() + ": " + what); }
  void log(const std::string& msg) const {
    if (options_.log)
      options_.log(msg);
    else
      std::cerr << "digiteyes: " << msg << "\n";
  }

  // Runs on libcamera's thread: hand the request on, nothing else.
  void onRequestCompleted(lc::Request* request) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      completed_[tail_] = request;  // never overflows: one place per request, plus one
      tail_ = (tail_ + 1) % completed_.size();
    }
    cv_.notify_one();
  }
  void onDisconnected() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      disconnected_ = true;
    }
    cv_.notify_one();
  }

  void mapBuffer(const lc::FrameBuffer& buffer) {
    // Planes may share one dmabuf; map each fd once, over all its planes.
    std::map<int, size_t> extent;
    for (const auto& p : buffer.planes()) {
      size_t end = static_cast<size_t>(p.offset) + p.length;
      extent[p.fd.get()] = std::max(extent[p.fd.get()], end);
    }
    for (const auto& [fd, length] : extent) {
      if (maps_.count(fd)) continue;
      void* addr = ::mmap(nullptr, length, PROT_READ, MAP_SHARED, fd, 0);
      if (addr == MAP_FAILED) fail("cannot map a buffer: " + std::string(std::strerror(errno)));
      maps_[fd] = {addr, length};
    }
  }
  const uchar* planeData(const lc::FrameBuffer& buffer, size_t i) const {
    const auto& p = buffer.planes()[i];
    return static_cast<const uchar*>(maps_.at(p.fd.get()).first) + p.offset;
  }

  void convert(const lc::FrameBuffer& buffer, Frame& out) {
    auto* d0 = const_cast<uchar*>(planeData(buffer, 0));
    const size_t step = stride_;
    if (format_ == lc::formats::RGB888) {
      cv::Mat(height_, width_, CV_8UC3, d0, step).copyTo(out.image);
    } else if (format_ == lc::formats::BGR888) {
      cv::cvtColor(cv::Mat(height_, width_, CV_8UC3, d0, step), out.image, cv::COLOR_RGB2BGR);
    } else if (format_ == lc::formats::XRGB8888) {
      cv::cvtColor(cv::Mat(height_, width_, CV_8UC4, d0, step), out.image, cv::COLOR_BGRA2BGR);
    } else if (format_ == lc::formats::XBGR8888) {
      cv::cvtColor(cv::Mat(height_, width_, CV_8UC4, d0, step), out.image, cv::COLOR_RGBA2BGR);
    } else if (format_ == lc::formats::YUYV) {
      cv::cvtColor(cv::Mat(height_, width_, CV_8UC2, d0, step), out.image, cv::COLOR_YUV2BGR_YUYV);
    } else if (format_ == lc::formats::NV12) {
      auto* d1 = buffer.planes().size() > 1 ? const_cast<uchar*>(planeData(buffer, 1)) : d0 + step * height_;
      cv::cvtColorTwoPlane(cv::Mat(height_, width_, CV_8UC1, d0, step), cv::Mat(height_ / 2, width_ / 2, CV_8UC2, d1, step),
                           out.image, cv::COLOR_YUV2BGR_NV12);
    } else if (format_ == lc::formats::R8) {
      cv::cvtColor(cv::Mat(height_, width_, CV_8UC1, d0, step), out.image, cv::COLOR_GRAY2BGR);
    } else if (format_ == lc::formats::MJPEG) {
      const unsigned used = buffer.metadata().planes()[0].bytesused;
      cv::Mat decoded = cv::imdecode(cv::Mat(1, static_cast<int>(used), CV_8UC1, d0), cv::IMREAD_COLOR);
      if (!decoded.empty() && decoded.cols == width_ && decoded.rows == height_) {
        decoded.copyTo(out.image);
      } else {
        out.image.create(height_, width_, CV_8UC3);
        out.skipped = true;
        out.note = "MJPEG frame could not be decoded";
      }
    }
  }

  std::string which_;
  SourceOptions options_;
  std::shared_ptr<lc::CameraManager> manager_;
  std::shared_ptr<lc::Camera> camera_;
  std::string id_;
  bool acquired_ = false;
  bool running_ = false;
  std::unique_ptr<lc::CameraConfiguration> config_;
  lc::Stream* stream_ = nullptr;
  lc::PixelFormat format_;
  int width_ = 0, height_ = 0;
  unsigned stride_ = 0;
  std::unique_ptr<lc::FrameBufferAllocator> allocator_;
  std::vector<std::unique_ptr<lc::Request>> requests_;
  std::map<int, std::pair<void*, size_t>> maps_;
  int64_t frames_ = 0;

  // Completed requests, from libcamera's thread to read(). Guarded by mutex_.
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<lc::Request*> completed_;
  size_t head_ = 0, tail_ = 0;
  bool disconnected_ = false;
};

}  // namespace

std::unique_ptr<FrameSource> makeLibcameraSource(const std::string& id_or_index, const SourceOptions& options) {
  return std::make_unique<LibcameraSource>(id_or_index, options);
}

std::vector<LibcameraInfo> listLibcameras(std::string* problem) {
  std::vector<LibcameraInfo> out;
  std::string why;
  auto manager = sharedManager(why);
  if (!manager) {
    if (problem) *problem = why;
    return out;
  }
  auto cams = manager->cameras();
  for (size_t i = 0; i < cams.size(); ++i) {
    LibcameraInfo info;
    info.index = static_cast<int>(i);
    info.id = cams[i]->id();
    if (auto model = cams[i]->properties().get(lc::properties::Model)) info.model = *model;
    // Generating a configuration needs no acquire; it shows what the viewfinder offers.
    auto config = cams[i]->generateConfiguration({lc::StreamRole::Viewfinder});
    if (config && !config->empty()) {
      const auto& formats = config->at(0).formats();
      for (const auto& pf : formats.pixelformats()) {
        LibcameraFormat f;
        f.pixel_format = pf.toString();
        const auto sizes = formats.sizes(pf);
        if (!sizes.empty())
          for (const auto& s : sizes) f.sizes.push_back(s.toString());
        else
          f.sizes.push_back(formats.range(pf).toString());
        info.formats.push_back(std::move(f));
      }
    }
    out.push_back(std::move(info));
  }
  return out;
}

}  // namespace digiteyes
