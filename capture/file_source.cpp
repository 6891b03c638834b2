// File-like sources: a video file (OpenCV videoio), a folder of numbered
// images (OpenCV imgcodecs), a function source, and the URI parser openSource.
#include <sys/stat.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <dirent.h>
#include <fstream>
#include <thread>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "capture/png_decode.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"

namespace digiteyes {
namespace {

bool isDirectory(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}
bool exists(const std::string& p) {
  struct stat st {};
  return ::stat(p.c_str(), &st) == 0;
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool hasImageExtension(const std::string& name) {
  auto dot = name.rfind('.');
  if (dot == std::string::npos) return false;
  static const char* kExt[] = {"png", "jpg", "jpeg", "bmp", "tif", "tiff", "ppm", "pgm", "pnm", "webp"};
  std::string e = lower(name.substr(dot + 1));
  return std::any_of(std::begin(kExt), std::end(kExt), [&](const char* k) { return e == k; });
}

// Natural order: digit runs compare as numbers, so frame2 < frame10.
bool naturalLess(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (std::isdigit(static_cast<unsigned char>(a[i])) && std::isdigit(static_cast<unsigned char>(b[j]))) {
      size_t i2 = i, j2 = j;
      while (i2 < a.size() && a[i2] == '0') ++i2;
      while (j2 < b.size() && b[j2] == '0') ++j2;
      size_t ie = i2, je = j2;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      if (ie - i2 != je - j2) return ie - i2 < je - j2;
      int c = a.compare(i2, ie - i2, b, j2, je - j2);
      if (c != 0) return c < 0;
      i = ie, j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i, ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

// Paces file sources when SourceOptions::realtime is set.
class Pacer {
 public:
  void start(double fps) {
    period_ = fps > 0 ? std::chrono::nanoseconds(static_cast<int64_t>(1e9 / fps)) : std::chrono::nanoseconds(0);
    next_ = std::chrono::steady_clock::now();
  }
  void wait() {
    if (period_.count() == 0) return;
    std::this_thread::sleep_until(next_);
    next_ += period_;
  }

 private:
  std::chrono::nanoseconds period_{0};
  std::chrono::steady_clock::time_point next_;
};

class VideoFileSource final : public FrameSource {
 public:
  VideoFileSource(std::string path, SourceOptions options) : path_(std::move(path)), options_(std::move(options)) {}

  void open() override {
    if (!exists(path_)) throw InputError(path_ + ": no such file or folder");
    // FFmpeg, then OpenCV's own MJPEG reader; not CAP_ANY, whose other backends
    // (GStreamer, image sequences) log errors for every file they refuse.
    bool opened = false;
    for (int api : {cv::CAP_FFMPEG, cv::CAP_OPENCV_MJPEG}) {
      try {
        opened = cap_.open(path_, api) && cap_.isOpened();
      } catch (const cv::Exception&) {
        opened = false;
      }
      if (opened) break;
    }
    if (!opened) throw InputError(path_ + ": cannot open as a video (not a video file, or no decoder for it)");
    fps_ = cap_.get(cv::CAP_PROP_FPS);
    if (!(fps_ > 0 && fps_ < 1000)) fps_ = options_.fps > 0 ? options_.fps : 30;
    width_ = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_WIDTH));
    height_ = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_HEIGHT));
    count_ = static_cast<int64_t>(cap_.get(cv::CAP_PROP_FRAME_COUNT));
  }
  void start() override { pacer_.start(options_.realtime ? fps_ : 0); }
  ReadStatus read(Frame& out, std::chrono::milliseconds) override {
    if (ended_) return ReadStatus::kEnd;
    pacer_.wait();
    out.end_of_stream = false;
    out.skipped = false;
    out.note.clear();
    out.index = index_;
    out.sequence = static_cast<uint64_t>(index_);
    out.t_ns = static_cast<int64_t>(std::llround(1e9 * static_cast<double>(index_) / fps_));
    // read() decodes into out.image, reusing its buffer when the size matches.
    if (!cap_.read(out.image) || out.image.empty()) {
      // OpenCV cannot tell a corrupt frame from the end; the container's frame
      // count can: a failure well before it is reported, then the stream ends.
      ended_ = true;
      if (count_ > 0 && index_ + 1 < count_) {
        out.skipped = true;
        out.note = path_ + ": cannot decode frame " + std::to_string(index_) + " of " + std::to_string(count_) +
                   "; stopping there";
        ++index_;
        return ReadStatus::kFrame;
      }
      return ReadStatus::kEnd;
    }
    ++index_;
    return ReadStatus::kFrame;
  }
  bool isLive() const override { return options_.realtime; }  // paced: a camera's stand-in
  int width() const override { return width_; }
  int height() const override { return height_; }
  double frameRate() const override { return fps_; }
  std::string description() const override {
    return path_ + " (video " + std::to_string(width_) + "x" + std::to_string(height_) + ", " +
           std::to_string(count_) + " frames)";
  }

 private:
  std::string path_;
  SourceOptions options_;
  cv::VideoCapture cap_;
  double fps_ = 30;
  int width_ = 0, height_ = 0;
  int64_t count_ = 0, index_ = 0;
  bool ended_ = false;
  Pacer pacer_;
};

class ImageFolderSource final : public FrameSource {
 public:
  ImageFolderSource(std::string path, SourceOptions options) : path_(std::move(path)), options_(std::move(options)) {}

  void open() override {
    files_ = listImageFolder(path_);
    if (files_.empty()) throw InputError(path_ + ": folder has no image files (png, jpg, bmp, tif, ppm)");
    fps_ = options_.fps > 0 ? options_.fps : 30;
    // Size from the first decodable frame, for description() and the ring's slots.
    for (const auto& f : files_) {
      cv::Mat m;
      if (readFile(f) && decode(m)) {
        width_ = m.cols, height_ = m.rows;
        break;
      }
    }
    if (width_ == 0) throw InputError(path_ + ": none of the " + std::to_string(files_.size()) + " images can be read");
  }
  void start() override { pacer_.start(options_.realtime ? fps_ : 0); }
  ReadStatus read(Frame& out, std::chrono::milliseconds) override {
    if (next_ >= files_.size()) return ReadStatus::kEnd;
    pacer_.wait();
    const std::string& file = files_[next_];
    out.end_of_stream = false;
    out.skipped = false;
    out.note.clear();
    out.index = static_cast<int64_t>(next_);
    out.sequence = next_;
    out.t_ns = static_cast<int64_t>(std::llround(1e9 * static_cast<double>(next_) / fps_));
    ++next_;
    // The bytes into a reused buffer, decoded into the frame's reused buffer.
    const bool ok = readFile(file) && decode(out.image);
    if (!ok) {
      out.skipped = true;
      out.note = file + (bytes_.empty() ? ": cannot read file" : ": cannot decode image");
      if (width_ > 0) out.image.create(height_, width_, options_.gray ? CV_8UC1 : CV_8UC3);
    }
    return ReadStatus::kFrame;
  }
  bool isLive() const override { return options_.realtime; }  // paced: a camera's stand-in
  int width() const override { return width_; }
  int height() const override { return height_; }
  double frameRate() const override { return fps_; }
  std::string description() const override {
    return path_ + " (folder of " + std::to_string(files_.size()) + " images, " + std::to_string(width_) + "x" +
           std::to_string(height_) + ")";
  }

 private:
  std::string path_;
  SourceOptions options_;
  std::vector<std::string> files_;
  // Reads `file` into bytes_ (false, bytes_ empty, when it cannot be read or is empty).
  bool readFile(const std::string& file) {
    std::ifstream in(file, std::ios::binary);
    if (!in) {
      bytes_.clear();
      return false;
    }
    in.seekg(0, std::ios::end);
    const auto n = in.tellg();
    in.seekg(0);
    if (n <= 0) {
      bytes_.clear();
      return false;
    }
    // Not clear() first: resizing to the same size writes nothing, where a
    // cleared vector would be zero-filled again (half a megabyte a frame).
    bytes_.resize(static_cast<size_t>(n));
    in.read(reinterpret_cast<char*>(bytes_.data()), n);
    if (!in) bytes_.clear();
    return !bytes_.empty();
  }
  // Decodes bytes_ as BGR (SourceOptions::gray: its BGR2GRAY) into `image`
  // (its buffer reused when the size matches); false when it is not a
  // readable image, `image` then unchanged.
  bool decode(cv::Mat& image) {
    // Common PNGs: the fast path (the same pixels as imdecode, in about 40 % of the time).
    if (png_.decode(bytes_, image, options_.gray)) return true;
    if (png_.corrupt()) return false;  // libpng would reject it too, after printing its error
    try {
      // Not imdecode(..., &image): when the header is bad it leaves the
      // previous pixels in place and returns them, so failure is invisible.
      // Decode into a fresh Mat, then copy into the reused buffer.
      cv::Mat decoded = cv::imdecode(bytes_, cv::IMREAD_COLOR);
      if (decoded.empty()) return false;
      if (options_.gray)
        cv::cvtColor(decoded, image, cv::COLOR_BGR2GRAY);
      else
        decoded.copyTo(image);
      return true;
    } catch (const cv::Exception&) {
      return false;
    }
  }

  std::vector<uchar> bytes_;
  PngFastDecoder png_;
  size_t next_ = 0;
  double fps_ = 30;
  int width_ = 0, height_ = 0;
  Pacer pacer_;
};

}  // namespace

std::vector<std::string> listImageFolder(const std::string& folder) {
  DIR* d = ::opendir(folder.c_str());
  if (!d) throw InputError(folder + ": cannot open folder");
  std::vector<std::string> names;
  while (dirent* e = ::readdir(d)) {
    std::string n = e->d_name;
    if (n[0] != '.' && hasImageExtension(n)) names.push_back(n);
  }
  ::closedir(d);
  std::sort(names.begin(), names.end(), naturalLess);
  std::string base = folder;
  if (!base.empty() && base.back() != '/') base += '/';
  for (auto& n : names) n = base + n;
  return names;
}

FunctionSource::FunctionSource(std::string description, Produce produce, double rate_hz, int width, int height)
    : description_(std::move(description)),
      produce_(std::move(produce)),
      rate_hz_(rate_hz),
      width_(width),
      height_(height) {}

void FunctionSource::start() { next_ = std::chrono::steady_clock::now(); }

ReadStatus FunctionSource::read(Frame& out, std::chrono::milliseconds timeout) {
  if (ended_) return ReadStatus::kEnd;
  if (rate_hz_ > 0) {
    // Like a camera: the frame is "captured" at its tick; a late consumer
    // does not slow the clock (the ring drops instead).
    auto now = std::chrono::steady_clock::now();
    if (next_ > now + timeout) {
      std::this_thread::sleep_for(timeout);
      return ReadStatus::kTimeout;
    }
    std::this_thread::sleep_until(next_);
    next_ += std::chrono::nanoseconds(static_cast<int64_t>(1e9 / rate_hz_));
    if (next_ < std::chrono::steady_clock::now()) next_ = std::chrono::steady_clock::now();
  }
  out.end_of_stream = false;
  out.skipped = false;
  out.note.clear();
  out.index = index_;
  out.sequence = static_cast<uint64_t>(index_);
  out.t_ns = rate_hz_ > 0 ? std::chrono::duration_cast<std::chrono::nanoseconds>(
                                std::chrono::steady_clock::now().time_since_epoch())
                                .count()
                          : 0;
  if (!produce_(out, index_)) {
    ended_ = true;
    return ReadStatus::kEnd;
  }
  ++index_;
  return ReadStatus::kFrame;
}

std::unique_ptr<FrameSource> openSource(const std::string& uri, const SourceOptions& options,
                                        const SourceSchemes& extra) {
  if (uri.empty()) throw InputError("--source: empty source");
  std::unique_ptr<FrameSource> src;
  auto colon = uri.find(':');
  std::string scheme = colon == std::string::npos ? "" : uri.substr(0, colon);
  std::string rest = colon == std::string::npos ? uri : uri.substr(colon + 1);
  // A scheme is letters/digits only; "C:" style or "./a:b" paths fall through to files.
  bool is_scheme = !scheme.empty() && std::all_of(scheme.begin(), scheme.end(), [](char c) {
    return std::isalnum(static_cast<unsigned char>(c)) != 0;
  });
  if (is_scheme && scheme == "v4l2") {
    if (rest.empty()) throw InputError(uri + ": give a device, e.g. v4l2:/dev/video0");
    std::string path = std::all_of(rest.begin(), rest.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); })
                           ? "/dev/video" + rest
                           : rest;
    src = makeV4l2Source(path, options);
  } else if (is_scheme && scheme == "libcamera") {
    if (rest.empty()) throw InputError(uri + ": give a camera index or id, e.g. libcamera:0");
    src = makeLibcameraSource(rest, options);
  } else if (is_scheme && extra.count(scheme)) {
    src = extra.at(scheme)(rest, options);
    if (!src) throw InputError(uri + ": cannot open");
  } else {
    std::string path = (is_scheme && scheme == "file") ? rest : uri;
    if (is_scheme && scheme != "file" && !exists(uri)) {
      std::string known = "v4l2, libcamera, file";
      for (const auto& [name, f] : extra) known += ", " + name;
      throw InputError(uri + ": unknown source scheme '" + scheme + "' (known: " + known + "; or a file or folder path)");
    }
    if (!exists(path)) throw InputError(path + ": no such file or folder");
    src = isDirectory(path) ? makeImageFolderSource(path, options) : makeVideoFileSource(path, options);
  }
  src->open();
  return src;
}

std::unique_ptr<FrameSource> makeVideoFileSource(const std::string& path, const SourceOptions& options) {
  return std::make_unique<VideoFileSource>(path, options);
}
std::unique_ptr<FrameSource> makeImageFolderSource(const std::string& path, const SourceOptions& options) {
  return std::make_unique<ImageFolderSource>(path, options);
}

}  // namespace digiteyes
