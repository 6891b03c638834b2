// Issue 20 items 3-4: `--out udp://HOST:PORT` (one JSON line per datagram) and
// `--overlay-video FILE` through the real executable: a loopback receiver (a
// real UDP socket here) gets every line in order, the same bytes as the --out
// file of the same run; with no receiver the run's file and timing are as
// without it; the video has the run's frame count and size and its frames
// resemble the overlay PNGs; bad URIs and video paths exit 2 naming the problem.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "capture/line_sinks.hpp"
#include "core/error.hpp"
#include "tests/test_util.hpp"
#include "tests/udp_receiver.hpp"

using digiteyes::test::bin;
using digiteyes::test::run;
namespace fs = std::filesystem;

namespace {

// A synth folder rendered once per test binary run.
std::string synthFolder(int frames) {
  const std::string d = testing::TempDir() + "/streams_synth_" + std::to_string(frames);
  const std::string why =
      digiteyes::test::sharedSynthFolder(d, "--scenario seed-curl --frames " + std::to_string(frames));
  EXPECT_EQ(why, "");
  return d;
}

std::vector<std::string> lines(const std::string& path) {
  std::ifstream f(path);
  std::vector<std::string> v;
  for (std::string l; std::getline(f, l);) v.push_back(l);
  return v;
}

using Receiver = digiteyes::test::UdpReceiver;
int deadPort() { return digiteyes::test::deadUdpPort(); }

double secondsOf(const std::string& cmd, std::string* out) {
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(run(cmd, out), 0) << cmd << "\n" << *out;
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// No temporaries (hidden files) left in a folder.
void expectNoHiddenFiles(const std::string& dir) {
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_NE(e.path().filename().string()[0], '.') << "left behind: " << e.path();
}

void expectExit2(const std::string& cmd, const std::vector<std::string>& needles) {
  std::string out;
  EXPECT_EQ(run(cmd, &out), 2) << cmd << "\n" << out;
  for (const auto& n : needles)
    EXPECT_NE(out.find(n), std::string::npos) << "missing '" << n << "' in: " << out;
}

double psnr(const cv::Mat& a, const cv::Mat& b) { return cv::PSNR(a, b); }

}  // namespace

namespace {
// `cmd --out FILE --out udp://127.0.0.1:PORT` with a receiver on PORT: it got
// `n` datagrams, each the file's line (with its newline), in order.
void expectStreamIsTheFile(const std::string& cmd, const std::string& file, size_t n) {
  fs::remove(file);
  Receiver rx;
  const std::string uri = "udp://127.0.0.1:" + std::to_string(rx.port());
  std::string out;
  ASSERT_EQ(run(cmd + " --out " + file + " --out " + uri, &out), 0) << out;
  rx.stop();
  const auto want = lines(file);
  ASSERT_EQ(want.size(), n);
  ASSERT_EQ(rx.datagrams.size(), want.size()) << out;
  for (size_t i = 0; i < want.size(); ++i)
    EXPECT_EQ(rx.datagrams[i], want[i] + "\n") << "datagram " << i;
  EXPECT_NE(out.find(uri + ": " + std::to_string(n) + " of " + std::to_string(n) + " lines sent"),
            std::string::npos)
      << out;
}
}  // namespace

TEST(UdpOut, LoopbackReceiverGetsEveryLineInOrderAsTheFile) {
  const std::string seq = synthFolder(40);
  expectStreamIsTheFile(bin() + " track --source " + seq + " --detector off",
                        testing::TempDir() + "/udp_same_run.jsonl", 40);
  // `detect` shares the writer path: the same for its lines.
  expectStreamIsTheFile(bin() + " detect --source " + seq + " --max-frames 6",
                        testing::TempDir() + "/udp_detect_same_run.jsonl", 6);
}

TEST(UdpOut, NoReceiverNeitherStopsNorSlowsTheTracker) {
  const std::string seq = synthFolder(40);
  const std::string with = testing::TempDir() + "/udp_dead_with.jsonl";
  const std::string without = testing::TempDir() + "/udp_dead_without.jsonl";
  const std::string uri = "udp://127.0.0.1:" + std::to_string(deadPort());
  std::string out_with, out_without;
  const std::string base = bin() + " track --source " + seq + " --detector off";
  const double t_without = secondsOf(base + " --out " + without, &out_without);
  const double t_with = secondsOf(base + " --out " + with + " --out " + uri, &out_with);
  // Every line in the file, the same as without the stream (timings aside:
  // compared by frame and state).
  const auto a = lines(with), b = lines(without);
  ASSERT_EQ(a.size(), 40u) << out_with;
  ASSERT_EQ(b.size(), 40u);
  for (size_t i = 0; i < a.size(); ++i) {
    const std::string key = "\"state\":";
    const auto sa = a[i].substr(a[i].find(key), 600), sb = b[i].substr(b[i].find(key), 600);
    EXPECT_EQ(sa, sb) << "line " << i;
  }
  // The refusals are counted, not fatal; and the run is not slowed (loosely:
  // a shared machine's noise, never a stall of the send path).
  EXPECT_NE(out_with.find("refused (no receiver)"), std::string::npos) << out_with;
  EXPECT_EQ(out_with.find(" 0 refused"), std::string::npos)
      << "no ECONNREFUSED seen on loopback: " << out_with;
  EXPECT_LT(t_with, 1.5 * t_without + 2.0)
      << "with a dead port " << t_with << " s, without " << t_without << " s";
  std::cerr << "track of 40 frames: " << t_without << " s without the stream, " << t_with
            << " s with a dead port\n";
}

TEST(UdpOut, BadUrisExit2BeforeAnyWork) {
  const std::string seq = synthFolder(40);
  const std::string out_file = testing::TempDir() + "/udp_bad_never.jsonl";
  fs::remove(out_file);
  for (const std::string& cmd :
       {"track --source " + seq, "detect --source " + seq, "live --source " + seq}) {
    const std::string c = bin() + " " + cmd + " --out " + out_file;
    expectExit2(c + " --out udp://127.0.0.1", {"udp://127.0.0.1", "missing port"});
    expectExit2(c + " --out udp://127.0.0.1:0", {"the port must be in 1..65535, got 0"});
    expectExit2(c + " --out udp://127.0.0.1:65536", {"the port must be in 1..65535, got 65536"});
    expectExit2(c + " --out udp://127.0.0.1:50x", {"the port must be a number"});
    expectExit2(c + " --out udp://no-such-host.invalid:5005",
                {"unknown host 'no-such-host.invalid'"});
    expectExit2(c + " --out udp://:5005", {"missing host"});
    EXPECT_FALSE(fs::exists(out_file))
        << cmd << ": the other --out was written before the URI was checked";
  }
}

TEST(OverlayVideo, FrameCountSizeAndPicturesOfTheRun) {
  const std::string seq = synthFolder(12);
  for (const std::string& ext : {std::string(".mp4"), std::string(".avi")}) {
    const std::string dir = testing::TempDir() + "/overlay_video_pngs" + ext.substr(1);
    const std::string vdir = testing::TempDir() + "/overlay_video_out" + ext.substr(1);
    fs::remove_all(dir);
    fs::remove_all(vdir);
    fs::create_directories(vdir);
    const std::string video = vdir + "/track" + ext;
    std::string out;
    ASSERT_EQ(run(bin() + " track --source " + seq + " --detector off --overlay-dir " + dir +
                      " --overlay-video " + video + " --overlay-fps 25",
                  &out),
              0)
        << out;
    expectNoHiddenFiles(vdir);
    cv::VideoCapture cap(video);
    ASSERT_TRUE(cap.isOpened()) << video;
    EXPECT_EQ(cap.get(cv::CAP_PROP_FRAME_WIDTH), 640);
    EXPECT_EQ(cap.get(cv::CAP_PROP_FRAME_HEIGHT), 480);
    EXPECT_NEAR(cap.get(cv::CAP_PROP_FPS), 25, 0.01);
    int n = 0;
    for (cv::Mat f; cap.read(f); ++n) {
      char name[32];
      std::snprintf(name, sizeof name, "/%06d.png", n);
      const cv::Mat png = cv::imread(dir + name);
      ASSERT_FALSE(png.empty()) << dir + name;
      ASSERT_EQ(f.size(), png.size());
      // Frame N is overlay PNG N (lossy codecs: a PSNR bound; another frame's picture is far
      // lower).
      EXPECT_GT(psnr(f, png), 28) << ext << " frame " << n;
      if (n > 0) {
        std::snprintf(name, sizeof name, "/%06d.png", n - 1);
        EXPECT_GT(psnr(f, png), psnr(f, cv::imread(dir + name)))
            << ext << " frame " << n << " is not frame " << n - 1;
      }
    }
    EXPECT_EQ(n, 12) << ext;
  }
  // detect: the same door.
  const std::string dvideo = testing::TempDir() + "/overlay_video_detect.avi";
  fs::remove(dvideo);
  std::string out;
  ASSERT_EQ(
      run(bin() + " detect --source " + seq + " --max-frames 5 --overlay-video " + dvideo, &out), 0)
      << out;
  cv::VideoCapture cap(dvideo);
  ASSERT_TRUE(cap.isOpened());
  int n = 0;
  for (cv::Mat f; cap.read(f); ++n) EXPECT_EQ(f.size(), cv::Size(640, 480));
  EXPECT_EQ(n, 5);
}

TEST(OverlayVideo, BadPathsExit2AndFailedRunsLeaveNoVideo) {
  const std::string seq = synthFolder(12);
  const std::string d = testing::TempDir() + "/overlay_video_bad";
  fs::remove_all(d);
  fs::create_directories(d + "/afolder");
  for (const std::string& cmd :
       {"track --source " + seq + " --detector off", "detect --source " + seq}) {
    const std::string c = bin() + " " + cmd;
    expectExit2(c + " --overlay-video " + d + "/v.mkv",
                {"cannot write a video of type '.mkv'", ".mp4", ".avi"});
    expectExit2(c + " --overlay-video " + d + "/noext", {"cannot write a video of type '(none)'"});
    expectExit2(c + " --overlay-video /no/such/dir/v.mp4", {"/no/such/dir", "does not exist"});
    expectExit2(c + " --overlay-video " + d + "/afolder", {"afolder"});
    expectExit2(c + " --overlay-video " + seq + "/v.mp4", {"would overwrite the input"});
    expectExit2(c + " --overlay-fps 10", {"--overlay-fps requires --overlay-video"});
    expectExit2(c + " --overlay-video " + d + "/v.mp4 --overlay-fps 0", {"--overlay-fps"});
  }
  // A run that fails part-way (frame 6 has another size) leaves no video, nor a temporary.
  const std::string broken = d + "/broken";
  fs::create_directories(broken);
  for (const auto& e : fs::directory_iterator(seq))
    fs::copy(e.path(), broken / e.path().filename());
  cv::imwrite(broken + "/000006.png", cv::Mat(240, 320, CV_8UC3, cv::Scalar(0, 0, 0)));
  const std::string vdir = d + "/out";
  fs::create_directories(vdir);
  std::string out;
  EXPECT_EQ(run(bin() + " track --source " + broken + " --detector off --overlay-video " + vdir +
                    "/v.mp4",
                &out),
            2)
      << out;
  EXPECT_NE(out.find("every frame must have the camera's size"), std::string::npos) << out;
  EXPECT_TRUE(fs::is_empty(vdir)) << "a failed run left " << fs::directory_iterator(vdir)->path();
}

// The sink itself: a line too long for one datagram is dropped whole and
// counted (never split or cut), and the next line still arrives.
TEST(UdpLineSink, OverlongLineDroppedWholeTheNextArrives) {
  Receiver rx;
  digiteyes::UdpLineSink sink("udp://127.0.0.1:" + std::to_string(rx.port()));
  sink.writeRaw("{\"frame\":0}");
  sink.writeRaw("{\"frame\":1,\"pad\":\"" + std::string(digiteyes::UdpLineSink::kMaxDatagram, 'x') + "\"}");
  sink.writeRaw("{\"frame\":2}");
  sink.close();
  rx.stop();
  EXPECT_EQ(sink.lines(), 3);
  EXPECT_EQ(sink.sent(), 2);
  EXPECT_EQ(sink.tooBig(), 1);
  ASSERT_EQ(rx.datagrams.size(), 2u);
  EXPECT_EQ(rx.datagrams[0], "{\"frame\":0}\n");
  EXPECT_EQ(rx.datagrams[1], "{\"frame\":2}\n");
  EXPECT_NE(sink.report().find("1 too big"), std::string::npos) << sink.report();
}

// A receiver that never reads (its buffer fills) or is not there: writes
// never block; what is not taken is counted.
TEST(UdpLineSink, NeverBlocksOnAFullOrMissingReceiver) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  int small = 4096;
  ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  const std::string line(4000, 'x');
  for (const int port : {static_cast<int>(ntohs(a.sin_port)), deadPort()}) {
    digiteyes::UdpLineSink sink("udp://127.0.0.1:" + std::to_string(port));
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < 5000; ++i) sink.writeRaw(line);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_LT(s, 2.0) << "5000 sends took " << s << " s";
    EXPECT_EQ(sink.lines(), 5000);
    EXPECT_EQ(sink.sent() + sink.refused() + sink.bufferFull() + sink.otherErrors(), 5000)
        << sink.report();
    std::cerr << sink.report() << " in " << s << " s\n";
  }
  ::close(fd);
}

TEST(UdpLineSink, UriRules) {
  EXPECT_EQ(digiteyes::parseUdpUri("udp://[::1]:9").host, "::1");
  EXPECT_EQ(digiteyes::parseUdpUri("udp://localhost:65535").port, 65535);
  EXPECT_THROW(digiteyes::parseUdpUri("udp://localhost:65535/x"), digiteyes::InputError);
  EXPECT_THROW(digiteyes::parseUdpUri("udp://[::1:9"), digiteyes::InputError);
  EXPECT_THROW(digiteyes::parseUdpUri("udp://h:-1"), digiteyes::InputError);
  EXPECT_THROW(digiteyes::checkLineSinkSpecs({"a.jsonl", "a.jsonl"}), digiteyes::InputError);
  EXPECT_NO_THROW(digiteyes::checkLineSinkSpecs({"a.jsonl", "udp://127.0.0.1:9"}));
}
