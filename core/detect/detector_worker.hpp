// The hand detector on a thread of its own (issue 17 item 3): the tracker
// thread hands it frames and takes its results by frame index, so that the
// tracker's frame rate never falls to the detector's.
//
// Hand-over: submit() copies the frame into a waiting slot and returns at
// once. There are `waiting` slots (1 by default: latest wins, a frame
// submitted while the detector is busy replaces the one still waiting; with
// more, a frame submitted when all are taken replaces the oldest waiting
// one); a replaced frame is counted as skipped. The worker takes the oldest
// waiting frame, detects, and appends {frame index, detection} to a short
// list of results (the newest kResults). resultFor(i) gives the detection of
// frame i if it has arrived (waiting for it up to a bound, for runs that want
// every detection, e.g. evaluation), newest(i) the newest of a frame up to i
// (frames may be handed over ahead of the one the tracker is on).
//
// Threads: construct, submit(), resultFor(), newest() and the destructor on
// one thread (the tracker thread or its owner); the HandDetector belongs to
// the worker thread from construction on. Shutdown: stop() (or the
// destructor) tells the worker to finish the detection in hand, and joins it;
// no result arrives after stop() returns.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <cstddef>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/hand_detector.hpp"

namespace digiteyes::detect {

struct DetectorResult {
  int64_t frame = -1;
  HandDetection detection;
};

class DetectorWorker {
 public:
  static constexpr size_t kResults = 8;
  explicit DetectorWorker(std::unique_ptr<HandDetector> detector, size_t waiting = 1);
  ~DetectorWorker();
  DetectorWorker(const DetectorWorker&) = delete;
  DetectorWorker& operator=(const DetectorWorker&) = delete;

  // Hands frame `index` over (copied); `region` (optional) is the crop to try first.
  void submit(int64_t index, const cv::Mat& image, const std::optional<HandRect>& region = std::nullopt);
  // The detection of frame `index`, waiting up to `wait` for it when that frame
  // was submitted and is not done yet; nullopt when it was skipped or is late.
  std::optional<DetectorResult> resultFor(int64_t index, std::chrono::milliseconds wait = std::chrono::milliseconds(0));
  // The newest detection of a frame up to `index` (default: of any frame).
  std::optional<DetectorResult> newest(int64_t index = INT64_MAX) const;
  void stop();

  int64_t submitted() const;
  int64_t skipped() const;   // replaced while waiting (latest wins)
  int64_t detected() const;

 private:
  void run();

  std::unique_ptr<HandDetector> detector_;  // the worker thread's
  mutable std::mutex mutex_;
  std::condition_variable work_cv_, done_cv_;
  // Guarded by mutex_:
  bool stop_ = false;
  struct Pending {
    int64_t index = -1;
    cv::Mat image;
    std::optional<HandRect> region;
  };
  size_t waiting_ = 1;
  std::deque<Pending> pending_;   // oldest first, at most waiting_
  std::vector<cv::Mat> spare_;    // buffers of taken frames, reused by submit
  int64_t busy_index_ = -1;
  bool isComing(int64_t index) const;  // waiting or being detected
  std::deque<DetectorResult> results_;
  int64_t submitted_ = 0, skipped_ = 0, detected_ = 0;
  std::thread thread_;  // last: starts after the members above exist
};

}  // namespace digiteyes::detect
