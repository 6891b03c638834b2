// The capture thread: owns one FrameSource and is the ring's only producer.
// Threads: start/stop are called from the owning thread (app's pipeline);
// finished/error/stats are safe from any thread (the pipeline's tracker thread
// asks too); the loop runs on the thread this object starts.
//
// The loop reads into the ring's producer slot in place (no copy, no
// allocation once buffers have their size), stamps the arrival time and
// publishes. It ends on end of stream, on a source error (device vanished), on
// a stall (a live source gave no frame for `stall_timeout_s`) or on stop(), and
// always by publishing one explicit end-of-stream frame (Frame::end_of_stream,
// with the error message, if any, in Frame::note), so the consumer needs no
// other signal to know the stream is over.
#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "capture/ring.hpp"
#include "capture/source.hpp"
#include "core/frame.hpp"

namespace digiteyes {

// One ring slot: the frame plus steady-clock times for latency.
struct CapturedFrame {
  Frame frame;
  int64_t arrival_ns = 0;  // steady clock when the source handed the frame over
  int64_t capture_ns = 0;  // the driver's timestamp when it is on the steady clock, else arrival_ns
};
using FrameRing = SpscRing<CapturedFrame>;

struct CaptureThreadConfig {
  std::chrono::milliseconds poll{100};  // longest wait inside the source; bounds stop() latency
  double stall_timeout_s = 5;           // live: no frame for this long ends the stream with an error
};

struct CaptureStats {
  int64_t frames = 0;   // published frames (not counting the end marker)
  int64_t skipped = 0;  // of which the source could not decode
  uint64_t drops = 0;   // dropped by the ring (latest-wins)
  double read_ms = 0;   // CPU time inside the source's read() for the published frames (decoding files), in all
};

class CaptureThread {
 public:
  CaptureThread(std::unique_ptr<FrameSource> source, FrameRing& ring, CaptureThreadConfig config);
  ~CaptureThread();
  CaptureThread(const CaptureThread&) = delete;
  CaptureThread& operator=(const CaptureThread&) = delete;

  // Starts the source (throws InputError on failure) and then the thread.
  void start();
  // Asks the loop to end, waits for it to publish the end marker, joins.
  // Safe to call more than once, and after the thread ended by itself. With
  // a blocking ring the marker waits for room: a consumer that has stopped
  // consuming must cancel() the ring first.
  void stop();
  // The loop has published its end marker.
  bool finished() const { return finished_.load(std::memory_order_acquire); }
  // Why the stream ended early ("" for end of stream or stop()); valid once finished().
  std::string error() const;
  CaptureStats stats() const;
  const FrameSource& source() const { return *source_; }

 private:
  void run();
  void publishEnd();

  std::unique_ptr<FrameSource> source_;
  FrameRing& ring_;
  CaptureThreadConfig config_;
  std::thread thread_;
  std::atomic<bool> stop_requested_{false};
  std::atomic<bool> finished_{false};
  std::atomic<int64_t> frames_{0};
  std::atomic<int64_t> skipped_{0};
  std::atomic<int64_t> read_ns_{0};
  mutable std::mutex error_mutex_;
  std::string error_;  // guarded by error_mutex_
};

}  // namespace digiteyes
