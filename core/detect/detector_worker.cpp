// The detector thread (see detector_worker.hpp).
#include "core/detect/detector_worker.hpp"

namespace digiteyes::detect {

DetectorWorker::DetectorWorker(std::unique_ptr<HandDetector> detector)
    : detector_(std::move(detector)), thread_([this] { run(); }) {}

DetectorWorker::~DetectorWorker() { stop(); }

void DetectorWorker::stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  work_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  done_cv_.notify_all();
}

void DetectorWorker::submit(int64_t index, const cv::Mat& image, const std::optional<HandRect>& region) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_) return;
    if (have_pending_) ++skipped_;
    image.copyTo(pending_);  // reuses the slot's buffer when the size matches
    pending_index_ = index;
    pending_region_ = region;
    have_pending_ = true;
    ++submitted_;
  }
  work_cv_.notify_one();
}

void DetectorWorker::run() {
  cv::Mat image;
  for (;;) {
    int64_t index = -1;
    std::optional<HandRect> region;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      work_cv_.wait(lock, [&] { return stop_ || have_pending_; });
      if (stop_) return;
      std::swap(image, pending_);  // the slot keeps the other buffer for the next submit
      index = pending_index_;
      region = pending_region_;
      have_pending_ = false;
      busy_index_ = index;
    }
    if (region && !detector_->region()) detector_->setRegion(*region);
    DetectorResult r;
    r.frame = index;
    try {
      r.detection = detector_->detect(image);
    } catch (const std::exception&) {
      r.detection = HandDetection{};  // a frame the networks cannot take: no hand
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      results_.push_back(std::move(r));
      while (results_.size() > kResults) results_.pop_front();
      busy_index_ = -1;
      ++detected_;
    }
    done_cv_.notify_all();
  }
}

std::optional<DetectorResult> DetectorWorker::resultFor(int64_t index, std::chrono::milliseconds wait) {
  std::unique_lock<std::mutex> lock(mutex_);
  auto find = [&]() -> const DetectorResult* {
    for (auto it = results_.rbegin(); it != results_.rend(); ++it)
      if (it->frame == index) return &*it;
    return nullptr;
  };
  if (const DetectorResult* r = find()) return *r;
  if (wait.count() <= 0) return std::nullopt;
  // Wait only while that frame is still coming (waiting or being detected).
  done_cv_.wait_for(lock, wait, [&] {
    return stop_ || find() != nullptr || !((have_pending_ && pending_index_ == index) || busy_index_ == index);
  });
  if (const DetectorResult* r = find()) return *r;
  return std::nullopt;
}

std::optional<DetectorResult> DetectorWorker::newest() const {
  std::lock_guard<std::mutex> lock(mutex_);
  if (results_.empty()) return std::nullopt;
  return results_.back();
}

int64_t DetectorWorker::submitted() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return submitted_;
}
int64_t DetectorWorker::skipped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return skipped_;
}
int64_t DetectorWorker::detected() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return detected_;
}

}  // namespace digiteyes::detect
