// Fault injection against `digiteyes track` end to end (docs/reliability.md):
// corrupt, truncated and empty frames in the middle of an image folder and of
// a video, the output disk filling up (a 64 KiB tmpfs, /dev/full, a file size
// limit), SIGINT and SIGTERM mid-run, and a live source that stalls mid-stream
// (through the pipeline: capture thread, ring, tracker thread, JSON-lines
// sink; and through `digiteyes track` itself with --stall-timeout). What must hold: the run keeps going or stops cleanly with a message
// that names the problem, and what was already written is intact: every line
// complete and parsable, frames in order. The camera vanishing mid-stream is
// tested in the VM (tests/vm, vm_device_removed).
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "capture/pipeline.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"
#include "core/record.hpp"
#include "tests/test_util.hpp"

extern char** environ;

using namespace digiteyes;
namespace fs = std::filesystem;

namespace {

constexpr int kFrames = 16;

struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("digiteyes-faults-" + std::to_string(::getpid()) + "-" + std::to_string(counter()++));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  static int& counter() {
    static int n = 0;
    return n;
  }
};

std::string readAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A synthetic full-hand sequence (frames, camera.yaml, truth.jsonl), rendered once.
const fs::path& sequence() {
  static TempDir dir;
  static fs::path seq = [] {
    fs::path p = dir.path / "seq";
    std::string out;
    int st = test::run(test::bin() + " synth --scenario full-hand --size 320x240 --frames " + std::to_string(kFrames) +
                           " --out " + p.string(),
                       &out);
    EXPECT_EQ(st, 0) << out;
    return p;
  }();
  return seq;
}

std::vector<fs::path> framesOf(const fs::path& dir) {
  std::vector<fs::path> f;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".png") f.push_back(e.path());
  std::sort(f.begin(), f.end());
  return f;
}

fs::path copySequence(const fs::path& to) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(sequence())) fs::copy(e.path(), to / e.path().filename());
  return to;
}

std::string track(const fs::path& source, const std::string& out, const std::string& extra = "") {
  return test::bin() + " track --source " + source.string() + " --out " + out + " --pyramid 2 " + extra;
}

// The output read strictly: readJsonLines throws on a line without its newline
// or one that does not parse.
// `consecutive`: frame numbers go up by one (no drops).
std::vector<FrameRecord> strictLines(const fs::path& p, bool consecutive = true) {
  std::vector<FrameRecord> recs;
  EXPECT_NO_THROW(recs = readJsonLines(p.string())) << readAll(p).substr(0, 300);
  for (size_t i = 1; i < recs.size(); ++i) {
    if (consecutive) EXPECT_EQ(recs[i].frame, recs[i - 1].frame + 1) << "frames in order";
    else EXPECT_GT(recs[i].frame, recs[i - 1].frame) << "frames in order";
  }
  return recs;
}

}  // namespace

// Frames 4 (truncated), 8 (bytes overwritten) and 11 (empty) of a folder: each
// is skipped with a warning naming the file and a line that says "skipped",
// the other frames are tracked, the run ends normally.
TEST(Faults, FolderWithCorruptTruncatedAndEmptyFrames) {
  TempDir dir;
  const fs::path seq = copySequence(dir.path / "seq");
  const auto frames = framesOf(seq);
  ASSERT_EQ(frames.size(), static_cast<size_t>(kFrames));
  {
    std::string png = readAll(frames[4]);
    std::ofstream(frames[4], std::ios::binary | std::ios::trunc) << png.substr(0, png.size() / 2);
    png = readAll(frames[8]);
    for (size_t i = png.size() / 3; i < png.size() / 3 + 64; ++i) png[i] = static_cast<char>(i * 37);
    std::ofstream(frames[8], std::ios::binary | std::ios::trunc) << png;
    std::ofstream(frames[11], std::ios::binary | std::ios::trunc);
  }
  const fs::path out = dir.path / "out.jsonl";
  std::string log;
  ASSERT_EQ(test::run(track(seq, out.string()), &log), 0) << log;
  auto recs = strictLines(out);
  ASSERT_EQ(recs.size(), static_cast<size_t>(kFrames)) << log;
  for (int i = 0; i < kFrames; ++i) {
    const bool bad = i == 4 || i == 8 || i == 11;
    EXPECT_EQ(recs[i].skipped, bad) << "frame " << i;
    EXPECT_EQ(recs[i].frame, i);
    if (bad) {
      EXPECT_NE(log.find("warning: frame " + std::to_string(i) + " skipped: " + frames[i].string()), std::string::npos)
          << log;
      // The held state is written, not a guess from garbage pixels.
      EXPECT_EQ(recs[i].state.size(), recs[i - 1].state.size());
    }
  }
  EXPECT_NE(log.find("3 skipped"), std::string::npos) << log;
}

// A frame of another size in the middle of a folder (an image from another
// camera): the run stops with a message naming the frame, its file and both
// sizes; the lines before it are complete.
TEST(Faults, FolderFrameOfTheWrongSize) {
  TempDir dir;
  const fs::path seq = copySequence(dir.path / "seq");
  const auto frames = framesOf(seq);
  cv::Mat small;
  cv::resize(cv::imread(frames[6].string()), small, cv::Size(300, 200));
  ASSERT_TRUE(cv::imwrite(frames[6].string(), small));
  const fs::path out = dir.path / "out.jsonl";
  std::string log;
  EXPECT_EQ(test::run(track(seq, out.string()), &log), 2) << log;
  EXPECT_NE(log.find("digiteyes: error: " + seq.string() + ": frame 6 (" + frames[6].string() +
                     ") is 300x200, but the camera is 320x240"),
            std::string::npos)
      << log;
  auto recs = strictLines(out);
  EXPECT_EQ(recs.size(), 6u) << log;
}

// Every source runs through the pipeline: each line carries latency_ms
// (capture timestamp -> result published) and the summary gives its spread;
// --max-frames writes exactly that many lines although the blocking ring
// holds more frames when the stop comes; --loop numbers on across passes.
TEST(Faults, TrackLinesCarryLatencyMaxFramesAndLoop) {
  TempDir dir;
  const fs::path out = dir.path / "out.jsonl";
  std::string log;
  ASSERT_EQ(test::run(track(sequence(), out.string(), "--max-frames 5"), &log), 0) << log;
  EXPECT_EQ(strictLines(out).size(), 5u) << log;
  EXPECT_NE(log.find("digiteyes: 5 frames"), std::string::npos) << log;
  EXPECT_NE(log.find("latency capture->result: mean"), std::string::npos) << log;
  EXPECT_NE(log.find("(blocking, capacity 4)"), std::string::npos) << log;
  std::istringstream lines(readAll(out));
  int with_latency = 0;
  for (std::string l; std::getline(lines, l);) {
    const auto at = l.find("\"latency_ms\":");
    ASSERT_NE(at, std::string::npos) << l.substr(0, 200);
    EXPECT_GE(std::stod(l.substr(at + 13)), 0.0);
    ++with_latency;
  }
  EXPECT_EQ(with_latency, 5);

  ASSERT_EQ(test::run(track(sequence(), out.string(), "--loop --max-frames " + std::to_string(2 * kFrames + 3)), &log), 0)
      << log;
  auto recs = strictLines(out);  // consecutive frame numbers through the restarts
  ASSERT_EQ(recs.size(), static_cast<size_t>(2 * kFrames + 3)) << log;
  EXPECT_EQ(recs.back().frame, 2 * kFrames + 2);
  EXPECT_GT(recs[kFrames].t, recs[kFrames - 1].t);
}

// synth: (the renderer, live at its rate) through `track`: its own camera and
// first pose; lines in order with latency and the ring's drop count.
TEST(Faults, TrackSynthSource) {
  TempDir dir;
  const fs::path out = dir.path / "out.jsonl";
  std::string log;
  ASSERT_EQ(test::run(test::bin() + " track --source synth:seed-curl --pyramid 2 --max-frames 6 --out " + out.string(),
                      &log),
            0)
      << log;
  auto recs = strictLines(out, false);  // latest-wins: frames may be dropped
  ASSERT_GE(recs.size(), 1u) << log;
  EXPECT_LE(recs.size(), 6u) << log;
  EXPECT_NE(readAll(out).find("\"dropped\":"), std::string::npos);
  EXPECT_NE(log.find("(latest-wins, capacity 2)"), std::string::npos) << log;
  for (const auto& r : recs)
    for (const auto& [n, v] : r.state) EXPECT_TRUE(std::isfinite(v)) << n;
}

// The first frame cannot be read: there is nothing to initialise on, so the
// run stops with a clear error (it once initialised on the buffer's garbage).
TEST(Faults, FolderWithUnreadableFirstFrame) {
  TempDir dir;
  const fs::path seq = copySequence(dir.path / "seq");
  const auto frames = framesOf(seq);
  std::ofstream(frames[0], std::ios::binary | std::ios::trunc) << "not a png";
  std::string log;
  EXPECT_EQ(test::run(track(seq, (dir.path / "out.jsonl").string()), &log), 2) << log;
  EXPECT_NE(log.find("first frame is unreadable"), std::string::npos) << log;
  EXPECT_NE(log.find(frames[0].string()), std::string::npos) << log;
}

namespace {

// The sequence as an MJPG AVI: the frames one JPEG each, in order.
fs::path writeVideo(const fs::path& dir) {
  const fs::path path = dir / "clip.avi";
  cv::VideoWriter vw(path.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30, cv::Size(320, 240));
  EXPECT_TRUE(vw.isOpened());
  for (const auto& f : framesOf(sequence())) vw.write(cv::imread(f.string()));
  vw.release();
  fs::copy(sequence() / "camera.yaml", dir / "camera.yaml");
  return path;
}

// Byte offsets of the JPEG frames (SOI markers) in the file.
std::vector<size_t> jpegStarts(const std::string& bytes) {
  std::vector<size_t> at;
  for (size_t i = 0; i + 3 < bytes.size(); ++i)
    if (static_cast<unsigned char>(bytes[i]) == 0xFF && static_cast<unsigned char>(bytes[i + 1]) == 0xD8 &&
        static_cast<unsigned char>(bytes[i + 2]) == 0xFF)
      at.push_back(i);
  return at;
}

std::string trackVideo(const fs::path& video, const fs::path& dir, const std::string& out) {
  return test::bin() + " track --source " + video.string() + " --camera " + (dir / "camera.yaml").string() +
         " --init " + (dir / "init.json").string() + " --out " + out + " --pyramid 2";
}

void writeInitFromTruth(const fs::path& dir) {
  auto truth = readJsonLines((sequence() / "truth.jsonl").string());
  std::string j = "{\"state\": {";
  for (size_t i = 0; i < truth[0].state.size(); ++i)
    j += (i ? ", \"" : "\"") + truth[0].state[i].first + "\": " + std::to_string(truth[0].state[i].second);
  std::ofstream(dir / "init.json") << j << "}}\n";
}

}  // namespace

// A video cut off in the middle of frame 9 (a copy that did not finish): the
// frames before are tracked, the cut is reported as a skipped frame and a
// warning, and the run stops there cleanly.
TEST(Faults, VideoTruncatedInTheMiddle) {
  TempDir dir;
  const fs::path video = writeVideo(dir.path);
  writeInitFromTruth(dir.path);
  std::string bytes = readAll(video);
  auto starts = jpegStarts(bytes);
  ASSERT_EQ(starts.size(), static_cast<size_t>(kFrames));
  fs::resize_file(video, starts[9] + 200);
  const fs::path out = dir.path / "out.jsonl";
  std::string log;
  ASSERT_EQ(test::run(trackVideo(video, dir.path, out.string()), &log), 0) << log;
  auto recs = strictLines(out);
  ASSERT_GE(recs.size(), 9u) << log;
  ASSERT_LE(recs.size(), 10u) << log;
  for (size_t i = 0; i < 9; ++i) EXPECT_FALSE(recs[i].skipped) << i;
  ASSERT_EQ(recs.size(), 10u) << "the cut frame must be reported\n" << log;
  EXPECT_TRUE(recs[9].skipped);
  EXPECT_NE(log.find("warning: frame 9 skipped"), std::string::npos) << log;
  EXPECT_NE(log.find("stopping there"), std::string::npos) << log;
}

// Frame 7's JPEG data overwritten with garbage: the decoder refuses it (the
// frame is skipped with a warning and the run stops there) or conceals it
// (the frame is tracked like any other); either way no crash, every line
// intact, and the frames before it all tracked.
TEST(Faults, VideoWithCorruptFrameInTheMiddle) {
  TempDir dir;
  const fs::path video = writeVideo(dir.path);
  writeInitFromTruth(dir.path);
  std::string bytes = readAll(video);
  auto starts = jpegStarts(bytes);
  ASSERT_EQ(starts.size(), static_cast<size_t>(kFrames));
  for (size_t i = starts[7] + 2; i < starts[8] - 16; ++i) bytes[i] = static_cast<char>((i * 131) & 0xFF);
  std::ofstream(video, std::ios::binary | std::ios::trunc) << bytes;
  const fs::path out = dir.path / "out.jsonl";
  std::string log;
  ASSERT_EQ(test::run(trackVideo(video, dir.path, out.string()), &log), 0) << log;
  auto recs = strictLines(out);
  ASSERT_GE(recs.size(), 8u) << log;
  for (size_t i = 0; i < 7; ++i) EXPECT_FALSE(recs[i].skipped) << i;
  if (recs.size() < static_cast<size_t>(kFrames)) {
    EXPECT_TRUE(recs.back().skipped) << "a run that stops early says which frame stopped it\n" << log;
    EXPECT_NE(log.find("skipped"), std::string::npos) << log;
  }
  for (const auto& r : recs)
    for (const auto& [n, v] : r.state) EXPECT_TRUE(std::isfinite(v)) << n;
}

namespace {

// Checks a run that hit a full disk: exit 2, the message names the file and
// the cause, and what is in the file is whole lines only.
void expectDiskFull(int status, const std::string& log, const fs::path& out, const std::string& cause,
                    size_t min_lines) {
  EXPECT_EQ(status, 2) << log;
  EXPECT_NE(log.find("digiteyes: error: " + out.string() + ": write failed: " + cause), std::string::npos) << log;
  const std::string text = readAll(out);
  EXPECT_TRUE(text.empty() || text.back() == '\n') << "a partial line was left at the end";
  auto recs = strictLines(out);
  EXPECT_GE(recs.size(), min_lines) << log;
  for (size_t i = 0; i < recs.size(); ++i) EXPECT_EQ(recs[i].frame, static_cast<int64_t>(i));
}

}  // namespace

// The output on a 64 KiB tmpfs: about 20 lines fit. Needs root (mount).
TEST(Faults, DiskFullOnTinyTmpfs) {
  TempDir dir;
  const fs::path mnt = dir.path / "tiny";
  fs::create_directories(mnt);
  if (::mount("tmpfs", mnt.c_str(), "tmpfs", 0, "size=64k") != 0)
    GTEST_SKIP() << "cannot mount a tmpfs here (" << std::strerror(errno)
                 << "; needs root); DiskFullAtFileSizeLimit covers the same path";
  struct Unmount {
    fs::path p;
    ~Unmount() { ::umount2(p.c_str(), MNT_DETACH); }
  } unmount{mnt};
  const fs::path out = mnt / "out.jsonl";
  std::string log;
  int st = test::run(track(sequence(), out.string(), "--loop --max-frames 400"), &log);
  expectDiskFull(st, log, out, "No space left on device", 3);
  EXPECT_LT(fs::file_size(out), 64u * 1024) << log;
}

// The same without root: a file size limit (ulimit -f, SIGXFSZ ignored) makes
// the write fail with EFBIG at 32 KiB.
TEST(Faults, DiskFullAtFileSizeLimit) {
  TempDir dir;
  const fs::path out = dir.path / "out.jsonl";
  std::string log;
  int st = test::run("bash -c 'ulimit -f 32; trap \"\" XFSZ; exec " + track(sequence(), out.string(), "--loop --max-frames 400") + "'", &log);
  expectDiskFull(st, log, out, "File too large", 3);
  EXPECT_LE(fs::file_size(out), 32u * 1024);
}

// /dev/full: the very first line fails.
TEST(Faults, DiskFullDevFull) {
  // The kernel's full device (a character device, major 1, minor 7), not a
  // file of that name that an earlier writer may have left.
  struct stat dev;
  if (::stat("/dev/full", &dev) != 0) GTEST_SKIP() << "no /dev/full";
  if (!S_ISCHR(dev.st_mode) || major(dev.st_rdev) != 1 || minor(dev.st_rdev) != 7)
    GTEST_SKIP() << "/dev/full is not the kernel's full device (a character device 1, 7) on this machine";
  std::string log;
  int st = test::run(track(sequence(), "/dev/full"), &log);
  EXPECT_EQ(st, 2) << log;
  EXPECT_NE(log.find("digiteyes: error: /dev/full: write failed: No space left on device"), std::string::npos) << log;
}

namespace {

// Starts `digiteyes track` (stderr to a file), waits until `lines` lines are
// out, sends `sig`, and returns the exit status.
int trackThenSignal(const fs::path& out, const fs::path& err, int sig, size_t lines) {
  std::vector<std::string> args = {test::bin(), "track", "--source", sequence().string(), "--out", out.string(),
                                   "--pyramid", "2", "--loop"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, STDERR_FILENO, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
  pid_t pid = 0;
  EXPECT_EQ(posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < deadline) {
    const std::string text = readAll(out);
    if (static_cast<size_t>(std::count(text.begin(), text.end(), '\n')) >= lines) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ::kill(pid, sig);
  int status = 0;
  ::waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 1000 + WTERMSIG(status);
}

void expectStoppedBySignal(int sig, const char* name) {
  TempDir dir;
  const fs::path out = dir.path / "out.jsonl", err = dir.path / "err.txt";
  // Past the end of the folder (--loop): the stop comes mid-run, not at the end.
  const int st = trackThenSignal(out, err, sig, kFrames + 4);
  const std::string log = readAll(err);
  EXPECT_EQ(st, 128 + sig) << log;
  auto recs = strictLines(out);
  EXPECT_GE(recs.size(), static_cast<size_t>(kFrames + 4)) << log;
  // The summary is written and counts exactly the lines in the file.
  EXPECT_NE(log.find("digiteyes: " + std::to_string(recs.size()) + " frames"), std::string::npos) << log;
  EXPECT_NE(log.find(std::string("interrupted by ") + name + " after " + std::to_string(recs.size()) + " frames"),
            std::string::npos)
      << log;
}

}  // namespace

TEST(Faults, SigintMidRunLeavesCompleteLinesAndSummary) { expectStoppedBySignal(SIGINT, "SIGINT"); }
TEST(Faults, SigtermMidRunLeavesCompleteLinesAndSummary) { expectStoppedBySignal(SIGTERM, "SIGTERM"); }

namespace {

// A camera that delivers `frames` frames and then nothing (a stalled driver,
// a half-broken cable): read() keeps timing out.
class StallingSource final : public FrameSource {
 public:
  explicit StallingSource(int frames) : frames_(frames) {}
  void open() override {}
  ReadStatus read(Frame& out, std::chrono::milliseconds timeout) override {
    if (served_ >= frames_) {
      std::this_thread::sleep_for(timeout);
      return ReadStatus::kTimeout;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    out.image.create(48, 64, CV_8UC3);
    out.image.setTo(cv::Scalar::all(served_ % 200));
    out.index = served_;
    out.sequence = static_cast<uint64_t>(served_);
    out.t_ns = steadyNowNs();
    out.skipped = out.end_of_stream = false;
    ++served_;
    return ReadStatus::kFrame;
  }
  bool isLive() const override { return true; }
  bool monotonicTimestamps() const override { return true; }
  std::string description() const override { return "v4l2:/dev/video9 (stalls after " + std::to_string(frames_) + ")"; }

 private:
  int frames_;
  int served_ = 0;
};

}  // namespace

// No frame for seconds in the middle of a live stream: the capture thread's
// stall timeout ends the run with a message naming the device; the lines of
// the frames before the stall are all in the file, complete; the sink is
// flushed once, last.
TEST(Faults, LiveSourceStallsMidStream) {
  TempDir dir;
  const fs::path out = dir.path / "stall.jsonl";
  JsonLinesWriter writer(out.string());
  int flushed = 0, written = 0;
  PipelineConfig pc;
  pc.handle_signals = false;
  pc.capture.poll = std::chrono::milliseconds(50);
  pc.capture.stall_timeout_s = 1.5;
  Pipeline<FrameRecord> p(
      std::make_unique<StallingSource>(25), pc,
      [](const Frame& f) {
        FrameRecord r;
        r.frame = f.index;
        r.t = static_cast<double>(f.t_ns) * 1e-9;
        return r;
      },
      [&](const Snapshot<FrameRecord>& s) {
        EXPECT_EQ(flushed, 0) << "no sink call after flush";
        writer.write(s.result);
        ++written;
      },
      [&] {
        ++flushed;
        writer.close();
      });
  const auto t0 = std::chrono::steady_clock::now();
  p.start();
  PipelineSummary s = p.wait();
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(s.error.find("v4l2:/dev/video9"), std::string::npos) << s.error;
  EXPECT_NE(s.error.find("no frame for 1.5 s (device stalled)"), std::string::npos) << s.error;
  EXPECT_EQ(flushed, 1);
  EXPECT_GT(wall_s, 1.5);
  EXPECT_LT(wall_s, 10.0) << "the stall must end the run, not hang it";
  auto recs = strictLines(out, false);
  EXPECT_EQ(static_cast<int>(recs.size()), written);
  EXPECT_EQ(s.processed, written);
  // Latest-wins drops what the tracker thread had no time for (a few frames,
  // more on a loaded machine): every frame captured is processed or counted as
  // dropped, what is there is in order, and the newest frame before the stall
  // (24) is the last line: the stall leaves the tracker thread time for it.
  EXPECT_EQ(s.captured, 25);
  EXPECT_EQ(s.processed + static_cast<int64_t>(s.dropped) + s.discarded, s.captured);
  EXPECT_GE(written, 2);
  ASSERT_FALSE(recs.empty());
  for (size_t i = 1; i < recs.size(); ++i) EXPECT_LT(recs[i - 1].frame, recs[i].frame);
  EXPECT_EQ(recs.back().frame, 24);
}

// The same through `digiteyes track` itself: synth: is a live source, here
// paced at 0.2 frames/s, so after frame 0 the next frame is 5 s away, longer
// than --stall-timeout 1 -- to the capture thread exactly a camera that stopped
// delivering. The run must end at the timeout (not wait for the frame: with
// --max-frames 2 a missed stall would end normally, exit 0, two lines), exit 2
// with the message naming the source, and leave frame 0's line whole.
TEST(Faults, TrackEndsOnAStalledLiveSource) {
  TempDir dir;
  const fs::path out = dir.path / "stall.jsonl";
  std::string log;
  const auto t0 = std::chrono::steady_clock::now();
  const int st = test::run(test::bin() +
                               " track --source synth:seed-curl --size 160x120 --fps 0.2 --stall-timeout 1"
                               " --pyramid 2 --max-frames 2 --out " + out.string(),
                           &log);
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(st, 2) << log;
  EXPECT_NE(log.find("digiteyes: error: synth:seed-curl (160x120"), std::string::npos) << log;
  EXPECT_NE(log.find("no frame for 1.0 s (device stalled)"), std::string::npos) << log;
  EXPECT_NE(log.find("ended after 1 frames; every frame up to there is in the output"), std::string::npos) << log;
  // Exit 2 with the message and one line already show the stall ended the run
  // (a missed stall exits 0 with two lines); the wall time also bounds it
  // before the next frame (5 s) where start-up is quick. Under the sanitizers
  // start-up and frame 0 alone take seconds: there it only bounds a hang.
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  const double wall_bar_s = 30;
#else
  const double wall_bar_s = 4.5;
#endif
  EXPECT_LT(wall_s, wall_bar_s) << "the stall timeout must end the run before the next frame (5 s)";
  const auto recs = strictLines(out, false);
  ASSERT_EQ(recs.size(), 1u) << log;
  EXPECT_EQ(recs[0].frame, 0);
}

TEST(Faults, TrackStallTimeoutBadValues) {
  for (const char* v : {"0", "-1", "nan", "1e9"}) {
    std::string log;
    EXPECT_EQ(test::run(test::bin() + " track --source synth:seed-curl --stall-timeout " + v, &log), 2) << v << log;
    EXPECT_NE(log.find("--stall-timeout: expected seconds in (0, 3600]"), std::string::npos) << v << log;
  }
}

// `track` hands a folder's frames to the tracker in gray, converted on the
// capture thread (with --overlay-dir it keeps the colour frames the overlay
// draws on): the tracking must be the same to the last digit either way.
TEST(Faults, GrayFramesFromTheCaptureThreadTrackLikeColour) {
  TempDir dir;
  const fs::path gray = dir.path / "gray.jsonl", colour = dir.path / "colour.jsonl";
  std::string log;
  ASSERT_EQ(test::run(track(sequence(), gray.string()), &log), 0) << log;
  ASSERT_EQ(test::run(track(sequence(), colour.string(), "--overlay-dir " + (dir.path / "ov").string()), &log), 0)
      << log;
  EXPECT_EQ(framesOf(dir.path / "ov").size(), static_cast<size_t>(kFrames));
  const auto a = strictLines(gray), b = strictLines(colour);
  ASSERT_EQ(a.size(), static_cast<size_t>(kFrames));
  ASSERT_EQ(b.size(), a.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].state, b[i].state) << "frame " << i;
    EXPECT_EQ(a[i].residual, b[i].residual) << "frame " << i;
    EXPECT_EQ(a[i].iterations, b[i].iterations) << "frame " << i;
    EXPECT_EQ(a[i].lost, b[i].lost) << "frame " << i;
    EXPECT_EQ(a[i].visibility_order, b[i].visibility_order) << "frame " << i;
  }
}
