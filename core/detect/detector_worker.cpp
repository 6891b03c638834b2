// The detector thread (see detector_worker.hpp).
#include "core/detect/detector_worker.hpp"

#include <algorithm>

namespace digiteyes::detect {

DetectorWorker::DetectorWorker(std::unique_ptr<HandDetector> detector, size_t waiting)
    : detector_(std::move(detector)), waiting_(std::max<size_t>(1, waiting)), thread_([this] { run(); }) {}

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
    Pending p;
    if (pending_.size() >= waiting_) {
      ++skipped_;
      p = std::move(pending_.front());
      pending_.pop_front();
    } else if (!spare_.empty()) {
      p.image = std::move(spare_.back());
      spare_.pop_back();
    }
    image.copyTo(p.image);  // reuses the buffer when the size matches
    p.index = index;
    p.region = region;
    pending_.push_back(std::move(p));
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
      work_cv_.wait(lock, [&] { return stop_ || !pending_.empty(); });
      if (stop_) return;
      Pending& p = pending_.front();
      std::swap(image, p.image);  // the last frame's buffer goes back for the next submit
      if (!p.image.empty()) spare_.push_back(std::move(p.image));
      index = p.index;
      region = p.region;
      pending_.pop_front();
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
    return stop_ || find() != nullptr || !isComing(index);
  });
  if (const DetectorResult* r = find()) return *r;
  return std::nullopt;
}

bool DetectorWorker::isComing(int64_t index) const {
  if (busy_index_ == index) return true;
  return std::any_of(pending_.begin(), pending_.end(), [&](const Pending& p) { return p.index == index; });
}

std::optional<DetectorResult> DetectorWorker::newest(int64_t index) const {
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto it = results_.rbegin(); it != results_.rend(); ++it)
    if (it->frame <= index) return *it;
  return std::nullopt;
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
