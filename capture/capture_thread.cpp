// The capture loop; see capture_thread.hpp.
#include "capture/capture_thread.hpp"

#include <pthread.h>
#include <time.h>

#include <cmath>
#include <cstdio>

namespace digiteyes {
namespace {

// CPU time of the calling thread, ns (what a read costs, whatever else runs).
int64_t threadCpuNs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

}  // namespace

CaptureThread::CaptureThread(std::unique_ptr<FrameSource> source, FrameRing& ring, CaptureThreadConfig config)
    : source_(std::move(source)), ring_(ring), config_(config) {}

CaptureThread::~CaptureThread() { stop(); }

void CaptureThread::start() {
  source_->start();
  thread_ = std::thread([this] { run(); });
}

void CaptureThread::stop() {
  stop_requested_.store(true, std::memory_order_release);
  if (thread_.joinable()) thread_.join();
}

std::string CaptureThread::error() const {
  std::lock_guard<std::mutex> lock(error_mutex_);
  return error_;
}

CaptureStats CaptureThread::stats() const {
  return {frames_.load(std::memory_order_relaxed), skipped_.load(std::memory_order_relaxed), ring_.drops(),
          static_cast<double>(read_ns_.load(std::memory_order_relaxed)) * 1e-6};
}

void CaptureThread::run() {
  pthread_setname_np(pthread_self(), "de-capture");  // for top -H, perf, gdb
  std::string error;
  const bool live = source_->isLive();
  const bool monotonic_ok = source_->monotonicTimestamps();
  const auto stall = std::chrono::nanoseconds(static_cast<int64_t>(config_.stall_timeout_s * 1e9));
  auto last_frame = std::chrono::steady_clock::now();
  while (!stop_requested_.load(std::memory_order_acquire)) {
    CapturedFrame& slot = ring_.beginWrite();
    const int64_t read_start = threadCpuNs();
    const ReadStatus status = source_->read(slot.frame, config_.poll);
    if (status == ReadStatus::kFrame) {
      const int64_t now = steadyNowNs();
      read_ns_.fetch_add(threadCpuNs() - read_start, std::memory_order_relaxed);
      slot.arrival_ns = now;
      // Trust the driver's clock only when it says it is monotonic and agrees
      // with ours to within seconds (some drivers stamp from other clocks).
      const bool use_driver = monotonic_ok && std::llabs(now - slot.frame.t_ns) < 10'000'000'000LL;
      slot.capture_ns = use_driver ? std::min(slot.frame.t_ns, now) : now;
      last_frame = std::chrono::steady_clock::now();
      frames_.fetch_add(1, std::memory_order_relaxed);
      if (slot.frame.skipped) skipped_.fetch_add(1, std::memory_order_relaxed);
      // Live: never waits. Files: waits for room, but still notices stop().
      while (!ring_.commit(config_.poll)) {
        if (stop_requested_.load(std::memory_order_acquire) || ring_.cancelled()) break;
      }
      continue;
    }
    if (status == ReadStatus::kTimeout) {
      if (live && std::chrono::steady_clock::now() - last_frame > stall) {
        char secs[32];
        std::snprintf(secs, sizeof secs, "%.1f", config_.stall_timeout_s);
        error = source_->description() + ": no frame for " + secs + " s (device stalled)";
        break;
      }
      continue;
    }
    if (status == ReadStatus::kError) error = source_->error();
    break;  // kEnd or kError
  }
  source_->stop();
  {
    std::lock_guard<std::mutex> lock(error_mutex_);
    error_ = error;
  }
  publishEnd();
  finished_.store(true, std::memory_order_release);
}

void CaptureThread::publishEnd() {
  CapturedFrame& slot = ring_.beginWrite();
  slot.frame.end_of_stream = true;
  slot.frame.skipped = false;
  slot.frame.note = error();
  slot.arrival_ns = slot.capture_ns = steadyNowNs();
  // The consumer drains until it sees this marker, so waiting for room is
  // safe while it runs; a cancelled ring means it is gone.
  while (!ring_.commit(config_.poll))
    if (ring_.cancelled()) break;
}

}  // namespace digiteyes
