// The pipeline's threads, signal handling and shutdown order; see pipeline.hpp.
#include "capture/pipeline.hpp"

#include <pthread.h>

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <sstream>

namespace digiteyes {
namespace {

// The one process-wide flag a signal handler may touch. SA_RESETHAND makes a
// second SIGINT/SIGTERM take the default action (kill), an escape hatch if the
// ordered shutdown were ever stuck.
std::atomic<int> g_signal{0};
static_assert(std::atomic<int>::is_always_lock_free, "signal flag must be lock-free");

extern "C" void onStopSignal(int sig) { g_signal.store(sig, std::memory_order_relaxed); }

struct SavedHandlers {
  struct sigaction int_action {};
  struct sigaction term_action {};
};
SavedHandlers g_saved;  // restored by the pipeline that installed them

void installSignalHandlers() {
  g_signal.store(0);
  struct sigaction sa {};
  sa.sa_handler = onStopSignal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESTART | SA_RESETHAND;  // writes in progress complete; second signal kills
  sigaction(SIGINT, &sa, &g_saved.int_action);
  sigaction(SIGTERM, &sa, &g_saved.term_action);
}
void restoreSignalHandlers() {
  sigaction(SIGINT, &g_saved.int_action, nullptr);
  sigaction(SIGTERM, &g_saved.term_action, nullptr);
}

}  // namespace

PipelineBase::PipelineBase(std::unique_ptr<FrameSource> source, PipelineConfig config, Step step,
                           std::function<void()> flush)
    : config_(std::move(config)), step_(std::move(step)), flush_(std::move(flush)) {
  const bool live = source->isLive();
  const RingPolicy policy = config_.policy.value_or(live ? RingPolicy::kLatestWins : RingPolicy::kBlocking);
  const std::size_t capacity = config_.ring_capacity ? config_.ring_capacity : (live ? 2 : 4);
  const int w = source->width(), h = source->height();
  // Preallocate every slot's image at the negotiated size: no allocation per frame.
  ring_ = std::make_unique<FrameRing>(capacity, policy, [w, h](CapturedFrame& s) {
    if (w > 0 && h > 0) s.frame.image.create(h, w, CV_8UC3);
  });
  description_ = source->description();
  capture_ = std::make_unique<CaptureThread>(std::move(source), *ring_, config_.capture);
}

PipelineBase::~PipelineBase() {
  // Normally wait() has joined everything; this covers exceptions in between.
  if (capture_) capture_->stop();
  if (tracker_.joinable()) {
    ring_->cancel();
    tracker_.join();
  }
  if (signals_installed_) restoreSignalHandlers();
}

void PipelineBase::start() {
  if (started_) return;
  if (config_.handle_signals) {
    installSignalHandlers();
    signals_installed_ = true;
  }
  t_start_ = std::chrono::steady_clock::now();
  capture_->start();  // throws InputError when the device cannot stream
  started_ = true;
  tracker_ = std::thread([this] { trackerLoop(); });
}

void PipelineBase::stop() {
  stop_requested_.store(true, std::memory_order_release);
  { std::lock_guard<std::mutex> lock(done_mutex_); }
  done_cv_.notify_all();
}

bool PipelineBase::done() const {
  return tracker_done_.load(std::memory_order_acquire) || stop_requested_.load(std::memory_order_acquire) ||
         (signals_installed_ && g_signal.load(std::memory_order_relaxed) != 0);
}

double PipelineBase::recordLatency(const CapturedFrame& cf) {
  const int64_t now = steadyNowNs();
  double ms = static_cast<double>(now - cf.capture_ns) * 1e-6;
  if (config_.latency_excluded_ms) ms = std::max(0.0, ms - config_.latency_excluded_ms(cf.capture_ns, now));
  latencies_ms_.add(ms);
  return ms;
}

void PipelineBase::trackerLoop() {
  pthread_setname_np(pthread_self(), "de-tracker");  // for top -H, perf, gdb
  for (;;) {
    CapturedFrame* cf = ring_->waitFront(std::chrono::milliseconds(100));
    if (!cf) {
      if (ring_->cancelled()) break;
      continue;  // the capture thread always ends with a marker, so keep waiting
    }
    if (cf->frame.end_of_stream) {
      ring_->pop();
      break;
    }
    if (ring_->policy() == RingPolicy::kLatestWins && capture_->finished() && !capture_->error().empty()) {
      // The device failed: the frames still waiting predate the failure, and
      // latest-wins frames may be dropped. Skipping them ends the run now
      // instead of up to `capacity` tracker frames later (seconds on a slow
      // machine). A blocking ring keeps its promise: every frame processed.
      ++discarded_;
      ring_->pop();
      continue;
    }
    try {
      step_(*cf);
    } catch (...) {
      // A failing tracker or sink ends the run: release a producer waiting for
      // room (blocking policy) and let wait() rethrow after the ordered shutdown.
      failure_ = std::current_exception();
      failed_.store(true, std::memory_order_release);
      ring_->pop();
      ring_->cancel();
      break;
    }
    ++processed_;
    ring_->pop();
  }
  tracker_done_.store(true, std::memory_order_release);
  { std::lock_guard<std::mutex> lock(done_mutex_); }
  done_cv_.notify_all();
}

const Frame* PipelineBase::peekAhead(std::size_t ahead) {
  const CapturedFrame* cf = ring_->peek(ahead);
  return cf && !cf->frame.end_of_stream ? &cf->frame : nullptr;
}

PipelineSummary PipelineBase::wait() {
  PipelineSummary s;
  s.source = description_;
  s.policy = std::string(ringPolicyName(ring_->policy())) + ", capacity " + std::to_string(ring_->capacity());
  if (!started_ || waited_) return s;
  waited_ = true;
  // Until the stream ends by itself, stop() is called, or a signal arrives
  // (polled: a signal handler cannot notify a condition variable).
  {
    bool told = false;
    std::unique_lock<std::mutex> lock(done_mutex_);
    while (!done()) {
      done_cv_.wait_for(lock, std::chrono::milliseconds(20));
      if (!told && config_.on_source_error && capture_->finished()) {
        told = true;
        const std::string e = capture_->error();
        if (!e.empty()) {
          lock.unlock();
          config_.on_source_error(e);
          lock.lock();
        }
      }
    }
  }
  s.signal = signals_installed_ ? g_signal.load() : 0;
  s.interrupted = !tracker_done_.load(std::memory_order_acquire) || s.signal != 0;

  // ---- The shutdown order (pipeline.hpp explains it) ----
  // 1. capture stop: the capture thread ends and publishes the end marker.
  capture_->stop();
  // 2. drain and 3. tracker stop: the tracker thread runs up to the marker.
  tracker_.join();
  // 4. sinks flush (after a failure too: keep what was written before it).
  struct Restore {
    PipelineBase* p;
    ~Restore() {
      if (p->signals_installed_) restoreSignalHandlers();
      p->signals_installed_ = false;
    }
  } restore{this};
  if (flush_) {
    if (failure_) {
      try {
        flush_();
      } catch (...) {
      }
    } else {
      flush_();
    }
  }
  s.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start_).count();
  const CaptureStats cs = capture_->stats();
  s.captured = cs.frames;
  s.skipped = cs.skipped;
  s.dropped = cs.drops;
  s.read_ms = cs.read_ms;
  s.processed = processed_;
  s.discarded = discarded_;
  s.error = capture_->error();
  if (latencies_ms_.count() > 0) {
    s.latency.count = latencies_ms_.count();
    s.latency.mean_ms = latencies_ms_.mean();
    s.latency.median_ms = latencies_ms_.quantile(0.5);
    s.latency.p95_ms = latencies_ms_.quantile(0.95);
    s.latency.max_ms = latencies_ms_.max();
  }
  if (failure_) std::rethrow_exception(failure_);
  return s;
}

std::string PipelineSummary::text() const {
  std::ostringstream o;
  char buf[256];
  o << "source: " << source << " (" << policy << ")\n";
  std::snprintf(buf, sizeof buf, "frames: %lld captured, %lld processed, %llu dropped, %lld undecodable in %.2f s",
                static_cast<long long>(captured), static_cast<long long>(processed),
                static_cast<unsigned long long>(dropped), static_cast<long long>(skipped), wall_s);
  o << buf;
  if (wall_s > 0) {
    std::snprintf(buf, sizeof buf, " (%.1f fps processed)", static_cast<double>(processed) / wall_s);
    o << buf;
  }
  if (discarded > 0) {
    std::snprintf(buf, sizeof buf, ", %lld skipped after the source failed", static_cast<long long>(discarded));
    o << buf;
  }
  o << "\n";
  if (latency.count > 0) {
    std::snprintf(buf, sizeof buf, "latency capture->result: mean %.2f ms, median %.2f, p95 %.2f, max %.2f (%lld frames)\n",
                  latency.mean_ms, latency.median_ms, latency.p95_ms, latency.max_ms,
                  static_cast<long long>(latency.count));
    o << buf;
  }
  if (interrupted) o << (signal ? "stopped by signal " + std::to_string(signal) : std::string("stopped")) << "\n";
  if (!error.empty()) o << "error: " << error << "\n";
  return o.str();
}

}  // namespace digiteyes
