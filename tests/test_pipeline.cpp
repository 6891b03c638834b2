// The pipeline (capture/pipeline.hpp): every file frame processed in order with
// latency measured, the latest-value slot, the shutdown order (flush after the
// last sink call), SIGINT stopping a live run with complete output lines, a
// failing processing callback, a source error surfacing in the summary, and
// the bounded latency sample that keeps memory flat on endless runs.
#include <atomic>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "capture/pipeline.hpp"
#include "app/source_schemes.hpp"
#include "core/error.hpp"
#include "core/record.hpp"

namespace digiteyes::app {
namespace {

namespace fs = std::filesystem;

struct TempDir {
  fs::path path;
  TempDir() {
    char tmpl[] = "/tmp/digiteyes_pipeline_XXXXXX";
    path = ::mkdtemp(tmpl);
  }
  ~TempDir() { fs::remove_all(path); }
};

void writeFolder(const fs::path& dir, int n) {
  for (int i = 0; i < n; ++i)
    cv::imwrite((dir / ("frame_" + std::to_string(i) + ".png")).string(),
                cv::Mat(24, 32, CV_8UC3, cv::Scalar::all(static_cast<double>(i))));
}

TEST(Pipeline, FolderEveryFrameInOrderThenFlush) {
  TempDir dir;
  writeFolder(dir.path, 40);
  std::vector<int64_t> seen;
  std::vector<double> latencies;
  int flushes = 0;
  bool sink_after_flush = false;
  PipelineConfig pc;
  pc.handle_signals = false;
  Pipeline<int> p(
      openSource(dir.path.string(), {}), pc,
      [](const Frame& f) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));  // slower than decoding: back-pressure
        return static_cast<int>(f.image.at<cv::Vec3b>(0, 0)[0]);
      },
      [&](const Snapshot<int>& s) {
        if (flushes) sink_after_flush = true;
        EXPECT_EQ(s.result, s.frame.index) << "the result belongs to its frame";
        EXPECT_EQ(s.frame.image.size(), cv::Size(32, 24)) << "the snapshot carries its own image";
        EXPECT_EQ(s.processed, static_cast<int64_t>(seen.size()) + 1);
        seen.push_back(s.frame.index);
        latencies.push_back(s.latency_ms);
      },
      [&] { ++flushes; });
  EXPECT_EQ(p.latest(), nullptr);
  p.start();
  PipelineSummary s = p.wait();
  ASSERT_EQ(seen.size(), 40u);
  for (int i = 0; i < 40; ++i) EXPECT_EQ(seen[i], i);
  EXPECT_EQ(flushes, 1);
  EXPECT_FALSE(sink_after_flush);
  EXPECT_EQ(s.processed, 40);
  EXPECT_EQ(s.captured, 40);
  EXPECT_EQ(s.dropped, 0u);
  EXPECT_FALSE(s.interrupted);
  EXPECT_EQ(s.error, "");
  EXPECT_EQ(s.policy, "blocking, capacity 4");
  EXPECT_EQ(s.latency.count, 40);
  for (double l : latencies) EXPECT_GE(l, 0.0);
  EXPECT_GE(s.latency.max_ms, s.latency.p95_ms);
  EXPECT_GE(s.latency.p95_ms, s.latency.median_ms);
  ASSERT_NE(p.latest(), nullptr);
  EXPECT_EQ(p.latest()->frame.index, 39);
  EXPECT_NE(s.text().find("40 processed"), std::string::npos) << s.text();
}

// peekAhead inside `process` (the detector thread's look-ahead): on a file's
// blocking ring the coming frames, whole and in order, while the capture
// thread writes the ones after them (run under TSan too); never the
// end-of-stream marker; nothing on a latest-wins ring.
TEST(Pipeline, PeekAheadSeesTheComingFramesOfAFile) {
  TempDir dir;
  writeFolder(dir.path, 40);
  for (const RingPolicy policy : {RingPolicy::kBlocking, RingPolicy::kLatestWins}) {
    PipelineConfig pc;
    pc.handle_signals = false;
    pc.policy = policy;
    Pipeline<int>* self = nullptr;
    int peeked = 0, bad = 0;
    int64_t last_index = -1;
    Pipeline<int> p(openSource(dir.path.string(), {}), pc, [&](const Frame& f) {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));  // slower than decoding: the ring fills
      for (std::size_t k = 0; k < 3; ++k) {
        const Frame* n = self->peekAhead(k);
        if (!n) break;
        ++peeked;
        const int64_t want = f.index + 1 + static_cast<int64_t>(k);
        if (n->index != want || n->end_of_stream || n->image.at<cv::Vec3b>(0, 0)[0] != want) ++bad;
        last_index = std::max(last_index, n->index);
      }
      return 0;
    });
    self = &p;
    p.start();
    const PipelineSummary s = p.wait();
    EXPECT_EQ(bad, 0);
    if (policy == RingPolicy::kBlocking) {
      EXPECT_EQ(s.processed, 40);
      EXPECT_GT(peeked, 0) << "the capture thread decodes ahead of a 2 ms step";
      EXPECT_LE(last_index, 39) << "nothing past the last frame";
    } else {
      EXPECT_GE(s.processed, 1);
      EXPECT_EQ(peeked, 0) << "latest wins: no look into a ring whose frames may be dropped";
    }
  }
}

std::unique_ptr<FrameSource> endlessLive(double rate_hz) {
  return std::make_unique<FunctionSource>(
      "endless",
      [](Frame& f, int64_t i) {
        f.image.create(8, 8, CV_8UC3);
        f.image.setTo(cv::Scalar::all(static_cast<double>(i % 250)));
        return true;
      },
      rate_hz);
}

// SIGINT during a live run: the ordered shutdown runs, the JSON-lines output
// holds only complete lines, frames in order, and flush comes last.
TEST(Pipeline, SigintStopsLiveRunWithCompleteLines) {
  TempDir dir;
  const std::string out = (dir.path / "run.jsonl").string();
  JsonLinesWriter writer(out);
  std::atomic<int64_t> written{0};
  PipelineConfig pc;  // handle_signals = true
  Pipeline<FrameRecord> p(
      endlessLive(200), pc,
      [](const Frame& f) {
        FrameRecord r;
        r.frame = f.index;
        r.t = static_cast<double>(f.t_ns) * 1e-9;
        std::this_thread::sleep_for(std::chrono::milliseconds(8));  // 125 fps tracker: live drops
        return r;
      },
      [&](const Snapshot<FrameRecord>& s) {
        FrameRecord r = s.result;
        r.extra["latency_ms"] = s.latency_ms;
        writer.write(r);
        ++written;
      },
      [&] { writer.close(); });
  p.start();
  std::thread killer([] {
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    std::raise(SIGINT);
  });
  PipelineSummary s = p.wait();
  killer.join();
  EXPECT_TRUE(s.interrupted);
  EXPECT_EQ(s.signal, SIGINT);
  EXPECT_EQ(s.policy, "latest-wins, capacity 2");
  EXPECT_GT(s.dropped, 0u) << "the tracker is slower than the camera";
  EXPECT_EQ(s.processed, written.load());
  auto recs = readJsonLines(out);  // throws on a truncated line
  ASSERT_EQ(static_cast<int64_t>(recs.size()), written.load());
  EXPECT_GT(recs.size(), 10u);
  for (size_t i = 1; i < recs.size(); ++i) EXPECT_GT(recs[i].frame, recs[i - 1].frame);
  // Every line carries the frame's latency (the reader does not keep extras: read the text).
  std::ifstream in(out);
  std::string line;
  int with_latency = 0;
  while (std::getline(in, line)) {
    auto at = line.find("\"latency_ms\":");
    ASSERT_NE(at, std::string::npos) << line;
    double ms = std::stod(line.substr(at + 13));
    EXPECT_GE(ms, 0.0);
    EXPECT_LT(ms, 1000.0);
    ++with_latency;
  }
  EXPECT_EQ(with_latency, written.load());
  // The handler is restored after the run: SIGINT would kill again by default.
  struct sigaction now {};
  sigaction(SIGINT, nullptr, &now);
  EXPECT_EQ(now.sa_handler, SIG_DFL);
}

TEST(Pipeline, StopFromAnotherThread) {
  PipelineConfig pc;
  pc.handle_signals = false;
  Pipeline<int> p(endlessLive(100), pc, [](const Frame&) { return 0; });
  p.start();
  EXPECT_FALSE(p.done());
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  std::thread t([&] { p.stop(); });
  t.join();
  EXPECT_TRUE(p.done());
  auto t0 = std::chrono::steady_clock::now();
  PipelineSummary s = p.wait();
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(500)) << "shutdown is prompt";
  EXPECT_TRUE(s.interrupted);
  EXPECT_GT(s.processed, 3);
}

TEST(Pipeline, ProcessingFailureIsRethrownAfterShutdown) {
  TempDir dir;
  writeFolder(dir.path, 50);
  int flushed = 0, sunk = 0;
  PipelineConfig pc;
  pc.handle_signals = false;
  Pipeline<int> p(
      openSource(dir.path.string(), {}), pc,
      [](const Frame& f) {
        if (f.index == 7) throw InputError("frame 7: tracker exploded");
        return 1;
      },
      [&](const Snapshot<int>&) { ++sunk; }, [&] { ++flushed; });
  p.start();
  try {
    p.wait();
    ADD_FAILURE() << "no exception";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("tracker exploded"), std::string::npos);
  }
  EXPECT_EQ(sunk, 7);
  EXPECT_EQ(flushed, 1) << "what was written before the failure is flushed";
}

// A source error mid-stream (here: a function source that fails) ends the run
// with the message in the summary, output valid up to there.
class FailingSource final : public FrameSource {
 public:
  void open() override {}
  ReadStatus read(Frame& f, std::chrono::milliseconds) override {
    if (n_ == 5) {
      error_ = "v4l2:/dev/video3: device vanished (No such device) after 5 frames";
      return ReadStatus::kError;
    }
    f.image.create(4, 4, CV_8UC3);
    f.index = n_++;
    return ReadStatus::kFrame;
  }
  bool isLive() const override { return true; }
  std::string description() const override { return "failing"; }

 private:
  int n_ = 0;
};

TEST(Pipeline, SourceErrorInSummary) {
  PipelineConfig pc;
  pc.handle_signals = false;
  pc.policy = RingPolicy::kBlocking;  // keep all five frames
  int sunk = 0;
  Pipeline<int> p(std::make_unique<FailingSource>(), pc, [](const Frame&) { return 0; },
                  [&](const Snapshot<int>&) { ++sunk; });
  p.start();
  PipelineSummary s = p.wait();
  EXPECT_EQ(sunk, 5);
  EXPECT_FALSE(s.interrupted);
  EXPECT_NE(s.error.find("/dev/video3: device vanished"), std::string::npos) << s.error;
  EXPECT_NE(s.text().find("error: v4l2:/dev/video3"), std::string::npos);
}

// A camera that fails while the tracker is busy with a slow frame (a device
// unplugged under load): the error is told at once (on_source_error, before the
// frame in hand is done), and the frames still in the latest-wins ring are
// skipped, so the run ends about one tracker frame after the failure instead of
// `capacity` more.
class FailsFastSource final : public FrameSource {
 public:
  std::atomic<int64_t> failed_at_ns{0};
  void open() override {}
  ReadStatus read(Frame& f, std::chrono::milliseconds) override {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (n_ == 6) {
      error_ = "v4l2:/dev/video7: device vanished (No such device) after 6 frames";
      failed_at_ns.store(steadyNowNs());
      return ReadStatus::kError;
    }
    f.image.create(4, 4, CV_8UC3);
    f.index = n_++;
    f.t_ns = steadyNowNs();
    return ReadStatus::kFrame;
  }
  bool isLive() const override { return true; }
  bool monotonicTimestamps() const override { return true; }
  std::string description() const override { return "v4l2:/dev/video7"; }

 private:
  int n_ = 0;
};

TEST(Pipeline, LiveSourceErrorToldAtOnceAndQueuedFramesSkipped) {
  constexpr auto kTrackerFrame = std::chrono::milliseconds(600);
  auto src = std::make_unique<FailsFastSource>();
  FailsFastSource* source = src.get();
  PipelineConfig pc;
  pc.handle_signals = false;
  std::atomic<bool> busy{false};
  std::atomic<int64_t> told_at_ns{0};
  std::atomic<bool> told_while_busy{false};
  std::string told;
  pc.on_source_error = [&](const std::string& e) {
    told = e;
    told_at_ns.store(steadyNowNs());
    told_while_busy.store(busy.load());
  };
  int sunk = 0;
  Pipeline<int> p(
      std::move(src), pc,
      [&](const Frame&) {
        busy.store(true);
        std::this_thread::sleep_for(kTrackerFrame);
        busy.store(false);
        return 0;
      },
      [&](const Snapshot<int>&) { ++sunk; });
  p.start();
  PipelineSummary s = p.wait();
  const int64_t ended_ns = steadyNowNs();
  EXPECT_NE(told.find("v4l2:/dev/video7: device vanished"), std::string::npos) << told;
  ASSERT_GT(source->failed_at_ns.load(), 0);
  const double told_ms = static_cast<double>(told_at_ns.load() - source->failed_at_ns.load()) * 1e-6;
  const double end_ms = static_cast<double>(ended_ns - source->failed_at_ns.load()) * 1e-6;
  EXPECT_LT(told_ms, 300) << "the error waited for the tracker";
  EXPECT_TRUE(told_while_busy.load()) << "told only after the frame in hand was done";
  // Frame 0 takes 600 ms; frames 1-5 and the end marker arrive meanwhile, and
  // the ring (latest-wins, capacity 2) keeps frame 5 and the marker. Tracking
  // frame 5 would end the run ~1.1 s after the failure instead of ~0.5 s.
  EXPECT_LT(end_ms, static_cast<double>(kTrackerFrame.count()) + 300) << s.text();
  EXPECT_EQ(s.processed, 1) << s.text();
  EXPECT_EQ(sunk, 1);
  EXPECT_GE(s.discarded, 1) << s.text();
  EXPECT_EQ(s.processed + s.discarded + static_cast<int64_t>(s.dropped), s.captured) << s.text();
  EXPECT_NE(s.text().find("skipped after the source failed"), std::string::npos) << s.text();
  EXPECT_NE(s.error.find("/dev/video7"), std::string::npos);
}

// synth:<scenario> is a live source at the scenario's rate that ends after its
// last frame; frames are the renderer's, in order (latest-wins may drop some).
TEST(Pipeline, SynthSourceIsLiveAndEnds) {
  const std::string data = DIGITEYES_DATA_DIR;
  SourceOptions so;
  so.width = 160;
  so.height = 120;
  so.fps = 200;  // faster than the scenario's own rate: keeps the test short
  auto seq = synthSequenceFor("synth:seed-curl", so, data);
  ASSERT_NE(seq, nullptr);
  EXPECT_EQ(synthSequenceFor("/some/folder", so, data), nullptr);
  auto src = openAppSource("synth:seed-curl", so, data);
  EXPECT_TRUE(src->isLive());
  EXPECT_EQ(src->width(), 160);
  EXPECT_NE(src->description().find("synth:seed-curl"), std::string::npos);
  PipelineConfig pc;
  pc.handle_signals = false;
  std::vector<int64_t> seen;
  cv::Mat first;
  Pipeline<int> p(
      std::move(src), pc, [](const Frame&) { return 0; },
      [&](const Snapshot<int>& s) {
        if (seen.empty()) s.frame.image.copyTo(first);
        seen.push_back(s.frame.index);
      });
  p.start();
  PipelineSummary sum = p.wait();
  EXPECT_FALSE(sum.interrupted);
  EXPECT_EQ(sum.error, "");
  EXPECT_EQ(sum.captured, seq->numFrames());
  EXPECT_EQ(sum.processed + static_cast<int64_t>(sum.dropped), sum.captured);
  ASSERT_FALSE(seen.empty());
  for (size_t i = 1; i < seen.size(); ++i) EXPECT_GT(seen[i], seen[i - 1]);
  // The frames are the renderer's.
  cv::Mat want = seq->render(static_cast<int>(seen[0])).image;
  ASSERT_EQ(first.size(), want.size());
  EXPECT_EQ(cv::norm(first, want, cv::NORM_INF), 0);
  std::string m;
  try {
    openAppSource("synth:no-such-scenario", so, data);
  } catch (const InputError& e) {
    m = e.what();
  }
  EXPECT_NE(m.find("no-such-scenario"), std::string::npos) << m;
}

// The summary statistics of endless runs (the soak's 10^6 frames) live in
// fixed memory: exact up to kSize values, then a uniform sample of them all
// (not the first kSize: the second half of the run below must show up).
TEST(BoundedSample, ExactThenUniformInFixedMemory) {
  BoundedSample small;
  for (int i = 1; i <= 1000; ++i) small.add(i);
  EXPECT_EQ(small.count(), 1000);
  EXPECT_DOUBLE_EQ(small.mean(), 500.5);
  EXPECT_DOUBLE_EQ(small.max(), 1000);
  EXPECT_DOUBLE_EQ(small.quantile(0.5), 501);
  EXPECT_DOUBLE_EQ(small.quantile(0.95), 951);
  EXPECT_DOUBLE_EQ(BoundedSample().quantile(0.5), 0);

  BoundedSample big;
  const int64_t n = 10 * static_cast<int64_t>(BoundedSample::kSize);
  const size_t cap = big.capacity();
  for (int64_t i = 0; i < n; ++i) big.add(i < n / 2 ? 0.0 : 1000.0);
  EXPECT_EQ(big.count(), n);
  EXPECT_EQ(big.stored(), BoundedSample::kSize);
  EXPECT_EQ(big.capacity(), cap) << "no growth after kSize values";
  EXPECT_DOUBLE_EQ(big.mean(), 500);
  EXPECT_DOUBLE_EQ(big.max(), 1000);
  EXPECT_EQ(big.quantile(0.45), 0);
  EXPECT_EQ(big.quantile(0.55), 1000) << "the later half of the run is in the sample";

  BoundedSample ramp;
  for (int64_t i = 0; i < n; ++i) ramp.add(static_cast<double>(i % 1000));
  EXPECT_NEAR(ramp.quantile(0.5), 500, 15);
  EXPECT_NEAR(ramp.quantile(0.95), 950, 15);
}

}  // namespace
}  // namespace digiteyes::app
