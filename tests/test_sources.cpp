// Frame sources that run without a camera: image folders (numeric order, a
// corrupt frame in the middle), video files (MJPG AVI written here), the URI
// parser and its errors, the capture thread (end marker, stall, stop) and the
// V4L2 errors reachable on any machine (missing node, a non-V4L2 node), and
// the PNG fast path of image folders against libpng (cv::imdecode).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "capture/capture_thread.hpp"
#include "capture/png_decode.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"

namespace digiteyes {
namespace {

namespace fs = std::filesystem;

struct TempDir {
  fs::path path;
  TempDir() {
    char tmpl[] = "/tmp/digiteyes_sources_XXXXXX";
    path = ::mkdtemp(tmpl);
  }
  ~TempDir() { fs::remove_all(path); }
};

// A frame whose content encodes its number: a gray level and a moving square.
cv::Mat numbered(int i, int w = 64, int h = 48) {
  cv::Mat m(h, w, CV_8UC3, cv::Scalar::all(10 + 20 * (i % 12)));
  cv::rectangle(m, cv::Rect((i * 5) % (w - 8), 8, 8, 8), cv::Scalar(0, 0, 255), cv::FILLED);
  return m;
}

std::string expectInputError(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no InputError";
  return "";
}

TEST(ImageFolder, NumericOrderAndCorruptFrameIsSkippedNotFatal) {
  TempDir dir;
  // Names whose text order differs from their numeric order; frame 5 is garbage.
  for (int i = 1; i <= 10; ++i) {
    std::string name = (dir.path / ("frame_" + std::to_string(i) + ".png")).string();
    if (i == 5) {
      std::ofstream(name) << "this is not a png";
    } else {
      ASSERT_TRUE(cv::imwrite(name, numbered(i)));
    }
  }
  std::ofstream(dir.path / "camera.yaml") << "%YAML:1.0\n";  // not an image: ignored
  auto names = listImageFolder(dir.path.string());
  ASSERT_EQ(names.size(), 10u);
  EXPECT_EQ(fs::path(names[1]).filename(), "frame_2.png");
  EXPECT_EQ(fs::path(names[9]).filename(), "frame_10.png");

  SourceOptions so;
  so.fps = 10;
  auto src = openSource(dir.path.string(), so);
  EXPECT_FALSE(src->isLive());
  EXPECT_EQ(src->width(), 64);
  src->start();
  Frame f;
  const uchar* buffer = nullptr;
  for (int i = 1; i <= 10; ++i) {
    ASSERT_EQ(src->read(f, std::chrono::milliseconds(100)), ReadStatus::kFrame) << i;
    EXPECT_EQ(f.index, i - 1);
    EXPECT_EQ(f.t_ns, (i - 1) * 100000000LL);
    if (i == 5) {
      EXPECT_TRUE(f.skipped);
      EXPECT_NE(f.note.find("frame_5.png"), std::string::npos) << f.note;
      EXPECT_NE(f.note.find("cannot decode"), std::string::npos) << f.note;
      EXPECT_EQ(f.image.size(), cv::Size(64, 48)) << "a skipped frame keeps a usable image buffer";
    } else {
      EXPECT_FALSE(f.skipped) << f.note;
      ASSERT_EQ(f.image.size(), cv::Size(64, 48));
      EXPECT_EQ(cv::norm(f.image, numbered(i), cv::NORM_INF), 0) << "frame " << i << " out of order or altered";
    }
    if (i == 3) buffer = f.image.data;
    if (i > 3) {
      EXPECT_EQ(f.image.data, buffer) << "decoding reuses the frame's buffer";
    }
  }
  EXPECT_EQ(src->read(f, std::chrono::milliseconds(100)), ReadStatus::kEnd);
}

TEST(ImageFolder, Errors) {
  TempDir dir;
  std::string m = expectInputError([&] { openSource(dir.path.string(), {}); });
  EXPECT_NE(m.find("no image files"), std::string::npos) << m;
  std::ofstream(dir.path / "a.png") << "garbage";
  m = expectInputError([&] { openSource(dir.path.string(), {}); });
  EXPECT_NE(m.find("none of the 1 images can be read"), std::string::npos) << m;
}

TEST(VideoFile, ReadsEveryFrameThenEnds) {
  TempDir dir;
  const std::string path = (dir.path / "clip.avi").string();
  {
    cv::VideoWriter vw(path, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 25, cv::Size(64, 48));
    ASSERT_TRUE(vw.isOpened());
    for (int i = 0; i < 20; ++i) vw.write(numbered(i));
  }
  auto src = openSource("file:" + path, {});
  EXPECT_FALSE(src->isLive());
  EXPECT_EQ(src->width(), 64);
  EXPECT_NE(src->description().find("20 frames"), std::string::npos) << src->description();
  src->start();
  Frame f;
  for (int i = 0; i < 20; ++i) {
    ASSERT_EQ(src->read(f, std::chrono::milliseconds(100)), ReadStatus::kFrame) << i;
    EXPECT_EQ(f.index, i);
    EXPECT_EQ(f.t_ns, i * 40000000LL);
    ASSERT_EQ(f.image.size(), cv::Size(64, 48));
    // JPEG is lossy: compare the flat gray level away from the square.
    const cv::Mat want = numbered(i);
    EXPECT_NEAR(f.image.at<cv::Vec3b>(40, 2)[0], want.at<cv::Vec3b>(40, 2)[0], 6) << "frame " << i;
  }
  EXPECT_EQ(src->read(f, std::chrono::milliseconds(100)), ReadStatus::kEnd);
  EXPECT_EQ(src->read(f, std::chrono::milliseconds(100)), ReadStatus::kEnd);
}

TEST(VideoFile, NotAVideo) {
  TempDir dir;
  const std::string path = (dir.path / "notes.txt").string();
  std::ofstream(path) << "hello";
  std::string m = expectInputError([&] { openSource(path, {}); });
  EXPECT_NE(m.find(path), std::string::npos) << m;
  EXPECT_NE(m.find("cannot open as a video"), std::string::npos) << m;
}

TEST(OpenSource, UriErrorsNameTheSource) {
  std::string m = expectInputError([] { openSource("/nonexistent/clip.avi", {}); });
  EXPECT_NE(m.find("/nonexistent/clip.avi: no such file"), std::string::npos) << m;
  m = expectInputError([] { openSource("webcam:1", {}); });
  EXPECT_NE(m.find("unknown source scheme 'webcam'"), std::string::npos) << m;
  EXPECT_NE(m.find("v4l2, libcamera"), std::string::npos) << m;
  m = expectInputError([] { openSource("", {}); });
  EXPECT_NE(m.find("empty"), std::string::npos) << m;
  m = expectInputError([] { openSource("v4l2:", {}); });
  EXPECT_NE(m.find("give a device"), std::string::npos) << m;
}

TEST(OpenSource, V4l2ErrorsReachableWithoutACamera) {
  std::string m = expectInputError([] { openSource("v4l2:/dev/video97", {}); });
  EXPECT_NE(m.find("v4l2:/dev/video97: no such device"), std::string::npos) << m;
  m = expectInputError([] { openSource("v4l2:96", {}); });
  EXPECT_NE(m.find("v4l2:/dev/video96"), std::string::npos) << m;
  // A character device that is not V4L2.
  m = expectInputError([] { openSource("v4l2:/dev/null", {}); });
  EXPECT_NE(m.find("v4l2:/dev/null: not a V4L2 video device"), std::string::npos) << m;
  // A regular file.
  m = expectInputError([] { openSource("v4l2:/etc/hostname", {}); });
  EXPECT_NE(m.find("not a V4L2 device"), std::string::npos) << m;
}

TEST(OpenSource, ExtraSchemes) {
  SourceSchemes extra;
  extra["counter"] = [](const std::string& rest, const SourceOptions&) {
    int n = std::stoi(rest);
    return std::make_unique<FunctionSource>(
        "counter:" + rest,
        [n](Frame& f, int64_t i) {
          if (i >= n) return false;
          f.image = cv::Mat(4, 4, CV_8UC3, cv::Scalar::all(static_cast<double>(i)));
          return true;
        },
        0);
  };
  auto src = openSource("counter:3", {}, extra);
  src->start();
  Frame f;
  for (int i = 0; i < 3; ++i) ASSERT_EQ(src->read(f, std::chrono::milliseconds(10)), ReadStatus::kFrame);
  EXPECT_EQ(src->read(f, std::chrono::milliseconds(10)), ReadStatus::kEnd);
  std::string m = expectInputError([&] { openSource("nope:1", {}, extra); });
  EXPECT_NE(m.find("counter"), std::string::npos) << "the known schemes include the extra ones: " << m;
}

// The capture thread on a folder (blocking ring): every frame arrives, in
// order, then exactly one end-of-stream marker without an error.
TEST(CaptureThread, FolderThroughBlockingRingEndsWithMarker) {
  TempDir dir;
  for (int i = 0; i < 30; ++i) cv::imwrite((dir.path / ("f" + std::to_string(i) + ".png")).string(), numbered(i));
  auto src = openSource(dir.path.string(), {});
  FrameRing ring(2, RingPolicy::kBlocking, [](CapturedFrame& s) { s.frame.image.create(48, 64, CV_8UC3); });
  CaptureThread cap(std::move(src), ring, {});
  cap.start();
  int64_t next = 0;
  bool ended = false;
  while (!ended) {
    CapturedFrame* cf = ring.waitFront(std::chrono::seconds(5));
    ASSERT_NE(cf, nullptr);
    if (cf->frame.end_of_stream) {
      EXPECT_TRUE(cf->frame.note.empty()) << cf->frame.note;
      ended = true;
    } else {
      EXPECT_EQ(cf->frame.index, next++);
      EXPECT_GT(cf->arrival_ns, 0);
      EXPECT_EQ(cf->capture_ns, cf->arrival_ns) << "file timestamps are not on the steady clock";
      std::this_thread::sleep_for(std::chrono::milliseconds(2));  // slower than the source: back-pressure
    }
    ring.pop();
  }
  EXPECT_EQ(next, 30);
  cap.stop();
  EXPECT_TRUE(cap.finished());
  EXPECT_EQ(cap.error(), "");
  EXPECT_EQ(cap.stats().frames, 30);
  EXPECT_EQ(cap.stats().drops, 0u);
}

// A live source faster than the consumer: drops are counted and frames stay in order.
TEST(CaptureThread, LiveFunctionSourceDropsAndStops) {
  auto src = std::make_unique<FunctionSource>(
      "fast", [](Frame& f, int64_t i) {
        f.image.create(8, 8, CV_8UC3);
        f.image.setTo(cv::Scalar::all(static_cast<double>(i % 200)));
        return true;
      },
      500.0);
  FrameRing ring(2, RingPolicy::kLatestWins);
  CaptureThread cap(std::move(src), ring, {});
  cap.start();
  int64_t got = 0, last = -1;
  auto t0 = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - t0 < std::chrono::milliseconds(400)) {
    CapturedFrame* cf = ring.waitFront(std::chrono::milliseconds(100));
    if (!cf) continue;
    ASSERT_FALSE(cf->frame.end_of_stream);
    EXPECT_GT(cf->frame.index, last);
    EXPECT_LE(cf->capture_ns, steadyNowNs());
    last = cf->frame.index;
    ++got;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));  // ~100 fps consumer
    ring.pop();
  }
  cap.stop();
  // After stop the ring holds at most `capacity` frames and then the marker.
  bool marker = false;
  while (CapturedFrame* cf = ring.front()) {
    marker = marker || cf->frame.end_of_stream;
    ring.pop();
  }
  EXPECT_TRUE(marker);
  const CaptureStats st = cap.stats();
  EXPECT_GT(got, 10);
  EXPECT_GT(st.drops, 0u) << "a 500 fps source into a 100 fps consumer must drop";
  EXPECT_GE(st.frames, got + static_cast<int64_t>(st.drops) - 3);
}

// A live source that never delivers: the stall timeout ends the stream with a
// message naming the source.
class SilentSource final : public FrameSource {
 public:
  void open() override {}
  ReadStatus read(Frame&, std::chrono::milliseconds timeout) override {
    std::this_thread::sleep_for(timeout);
    return ReadStatus::kTimeout;
  }
  bool isLive() const override { return true; }
  std::string description() const override { return "v4l2:/dev/video7 (silent)"; }
};

TEST(CaptureThread, StallEndsWithClearError) {
  FrameRing ring(2, RingPolicy::kLatestWins);
  CaptureThreadConfig cc;
  cc.poll = std::chrono::milliseconds(20);
  cc.stall_timeout_s = 0.3;
  CaptureThread cap(std::make_unique<SilentSource>(), ring, cc);
  auto t0 = std::chrono::steady_clock::now();
  cap.start();
  CapturedFrame* cf = ring.waitFront(std::chrono::seconds(5));
  ASSERT_NE(cf, nullptr);
  EXPECT_TRUE(cf->frame.end_of_stream);
  EXPECT_NE(cf->frame.note.find("v4l2:/dev/video7"), std::string::npos) << cf->frame.note;
  EXPECT_NE(cf->frame.note.find("no frame for 0.3 s"), std::string::npos) << cf->frame.note;
  ring.pop();
  auto dt = std::chrono::steady_clock::now() - t0;
  EXPECT_LT(dt, std::chrono::seconds(2));
  cap.stop();
  EXPECT_EQ(cap.error().find("v4l2:/dev/video7"), 0u);
}

// ---- The PNG fast path (capture/png_decode.hpp) against libpng ----

// What the image folder would have returned before the fast path.
cv::Mat libpngColor(const std::vector<uint8_t>& png) { return cv::imdecode(png, cv::IMREAD_COLOR); }

void expectSameAsLibpng(const std::vector<uint8_t>& png, const std::string& what) {
  const cv::Mat ref = libpngColor(png);
  ASSERT_FALSE(ref.empty()) << what;
  PngFastDecoder dec;
  cv::Mat got;
  ASSERT_TRUE(dec.decode(png, got)) << what << ": the fast path must handle this file";
  ASSERT_EQ(got.type(), CV_8UC3) << what;
  ASSERT_EQ(got.size(), ref.size()) << what;
  EXPECT_EQ(cv::norm(got, ref, cv::NORM_INF), 0.0) << what;
  // Gray: exactly the tracker's own conversion of the colour image.
  cv::Mat ref_gray, got_gray;
  cv::cvtColor(ref, ref_gray, cv::COLOR_BGR2GRAY);
  ASSERT_TRUE(dec.decode(png, got_gray, true)) << what;
  ASSERT_EQ(got_gray.type(), CV_8UC1) << what;
  EXPECT_EQ(cv::norm(got_gray, ref_gray, cv::NORM_INF), 0.0) << what << " (gray)";
}

// Test images: noise (every filter loses), smooth ramps (filters win), edges.
cv::Mat testImage(int w, int h, int channels, int kind, unsigned seed) {
  cv::Mat m(h, w, CV_8UC(channels));
  cv::RNG rng(seed);
  if (kind == 0) {
    rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  } else {
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x)
        for (int c = 0; c < channels; ++c)
          m.ptr<uint8_t>(y)[x * channels + c] = static_cast<uint8_t>(
              kind == 1 ? (x * 3 + y * 2 + c * 40) : ((x / 5 + y / 3) % 2 ? 250 - c * 30 : 5 + c * 60));
  }
  return m;
}

TEST(PngFast, EqualsLibpngOnOpenCvWrittenPngs) {
  const std::vector<cv::Size> sizes = {{1, 1}, {3, 2}, {7, 5}, {64, 48}, {641, 17}};
  const int strategies[] = {cv::IMWRITE_PNG_STRATEGY_DEFAULT, cv::IMWRITE_PNG_STRATEGY_FILTERED,
                            cv::IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY, cv::IMWRITE_PNG_STRATEGY_RLE,
                            cv::IMWRITE_PNG_STRATEGY_FIXED};
  int n = 0;
  for (int channels : {1, 3, 4})
    for (const auto& sz : sizes)
      for (int kind = 0; kind < 3; ++kind)
        for (int level : {0, 1, 6, 9})
          for (int strategy : strategies) {
            std::vector<uint8_t> png;
            ASSERT_TRUE(cv::imencode(".png", testImage(sz.width, sz.height, channels, kind, static_cast<unsigned>(n)),
                                     png, {cv::IMWRITE_PNG_COMPRESSION, level, cv::IMWRITE_PNG_STRATEGY, strategy}));
            expectSameAsLibpng(png, std::to_string(channels) + " channels " + std::to_string(sz.width) + "x" +
                                        std::to_string(sz.height) + " kind " + std::to_string(kind) + " level " +
                                        std::to_string(level) + " strategy " + std::to_string(strategy));
            ++n;
          }
  // A frame as `digiteyes synth` writes it (compression 1).
  std::vector<uint8_t> png;
  cv::Mat frame = testImage(640, 480, 3, 1, 7);
  cv::circle(frame, {320, 240}, 100, cv::Scalar(30, 200, 90), cv::FILLED);
  ASSERT_TRUE(cv::imencode(".png", frame, png, {cv::IMWRITE_PNG_COMPRESSION, 1}));
  expectSameAsLibpng(png, "640x480 frame");
}

// A PNG written by hand, so that every filter type (libpng's writer picks
// its own) and odd chunk layouts are covered: zlib stored blocks, CRC-32 and
// Adler-32 computed here, independently of the decoder's libdeflate.
uint32_t crc32Of(const uint8_t* p, size_t n, uint32_t crc = 0) {
  crc = ~crc;
  for (size_t i = 0; i < n; ++i) {
    crc ^= p[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}
void putBe32(std::vector<uint8_t>& v, uint32_t x) {
  for (int s = 24; s >= 0; s -= 8) v.push_back(static_cast<uint8_t>(x >> s));
}
void putChunk(std::vector<uint8_t>& png, const char* type, const std::vector<uint8_t>& body) {
  putBe32(png, static_cast<uint32_t>(body.size()));
  const size_t at = png.size();
  png.insert(png.end(), type, type + 4);
  png.insert(png.end(), body.begin(), body.end());
  putBe32(png, crc32Of(png.data() + at, body.size() + 4));
}
// The zlib stream of `data` in stored (uncompressed) deflate blocks.
std::vector<uint8_t> zlibStored(const std::vector<uint8_t>& data) {
  std::vector<uint8_t> z = {0x78, 0x01};
  size_t i = 0;
  do {
    const size_t n = std::min<size_t>(65535, data.size() - i);
    z.push_back(i + n == data.size() ? 1 : 0);
    z.push_back(static_cast<uint8_t>(n & 0xff));
    z.push_back(static_cast<uint8_t>(n >> 8));
    z.push_back(static_cast<uint8_t>(~n & 0xff));
    z.push_back(static_cast<uint8_t>((~n >> 8) & 0xff));
    z.insert(z.end(), data.begin() + static_cast<std::ptrdiff_t>(i), data.begin() + static_cast<std::ptrdiff_t>(i + n));
    i += n;
  } while (i < data.size());
  uint32_t a = 1, b = 0;
  for (uint8_t x : data) a = (a + x) % 65521, b = (b + a) % 65521;
  putBe32(z, (b << 16) | a);
  return z;
}
// The spec's predictor for filter `type`, from left a, up b, up-left c.
int predictor(int type, int a, int b, int c) {
  switch (type) {
    case 1: return a;
    case 2: return b;
    case 3: return (a + b) / 2;
    case 4: {
      const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
      return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
    }
    default: return 0;
  }
}
struct HandPng {
  int color_type = 2, bit_depth = 8, interlace = 0;
  int idat_chunks = 1;          // the zlib stream split over this many IDATs
  bool text_between = false;    // a tEXt chunk between IHDR and IDAT
};
// `img` holds the samples in PNG order (grey, RGB or RGBA); row y uses filter filters(y).
std::vector<uint8_t> handPng(const cv::Mat& img, const std::function<int(int)>& filters, const HandPng& o = {}) {
  const int w = img.cols, h = img.rows, bpp = img.channels();
  const size_t row = static_cast<size_t>(w * bpp);
  std::vector<uint8_t> raw;
  for (int y = 0; y < h; ++y) {
    const int f = filters(y);
    raw.push_back(static_cast<uint8_t>(f));
    const uint8_t* cur = img.ptr<uint8_t>(y);
    const uint8_t* up = y > 0 ? img.ptr<uint8_t>(y - 1) : nullptr;
    for (size_t i = 0; i < row; ++i) {
      const int a = i >= static_cast<size_t>(bpp) ? cur[i - bpp] : 0;
      const int b = up ? up[i] : 0;
      const int c = up && i >= static_cast<size_t>(bpp) ? up[i - bpp] : 0;
      raw.push_back(static_cast<uint8_t>(cur[i] - predictor(f, a, b, c)));
    }
  }
  std::vector<uint8_t> png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  std::vector<uint8_t> ihdr;
  putBe32(ihdr, static_cast<uint32_t>(w));
  putBe32(ihdr, static_cast<uint32_t>(h));
  ihdr.insert(ihdr.end(), {static_cast<uint8_t>(o.bit_depth), static_cast<uint8_t>(o.color_type), 0, 0,
                           static_cast<uint8_t>(o.interlace)});
  putChunk(png, "IHDR", ihdr);
  if (o.text_between) putChunk(png, "tEXt", {'C', 'o', 'm', 'm', 'e', 'n', 't', 0, 'h', 'i'});
  const std::vector<uint8_t> z = zlibStored(raw);
  const size_t part = (z.size() + static_cast<size_t>(o.idat_chunks) - 1) / static_cast<size_t>(o.idat_chunks);
  for (size_t i = 0; i < z.size(); i += part)
    putChunk(png, "IDAT", std::vector<uint8_t>(z.begin() + static_cast<std::ptrdiff_t>(i),
                                               z.begin() + static_cast<std::ptrdiff_t>(std::min(z.size(), i + part))));
  putChunk(png, "IEND", {});
  return png;
}

TEST(PngFast, EveryFilterTypeEqualsLibpng) {
  for (int channels : {1, 3, 4})
    for (int w : {1, 2, 5, 33})
      for (int kind = 0; kind < 3; ++kind) {
        const cv::Mat img = testImage(w, 11, channels, kind, static_cast<unsigned>(w * 7 + kind));
        const int color_type = channels == 1 ? 0 : channels == 3 ? 2 : 6;
        const std::string what = std::to_string(channels) + " channels, width " + std::to_string(w) + ", kind " +
                                 std::to_string(kind);
        for (int f = 0; f < 5; ++f)  // one filter type for every row
          expectSameAsLibpng(handPng(img, [f](int) { return f; }, {color_type}), what + ", filter " + std::to_string(f));
        // Mixed rows, the stream split over several IDATs, a tEXt chunk before them.
        HandPng o;
        o.color_type = color_type;
        o.idat_chunks = 3;
        o.text_between = true;
        expectSameAsLibpng(handPng(img, [](int y) { return (y * 3 + 1) % 5; }, o), what + ", mixed filters");
      }
}

TEST(PngFast, LeavesEverythingElseToLibpngAndOutUntouched) {
  const cv::Mat img = testImage(9, 6, 3, 1, 3);
  const auto sub = [](int) { return 1; };
  const std::vector<uint8_t> good = handPng(img, sub);
  PngFastDecoder dec;
  cv::Mat out(2, 2, CV_8UC3, cv::Scalar(1, 2, 3));
  const uint8_t* before = out.data;
  // corrupt(): libpng rejects it too, so the caller skips cv::imdecode and
  // libpng's "libpng error: ..." on the terminal (issue 18).
  auto refused = [&](const std::vector<uint8_t>& png, const std::string& what, bool corrupt = false) {
    EXPECT_FALSE(dec.decode(png, out)) << what;
    EXPECT_EQ(dec.corrupt(), corrupt) << what;
    if (corrupt) {
      EXPECT_TRUE(libpngColor(png).empty()) << what;
    }
    EXPECT_EQ(out.data, before) << what;
    EXPECT_EQ(out.size(), cv::Size(2, 2)) << what;
    EXPECT_EQ(out.at<cv::Vec3b>(1, 1), cv::Vec3b(1, 2, 3)) << what;
  };
  // Not for the fast path, but fine for libpng: it decodes them as before.
  HandPng interlaced;
  interlaced.interlace = 1;
  refused(handPng(img, sub, interlaced), "interlaced");
  std::vector<uint8_t> png16;
  cv::Mat img16;
  img.convertTo(img16, CV_16UC3, 256.0);
  ASSERT_TRUE(cv::imencode(".png", img16, png16));
  refused(png16, "16-bit");
  EXPECT_FALSE(libpngColor(png16).empty());
  // Broken files: refused here, and libpng rejects them too (the frame is skipped).
  std::vector<uint8_t> bad_crc = good;
  bad_crc[bad_crc.size() - 20] ^= 0x40;  // a byte of the IDAT data
  refused(bad_crc, "IDAT byte flipped (CRC)", true);
  EXPECT_TRUE(libpngColor(bad_crc).empty());
  refused(std::vector<uint8_t>(good.begin(), good.begin() + static_cast<std::ptrdiff_t>(good.size() - 30)),
          "truncated", true);
  refused(handPng(img, [](int y) { return y == 3 ? 5 : 0; }), "filter type 5", true);
  EXPECT_TRUE(libpngColor(handPng(img, [](int y) { return y == 3 ? 5 : 0; })).empty());
  refused(std::vector<uint8_t>(good.begin(), good.begin() + 8), "signature only", true);
  refused({'n', 'o', 't', ' ', 'a', ' ', 'p', 'n', 'g'}, "not a png");
  std::vector<uint8_t> jpg;
  ASSERT_TRUE(cv::imencode(".jpg", img, jpg));
  refused(jpg, "jpeg");
  // And the good one decodes (into out's buffer when the size matches).
  cv::Mat same(img.rows, img.cols, CV_8UC3);
  const uint8_t* buf = same.data;
  ASSERT_TRUE(dec.decode(good, same));
  EXPECT_EQ(same.data, buf) << "the frame buffer is reused";
  EXPECT_EQ(cv::norm(same, libpngColor(good), cv::NORM_INF), 0.0);
}

// SourceOptions::gray: every frame of a folder (fast-path PNGs, a JPEG
// through OpenCV, a grey and an RGBA PNG) is exactly BGR2GRAY of the colour
// frame; an unreadable one is still skipped.
TEST(ImageFolder, GrayFramesAreTheColourFramesBgr2Gray) {
  TempDir dir;
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(cv::imwrite((dir.path / ("f" + std::to_string(i) + ".png")).string(), numbered(i)));
  ASSERT_TRUE(cv::imwrite((dir.path / "f4.jpg").string(), numbered(4)));
  cv::Mat g5;
  cv::cvtColor(numbered(5), g5, cv::COLOR_BGR2GRAY);
  ASSERT_TRUE(cv::imwrite((dir.path / "f5.png").string(), g5));
  cv::Mat a6;
  cv::cvtColor(numbered(6), a6, cv::COLOR_BGR2BGRA);
  ASSERT_TRUE(cv::imwrite((dir.path / "f6.png").string(), a6));
  std::ofstream((dir.path / "f7.png").string()) << "not a png";
  SourceOptions color_opts, gray_opts;
  gray_opts.gray = true;
  auto color = openSource(dir.path.string(), color_opts);
  auto gray = openSource(dir.path.string(), gray_opts);
  Frame c, g;
  int n = 0;
  while (color->read(c, std::chrono::milliseconds(100)) == ReadStatus::kFrame) {
    ASSERT_EQ(gray->read(g, std::chrono::milliseconds(100)), ReadStatus::kFrame);
    EXPECT_EQ(g.skipped, c.skipped) << n;
    EXPECT_EQ(g.index, c.index);
    if (!c.skipped) {
      ASSERT_EQ(g.image.type(), CV_8UC1) << n;
      cv::Mat want;
      cv::cvtColor(c.image, want, cv::COLOR_BGR2GRAY);
      EXPECT_EQ(cv::norm(g.image, want, cv::NORM_INF), 0.0) << "frame " << n;
    }
    ++n;
  }
  EXPECT_EQ(n, 8);
  EXPECT_TRUE(c.skipped) << "the last one is not an image";
  EXPECT_EQ(gray->read(g, std::chrono::milliseconds(100)), ReadStatus::kEnd);
}

}  // namespace
}  // namespace digiteyes
