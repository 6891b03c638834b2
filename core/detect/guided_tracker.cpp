// Detector-started and re-acquiring tracking (see guided_tracker.hpp).
#include "core/detect/guided_tracker.hpp"

#include <algorithm>

#include "core/detect/detection_fit.hpp"
#include "core/error.hpp"
#include "core/kinematics.hpp"

namespace digiteyes::detect {

GuidedTracker::GuidedTracker(HandModel model, Camera camera, TrackerConfig cfg, std::unique_ptr<HandDetector> detector,
                             GuideConfig guide)
    : model_(std::move(model)), camera_(camera), cfg_(std::move(cfg)), detector_(std::move(detector)), guide_(guide) {
  for (auto& b : bias_) b.setZero();
  bias_n_.fill(0);
}

namespace {
Eigen::Vector2d rotate(const Eigen::Vector2d& v, double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {c * v.x() - s * v.y(), s * v.x() + c * v.y()};
}
}  // namespace

void GuidedTracker::learnBias(const HandDetection& d, const HandState& s) {
  if (guide_.bias_rate <= 0 || !d.rect.valid()) return;
  const auto names = model_.keypointNames();
  const auto kp = keypoints3d(model_, forwardKinematics(model_, s));
  const auto& conv = keypointConvention();
  for (size_t i = 0; i < conv.size(); ++i) {
    const auto it = std::find(names.begin(), names.end(), conv[i]);
    if (it == names.end()) continue;
    const Eigen::Vector3d& p = kp[static_cast<size_t>(it - names.begin())];
    if (p.z() <= 1) continue;
    const Eigen::Vector2d m = camera_.project(p);
    const Eigen::Vector2d o = rotate(d.keypoints2d[i] - m, -d.rect.rotation) / d.rect.width;
    if (!o.allFinite()) continue;
    // The first updates average evenly, then a running mean.
    const double rate = std::max(guide_.bias_rate, 1.0 / (bias_n_[i] + 1));
    bias_[i] += rate * (o - bias_[i]);
    ++bias_n_[i];
  }
}

KeypointEvidence GuidedTracker::correctedEvidence(const HandDetection& d) const {
  KeypointEvidence e = evidenceOf(d);
  if (d.rect.valid()) e.tolerance_px = guide_.tolerance * d.rect.width;
  if (guide_.bias_rate <= 0 || !d.rect.valid()) return e;
  for (size_t i = 0; i < e.px.size(); ++i)
    if (bias_n_[i] > 0) e.px[i] -= rotate(bias_[i], d.rect.rotation) * d.rect.width;
  return e;
}

GuidedTracker::~GuidedTracker() = default;

void GuidedTracker::makeTracker(const HandModel& m, bool always) {
  if (!tracker_ || always || m.side != model_.side) {
    model_ = m;
    tracker_ = std::make_unique<Tracker>(model_, camera_, cfg_);
  }
}

void GuidedTracker::resetBias() {
  for (auto& b : bias_) b.setZero();
  bias_n_.fill(0);
}

void GuidedTracker::start(const cv::Mat& image, const HandState& state) {
  resetBias();
  makeTracker(model_);
  tracker_->initialise(image, state);
  side_fixed_ = true;
}

void GuidedTracker::startWithTemplates(TemplateSet templates, const HandState& state) {
  resetBias();
  makeTracker(model_);
  tracker_->setState(state);
  tracker_->setTemplates(std::move(templates));
  side_fixed_ = true;
}

KeypointEvidence GuidedTracker::evidenceOf(const HandDetection& d) {
  KeypointEvidence e;
  for (size_t i = 0; i < e.px.size(); ++i) {
    e.px[i] = d.keypoints2d[i];
    e.weight[i] = d.keypoints2d[i].allFinite() ? std::clamp(static_cast<double>(d.presence), 0.0, 1.0) : 0.0;
  }
  return e;
}

GuidedTracker::Fit GuidedTracker::fitTo(const HandDetection& d, int width, int height, const HandState* near,
                                        const IkOptions* opt) {
  Fit f;
  f.detection = d;
  f.why = unusableReason(f.detection, width, height);
  if (!f.why.empty()) return f;
  const HandModel m = modelForDetection(model_, f.detection, guide_.keep_side || side_fixed_);
  IkResult ik = fitDetection(m, camera_, f.detection, near, opt ? *opt : guide_.ik);
  if (!ik.ok || !ik.state.allFinite()) {
    f.why = "the model could not be fitted to the detected keypoints";
    return f;
  }
  f.ik = std::move(ik);
  return f;
}

std::string GuidedTracker::startFromDetector(const cv::Mat& image, HandDetection* detection) {
  if (!detector_) return "no detector";
  IkOptions opt = guide_.ik;
  opt.fit_palm = guide_.fit_palm_at_start;
  Fit f = fitTo(detector_->detect(image), image.cols, image.rows, nullptr, &opt);
  if (detection) *detection = f.detection;
  if (!f.ik) return f.why;
  resetBias();
  makeTracker(f.ik->model, true);
  tracker_->initialise(image, f.ik->state);
  side_fixed_ = true;
  return "";
}

namespace {
// The 21 design.md keypoints of a state, projected; false when the model
// lacks some (a two-finger model).
bool projectedKeypoints(const HandModel& m, const Camera& cam, const HandState& s,
                        std::array<Eigen::Vector2d, 21>& out) {
  const auto names = m.keypointNames();
  const auto& all = keypointConvention();
  if (names.size() != all.size()) return false;
  const auto kp = keypoints3d(m, forwardKinematics(m, s));
  for (size_t i = 0; i < all.size(); ++i) {
    if (names[i] != all[i] || kp[i].z() <= 1) return false;
    out[i] = cam.project(kp[i]);
  }
  return true;
}
}  // namespace

TrackOutput GuidedTracker::track(const cv::Mat& image) {
  if (!started()) throw InputError("tracker: track() before start");
  const bool evidence = detector_ && guide_.detect_every > 0 && frames_ % guide_.detect_every == 0;
  std::optional<HandDetection> d;
  if (evidence) {
    if (!detector_->region()) {
      // The detector lost the hand: its next crop from the tracker's state, before the palm detector.
      std::array<Eigen::Vector2d, 21> kp;
      if (projectedKeypoints(model_, camera_, tracker_->state(), kp)) detector_->setRegion(nextRect(kp));
    }
    d = detector_->detect(image);
  }
  return trackWith(image, std::move(d));
}

FrameRecord GuidedTracker::record(const TrackOutput& out, int64_t frame, double t_s) const {
  FrameRecord rec = tracker_->record(out, frame, t_s);
  if (last_det_) {
    rec.extra["presence"] = last_det_->presence;
    rec.extra["detector_ms"] = last_det_->ms;
  }
  return rec;
}

FrameRecord GuidedTracker::waitingRecord(int64_t frame, double t_s, const std::string& why) {
  FrameRecord rec;
  rec.frame = frame;
  rec.t = t_s;
  rec.lost = true;
  rec.events.push_back("waiting for a hand: " + why);
  return rec;
}

std::optional<HandRect> GuidedTracker::nextRegion() const {
  std::array<Eigen::Vector2d, 21> kp;
  if (!started() || !projectedKeypoints(model_, camera_, tracker_->state(), kp)) return std::nullopt;
  const HandRect r = nextRect(kp);
  return r.valid() ? std::optional<HandRect>(r) : std::nullopt;
}

TrackOutput GuidedTracker::trackFrame(const cv::Mat& image, int64_t index, std::optional<HandDetection> detection,
                                      int64_t detected_frame) {
  pending_evidence_.reset();
  bool aged = false;
  if (detection && detected_frame != index) {
    // An older frame's detection: moved by the model's keypoint motion from that frame to the last one.
    const auto then = std::find_if(history_.begin(), history_.end(), [&](const auto& h) { return h.first == detected_frame; });
    if (then == history_.end() || history_.empty() || !unusableReason(*detection, image.cols, image.rows).empty()) {
      detection.reset();
    } else {
      KeypointEvidence e = correctedEvidence(*detection);
      for (size_t k = 0; k < e.px.size(); ++k) {
        e.px[k] += history_.back().second[k] - then->second[k];
        e.weight[k] *= 0.5;
      }
      pending_evidence_ = e;
      aged = true;
    }
  }
  TrackOutput out = trackWith(image, std::move(detection));
  pending_evidence_.reset();
  if (aged) out.events.push_back("evidence from frame " + std::to_string(detected_frame) + " through the motion model");
  std::array<Eigen::Vector2d, 21> kp;
  if (projectedKeypoints(model_, camera_, out.state, kp)) {
    history_.emplace_back(index, kp);
    while (history_.size() > 8) history_.pop_front();
  }
  return out;
}

TrackOutput GuidedTracker::trackWith(const cv::Mat& image, std::optional<HandDetection> detection) {
  if (!started()) throw InputError("tracker: track() before start");
  last_det_ = std::move(detection);
  ++frames_;
  std::string ignored_why;
  if (last_det_) {
    const std::string why = unusableReason(*last_det_, image.cols, image.rows);
    if (why.empty()) {
      // The first evidence after a start: the offsets at the start pose (the
      // truth, a fit, or the pose the user aligned) before any is used.
      if (bias_n_[0] == 0 && bias_n_[9] == 0) learnBias(*last_det_, tracker_->state());
      if (guide_.evidence) tracker_->setEvidence(pending_evidence_ ? *pending_evidence_ : correctedEvidence(*last_det_));
      if (guide_.propose) {
        // The model fitted to the detection, from the tracker's last state.
        const HandState near = tracker_->state();
        IkOptions opt = guide_.ik;
        opt.fit_palm = false;
        opt.iterations = 20;
        IkResult fit = fitDetection(model_, camera_, *last_det_, &near, opt);
        if (fit.ok && fit.state.allFinite()) tracker_->setProposal(fit.state);
      }
    } else if (last_det_->found) {
      ++ignored_;  // a hand, but a NaN or out-of-frame keypoint: not evidence
      ignored_why = why;
    }
  }
  TrackOutput out = tracker_->track(image);
  if (!ignored_why.empty()) out.events.push_back("detection ignored: " + ignored_why);
  if (last_det_ && ignored_why.empty() && last_det_->found && !out.lost &&
      out.confidence >= guide_.bias_min_confidence)
    learnBias(*last_det_, out.state);
  if (!out.lost || !guide_.reacquire || (!detector_ && !last_det_)) return out;
  // Lost: this frame's detection, or one looking where the hand was last seen
  // well (else the palm detector runs).
  if (!last_det_ || !last_det_->found) {
    if (!detector_) return out;
    std::array<Eigen::Vector2d, 21> kp;
    if (projectedKeypoints(model_, camera_, out.state, kp))
      detector_->setRegion(nextRect(kp));
    else
      detector_->reset();
    last_det_ = detector_->detect(image);
  }
  Fit f = fitTo(*last_det_, image.cols, image.rows);
  if (!f.ik) {
    out.events.push_back("detector: " + f.why);
    return out;
  }
  // First the templates the tracker has (captured where the track was good)
  // aligned from the detector's pose: the detector's keypoints are biased on
  // hands unlike those it was trained on, and templates captured at a biased
  // pose keep that bias. Only when they no longer match the hand (its look
  // changed while it was gone) are they recaptured at the detector's pose.
  tracker_->setState(f.ik->state);
  const KeypointEvidence ev = evidenceOf(f.detection);
  tracker_->setEvidence(ev);
  TrackOutput again = tracker_->track(image);
  bool recaptured = false;
  if (again.lost) {
    tracker_->initialise(image, f.ik->state);
    tracker_->setEvidence(ev);
    again = tracker_->track(image);
    recaptured = true;
  }
  again.events.insert(again.events.begin(), out.events.begin(), out.events.end());
  char buf[200];
  std::snprintf(buf, sizeof buf, "re-acquired from the detector (presence %.2f, fit %.1f px, %s)",
                f.detection.presence, f.ik->rms, recaptured ? "templates recaptured" : "templates kept");
  again.events.push_back(buf);
  again.timings.total_ms += out.timings.total_ms;
  ++reacquisitions_;
  return again;
}

}  // namespace digiteyes::detect
