// Frame sources that run without a camera: image folders (numeric order, a
// corrupt frame in the middle), video files (MJPG AVI written here), the URI
// parser and its errors, the capture thread (end marker, stall, stop) and the
// V4L2 errors reachable on any machine (missing node, a non-V4L2 node).
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "capture/capture_thread.hpp"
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

}  // namespace
}  // namespace digiteyes
