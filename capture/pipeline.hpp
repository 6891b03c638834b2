// capture/pipeline: the live pipeline: source -> capture thread -> SPSC ring -> tracker thread ->
// (latest-value slot for the view, and a sink such as the JSON-lines writer).
// Headless and live runs share this one path; only the callbacks differ.
//
// Use (e.g. `digiteyes track`):
//
//   auto source = digiteyes::openSource(uri, source_options, extra_schemes);  // throws InputError
//   digiteyes::Pipeline<MyResult> pipeline(std::move(source), config,
//       [&](const digiteyes::Frame& f) { return tracker.track(f); },          // tracker thread
//       [&](const digiteyes::Snapshot<MyResult>& s) { writer.write(...); },  // tracker thread
//       [&] { writer.close(); });                                             // after the tracker ends
//   pipeline.start();                      // throws InputError if the source cannot start
//   // headless: just wait. With a view (main thread):
//   //   while (!pipeline.done() && !window.shouldClose()) draw(pipeline.latest());
//   //   pipeline.stop();
//   digiteyes::PipelineSummary summary = pipeline.wait();  // ordered shutdown, see below
//   std::cerr << summary.text();
//   if (!summary.error.empty()) throw digiteyes::InputError(summary.error);
//
// Threads: the constructor, start, wait and the destructor belong to one
// owning thread (main); stop(), done() and latest() may be called from any
// thread. `process` and `sink` run on the tracker thread, one frame at a time,
// in frame order; `flush` runs on the thread that calls wait().
//
// The Frame given to `process` lives in a ring slot that is recycled after the
// call: copy (clone) whatever must outlive it. Frames the source could not
// decode are passed on too (frame.skipped, reason in frame.note); the
// end-of-stream marker is not.
//
// Shutdown order (the one place it is written, implemented in wait()):
//   1. capture stop   - the capture thread stops reading, stops the device and
//                       publishes the end-of-stream marker (on end of file, a
//                       device error or stall it has done so already);
//   2. drain          - the tracker thread processes what is still in the ring,
//                       up to that marker, and publishes each result (after a
//                       source error a latest-wins ring's frames are skipped
//                       instead: they predate the failure, the run ends now);
//   3. tracker stop   - the tracker thread ends and is joined;
//   4. sinks flush    - `flush` is called once; no sink call comes after it.
// SIGINT/SIGTERM (with handle_signals) and stop() start step 1; a second signal
// kills the process the default way. Sinks that write whole lines per call
// (JsonLinesWriter) thus always leave complete lines.
//
// The detector thread (`track --detect-every N`, core/detect/detector_worker.hpp):
// a fourth thread beside capture, tracker and main. Hand-over: on every N-th
// frame the tracker thread (`process`) submits the frame to it, copied into
// a waiting slot (when they are all taken the oldest waiting frame is
// replaced and counted as skipped; with one slot, latest wins); its results
// carry their frame index. On a blocking ring (files) the tracker thread
// also submits a frame two ahead of the one it is on when the capture thread
// has published it (peekAhead), so that detector and tracker work at once
// (`--no-detector-ahead`: they take turns; the lines are the same, see
// core/session/session_parts.hpp EvidenceFeed). The tracker
// uses the detection of the frame it tracks if it has arrived (waiting at
// most --detector-wait ms: 1000 for files, so that a file gives the same lines
// on every run; for cameras and --realtime as long as the frame periods of a
// --detect-every cycle leave after the tracker's own time on its frames, so
// that its rate does not fall to the detector's), else the newest of the last 4 frames moved through the motion
// model, else none. The
// detector thread is stopped in `flush` (step 4 below), after the tracker
// thread has ended and before the sinks close; a detection in hand is
// finished and dropped.
//
// Helpers of the tracker thread: the one-pass kernel's row bands run on its
// persistent pool (core/onepass.hpp), and a fit of the model from scratch to
// a detection (start, re-acquisition) solves its 16 starts on IkOptions::threads
// short-lived threads, joined before the fit returns (core/ik.hpp). Both touch
// only the call's own data and give the same result on any number of threads.
//
// Latency: per frame, from the capture timestamp (the driver's clock when it
// is CLOCK_MONOTONIC, else arrival in the capture thread) to the moment the
// result is published to the latest-value slot; in every Snapshot and
// summarised in PipelineSummary.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "capture/capture_thread.hpp"
#include "capture/ring.hpp"
#include "capture/source.hpp"
#include "core/bounded_sample.hpp"
#include "core/frame.hpp"

namespace digiteyes {

struct PipelineConfig {
  std::size_t ring_capacity = 0;     // frames that may wait; 0 = 2 for live sources, 4 for files
  std::optional<RingPolicy> policy;  // default: latest-wins for live sources, blocking for files
  CaptureThreadConfig capture;       // poll interval, stall timeout
  bool handle_signals = true;        // SIGINT/SIGTERM start the ordered shutdown
  bool snapshot_image = true;        // snapshots carry their own copy of the frame image (for the view)
  // Called once, on the thread in wait(), as soon as the capture thread has
  // ended with a source error (device vanished, stall): before the tracker
  // thread has finished the frame in hand, so the error can be told at once.
  std::function<void(const std::string&)> on_source_error;
  // Time between a frame's capture and its result (steady-clock ns) not to
  // count in its latency, ms: `live` leaves out the time it held a file or
  // synth: source frozen. Called on the tracker thread; empty = none.
  std::function<double(int64_t from_ns, int64_t to_ns)> latency_excluded_ms;
};

// What the tracker thread publishes for one frame; immutable once published.
template <class Result>
struct Snapshot {
  Frame frame;             // metadata; image is a private copy when snapshot_image, else empty
  Result result;
  double latency_ms = 0;   // capture timestamp -> published
  uint64_t drops = 0;      // frames dropped by the ring so far
  int64_t processed = 0;   // frames processed so far, this one included
};

struct LatencySummary {
  int64_t count = 0;
  double mean_ms = 0, median_ms = 0, p95_ms = 0, max_ms = 0;
};

struct PipelineSummary {
  std::string source;        // the source's description
  std::string policy;        // "latest-wins" or "blocking", with the capacity
  int64_t captured = 0;      // frames the capture thread published
  int64_t processed = 0;     // frames the tracker thread processed
  int64_t skipped = 0;       // captured frames the source could not decode
  uint64_t dropped = 0;      // frames the ring dropped (latest-wins)
  int64_t discarded = 0;     // latest-wins: frames still waiting when the source failed, not processed
  double read_ms = 0;        // capture thread: CPU time in the source's read() (file decoding), all frames
  LatencySummary latency;
  double wall_s = 0;         // start() to the end of wait()
  bool interrupted = false;  // ended by SIGINT/SIGTERM or stop()
  int signal = 0;            // the signal number, if any
  std::string error;         // the source failed (device vanished, stall); "" otherwise
  std::string text() const;  // a few human-readable lines, newline-terminated
};

// The non-template part: threads, ring, signals, statistics (pipeline.cpp).
class PipelineBase {
 public:
  PipelineBase(const PipelineBase&) = delete;
  PipelineBase& operator=(const PipelineBase&) = delete;

  void start();
  PipelineSummary wait();
  void stop();
  // The pipeline has ended, or a stop (or signal) was asked for: call wait().
  bool done() const;
  // The tracker thread ended with an error (wait() rethrows it). Any thread.
  bool failed() const { return failed_.load(std::memory_order_acquire); }
  // Tracker thread, inside `process` only: the frame `ahead` places after the
  // one being processed (0 = the next), if the capture thread has published
  // it already; nullptr when it has not, at the end of the stream, and always
  // on a latest-wins ring (live sources: frames there may be dropped). The
  // frame is the ring's, valid until `process` returns: copy what is kept.
  // Lets the detector thread start on a coming frame while the tracker is on
  // this one (core/session/session_parts.hpp EvidenceFeed).
  const Frame* peekAhead(std::size_t ahead);

 protected:
  using Step = std::function<void(const CapturedFrame&)>;
  PipelineBase(std::unique_ptr<FrameSource> source, PipelineConfig config, Step step, std::function<void()> flush);
  ~PipelineBase();
  // For the step: the ring's drop count and the latency bookkeeping.
  uint64_t ringDrops() const { return ring_->drops(); }
  int64_t processedSoFar() const { return processed_; }
  double recordLatency(const CapturedFrame& cf);  // measures now - capture time; tracker thread
  const PipelineConfig& config() const { return config_; }

 private:
  void trackerLoop();

  PipelineConfig config_;
  Step step_;
  std::function<void()> flush_;
  std::string description_;
  std::unique_ptr<FrameRing> ring_;
  std::unique_ptr<CaptureThread> capture_;
  std::thread tracker_;
  bool started_ = false;
  bool waited_ = false;
  bool signals_installed_ = false;
  std::chrono::steady_clock::time_point t_start_;

  std::atomic<bool> stop_requested_{false};
  std::atomic<bool> tracker_done_{false};
  std::atomic<bool> failed_{false};
  std::mutex done_mutex_;
  std::condition_variable done_cv_;

  // Tracker-thread data, read by wait() after the join.
  int64_t processed_ = 0;
  int64_t discarded_ = 0;
  BoundedSample latencies_ms_;  // bounded: memory stays flat on endless runs
  std::exception_ptr failure_;
};

template <class Result>
class Pipeline : public PipelineBase {
 public:
  using Process = std::function<Result(const Frame&)>;
  using Sink = std::function<void(const Snapshot<Result>&)>;

  Pipeline(std::unique_ptr<FrameSource> source, PipelineConfig config, Process process, Sink sink = {},
           std::function<void()> flush = {})
      : PipelineBase(std::move(source), std::move(config), [this](const CapturedFrame& cf) { step(cf); },
                     std::move(flush)),
        process_(std::move(process)),
        sink_(std::move(sink)) {}
  ~Pipeline() {
    // Shut down before process_/sink_ go; errors are lost here, call wait() to see them.
    try {
      stop();
      wait();
    } catch (...) {
    }
  }

  // The newest published snapshot (nullptr before the first). Any thread.
  std::shared_ptr<const Snapshot<Result>> latest() const {
    std::lock_guard<std::mutex> lock(latest_mutex_);
    return latest_;
  }

 private:
  void step(const CapturedFrame& cf) {
    auto snap = std::make_shared<Snapshot<Result>>();
    snap->result = process_(cf.frame);
    const Frame& f = cf.frame;
    snap->frame.t_ns = f.t_ns;
    snap->frame.index = f.index;
    snap->frame.sequence = f.sequence;
    snap->frame.skipped = f.skipped;
    snap->frame.note = f.note;
    if (config().snapshot_image) f.image.copyTo(snap->frame.image);
    snap->drops = ringDrops();
    snap->processed = processedSoFar() + 1;
    snap->latency_ms = recordLatency(cf);
    {
      std::lock_guard<std::mutex> lock(latest_mutex_);
      latest_ = snap;
    }
    if (sink_) sink_(*snap);
  }

  Process process_;
  Sink sink_;
  mutable std::mutex latest_mutex_;
  std::shared_ptr<const Snapshot<Result>> latest_;  // guarded by latest_mutex_
};

}  // namespace digiteyes
