// What the track and live sessions share; see session_parts.hpp.
#include "core/session/session_parts.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/detect/detector_worker.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/error.hpp"

namespace digiteyes::session {

FrameRecord skippedFrameRecord(const Tracker& tracker, const Frame& frame) {
  TrackOutput held;
  held.state = tracker.state();
  FrameRecord rec = tracker.record(held, frame.index, static_cast<double>(frame.t_ns) * 1e-9);
  rec.skipped = true;
  rec.links.clear();
  rec.keypoints_visible.clear();
  return rec;
}

cv::Mat overlayCanvas(const cv::Mat& frame) {
  cv::Mat ov;
  if (frame.channels() == 3)
    ov = frame.clone();
  else
    cv::cvtColor(frame, ov, cv::COLOR_GRAY2BGR);
  return ov;
}

void writeOverlayOut(const cv::Mat& overlay, int64_t index, const std::string& dir, ImageSink* video) {
  if (!dir.empty()) {
    char name[64];
    std::snprintf(name, sizeof name, "/%06lld.png", static_cast<long long>(index));
    writeImageFile(dir + name, overlay);
  }
  if (video) video->write(overlay);
}

void closeOutputs(LineSink* lines, ImageSink* video, bool failed) {
  if (video) {
    if (failed)
      video->discard();
    else
      video->close();
  }
  if (lines) lines->close();
}

std::string outputsReport(const LineSink* lines, const ImageSink* video) {
  std::string s;
  if (lines && !lines->report().empty()) s += "digiteyes: --out " + lines->report() + "\n";
  if (video && !video->report().empty()) s += "digiteyes: --overlay-video " + video->report() + "\n";
  return s;
}

IkResult startFromInit(const HandModel& model, const Camera& camera, const InitSpec& spec,
                       bool try_both_hands, const IkOptions& ik, const std::string& path) {
  IkResult r = initialState(model, camera, spec, try_both_hands, ik);
  if (!r.ok) throw InputError(path + ": the model could not be fitted to the keypoints");
  return r;
}

EvidenceFeed::EvidenceFeed() = default;
EvidenceFeed::~EvidenceFeed() = default;

void EvidenceFeed::prepare(int every, int wait_ms, const detect::DetectorConfig& detector) {
  every_ = every;
  wait_ms_ = wait_ms;
  if (every_ > 0)
    worker_ = std::make_unique<detect::DetectorWorker>(std::make_unique<detect::HandDetector>(detector),
                                                       static_cast<size_t>(kLookahead) + 1);
}

int EvidenceFeed::waitBudgetMs() const {
  if (intervals_ms_.size() < 2 || own_ms_ < 0) return 0;  // the period or the tracker's time not known yet
  std::vector<double> v(intervals_ms_.begin(), intervals_ms_.end());
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return cycleWaitBudgetMs(v[v.size() / 2], own_ms_, every_);
}

int cycleWaitBudgetMs(double period_ms, double own_ms, int every) {
  // The N frames of a cycle (one turn, N - 1 without a detection) take the
  // tracker N t of its own; the camera gives N p: the turn may wait the rest.
  const double n = static_cast<double>(std::max(every, 1));
  const double w = n * (period_ms - own_ms) - 2.0;
  return std::isfinite(w) ? static_cast<int>(std::clamp(w, 0.0, 1000.0)) : 0;
}

TrackOutput EvidenceFeed::track(detect::GuidedTracker& guided, const cv::Mat& image,
                                int64_t index, int64_t t_ns) {
  TrackOutput out;
  if (last_t_ns_ >= 0 && t_ns > last_t_ns_) {
    const double d = static_cast<double>(t_ns - last_t_ns_) * 1e-6;
    if (d < 1000) {
      intervals_ms_.push_back(d);
      if (intervals_ms_.size() > 9) intervals_ms_.pop_front();
    }
  }
  last_t_ns_ = t_ns;
  if (worker_) {
    // Not trusted as evidence (after a given pose, --evidence auto): the
    // detector thread idles; the guided tracker's own detector re-acquires.
    const bool wanted = guided.trust() != 0;
    const bool turn = tracked_ % every_ == 0;
    const Handover now{wanted, guided.nextRegion(), false};
    Handover mine = now;  // the first kLookahead frames: decided now
    if (const auto it = planned_.find(tracked_); it != planned_.end()) mine = it->second;
    planned_.erase(planned_.begin(), planned_.upper_bound(tracked_));
    if (turn && mine.wanted && !mine.done) worker_->submit(index, image, mine.region);
    // The frame kLookahead ahead: decided now (only the detector's turns).
    const int64_t ahead = tracked_ + kLookahead;
    if (ahead % every_ == 0) planned_[ahead] = now;
    // Handed over now, in order, are the coming turns whose hand-over is
    // decided and that the capture thread has decoded (and every frame up to
    // them: a skipped one makes no call). The detector must see them in the
    // frames' order (it crops from its last reading), so none goes past a
    // turn still to be handed over at its own call: the first kLookahead
    // frames are decided only then (with --detect-every 1, frame 2 went to
    // the detector before frame 1 and the lines differed from taking turns).
    for (int64_t k = 1; peek_ && k <= kLookahead; ++k) {
      const Frame* f = peek_(static_cast<std::size_t>(k - 1));
      if (!f || f->skipped || f->image.empty() || f->image.size() != image.size() ||
          f->image.type() != image.type())
        break;
      const int64_t m = tracked_ + k;
      if (m % every_ != 0) continue;
      const auto plan = planned_.find(m);
      if (plan == planned_.end()) break;  // decided at its own call
      if (plan->second.done || !plan->second.wanted) continue;
      worker_->submit(f->index, f->image, plan->second.region);
      plan->second.done = true;
      ++ahead_;
    }
    // While the detector's trust is undecided (--evidence judge), the
    // detection of this very frame is what it is judged on: waited for.
    const int base_ms = wait_ms_ == kWaitWithinFramePeriod ? (turn ? waitBudgetMs() : 0) : wait_ms_;
    const int wait_ms = guided.wantsFreshDetection() && turn ? std::max(base_ms, 1000) : base_ms;
    std::optional<detect::DetectorResult> r;
    if (wanted) r = worker_->resultFor(index, std::chrono::milliseconds(wait_ms));
    if (!r && wanted) r = worker_->newest(index);  // not a frame ahead
    if (r && index - r->frame > 4) r.reset();  // too old to move
    if (r && r->frame != last_used_frame_) {
      last_used_frame_ = r->frame;
      ++used_;
      used_ms_ += r->detection.ms;
    }
    const auto t0 = std::chrono::steady_clock::now();
    out = guided.trackFrame(image, index, r ? std::optional(r->detection) : std::nullopt,
                            r ? r->frame : -1);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    own_ms_ = own_ms_ < 0 ? ms : own_ms_ + 0.1 * (ms - own_ms_);
  } else {
    out = guided.track(image);
  }
  ++tracked_;
  return out;
}

void EvidenceFeed::stop() {
  if (worker_) worker_->stop();
}

}  // namespace digiteyes::session
