// Detector-started and re-acquiring tracking (see guided_tracker.hpp).
#include "core/detect/guided_tracker.hpp"

#include "core/detect/detection_fit.hpp"
#include "core/error.hpp"
#include "core/kinematics.hpp"

namespace digiteyes::detect {

GuidedTracker::GuidedTracker(HandModel model, Camera camera, TrackerConfig cfg, std::unique_ptr<HandDetector> detector,
                             GuideConfig guide)
    : model_(std::move(model)), camera_(camera), cfg_(std::move(cfg)), detector_(std::move(detector)), guide_(guide) {}

GuidedTracker::~GuidedTracker() = default;

void GuidedTracker::makeTracker(const HandModel& m) {
  if (!tracker_ || m.side != model_.side) {
    model_ = m;
    tracker_ = std::make_unique<Tracker>(model_, camera_, cfg_);
  }
}

void GuidedTracker::start(const cv::Mat& image, const HandState& state) {
  makeTracker(model_);
  tracker_->initialise(image, state);
  side_fixed_ = true;
}

void GuidedTracker::startWithTemplates(TemplateSet templates, const HandState& state) {
  makeTracker(model_);
  tracker_->setState(state);
  tracker_->setTemplates(std::move(templates));
  side_fixed_ = true;
}

GuidedTracker::Fit GuidedTracker::detectAndFit(const cv::Mat& image, const HandState* near) {
  Fit f;
  if (!detector_) {
    f.why = "no detector";
    return f;
  }
  f.detection = detector_->detect(image);
  f.why = unusableReason(f.detection, image.cols, image.rows);
  if (!f.why.empty()) return f;
  const HandModel m = modelForDetection(model_, f.detection, guide_.keep_side || side_fixed_);
  IkResult ik = fitDetection(m, camera_, f.detection, near, guide_.ik);
  if (!ik.ok || !ik.state.allFinite()) {
    f.why = "the model could not be fitted to the detected keypoints";
    return f;
  }
  f.ik = std::move(ik);
  return f;
}

std::string GuidedTracker::startFromDetector(const cv::Mat& image, HandDetection* detection) {
  Fit f = detectAndFit(image);
  if (detection) *detection = f.detection;
  if (!f.ik) return f.why;
  makeTracker(f.ik->model);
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
  TrackOutput out = tracker_->track(image);
  if (!out.lost || !detector_ || !guide_.reacquire) return out;
  // Lost: look where the hand was last seen well (else the palm detector runs).
  std::array<Eigen::Vector2d, 21> kp;
  if (projectedKeypoints(model_, camera_, out.state, kp))
    detector_->setRegion(nextRect(kp));
  else
    detector_->reset();
  Fit f = detectAndFit(image);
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
  TrackOutput again = tracker_->track(image);
  bool recaptured = false;
  if (again.lost) {
    tracker_->initialise(image, f.ik->state);
    again = tracker_->track(image);
    recaptured = true;
  }
  again.events.insert(again.events.begin(), out.events.begin(), out.events.end());
  char buf[200];
  std::snprintf(buf, sizeof buf, "re-acquired from the detector (presence %.2f, fit %.1f px, %s)",
                f.detection.presence, f.ik->rms, recaptured ? "templates recaptured" : "templates kept");
  again.events.push_back(buf);
  again.timings.total_ms += out.timings.total_ms + f.detection.ms;
  ++reacquisitions_;
  return again;
}

}  // namespace digiteyes::detect
