// The layered-template tracker with the hand detector beside it: automatic
// initialisation (detect, fit the model to the 21 keypoints, capture the
// templates there) and re-acquisition (when the tracker reports lost, the
// detector runs on that frame; a hand it finds restarts the tracker: fit,
// templates recaptured, the frame tracked again). Without a detector it is
// the pure method: start() from a given pose, track() as Tracker::track.
//
// Thread: thread-bound, like the Tracker and the HandDetector it owns (the
// pipeline's tracker thread).
#pragma once

#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "core/detect/hand_detector.hpp"
#include "core/ik.hpp"
#include "core/tracker.hpp"

namespace digiteyes::detect {

struct GuideConfig {
  bool reacquire = true;   // restart from the detector when the tracker is lost
  bool keep_side = false;  // the user chose the hand (--hand): never mirror the model
  IkOptions ik;            // the fit to the detector's keypoints
};

class GuidedTracker {
 public:
  // `detector` may be null (the pure method: no auto-start, no re-acquisition).
  GuidedTracker(HandModel model, Camera camera, TrackerConfig cfg, std::unique_ptr<HandDetector> detector,
                GuideConfig guide = {});
  ~GuidedTracker();

  bool hasDetector() const { return detector_ != nullptr; }
  bool started() const { return tracker_ != nullptr && tracker_->initialised(); }

  // Starts at `state`: templates from `image` (or, with `templates`, those).
  void start(const cv::Mat& image, const HandState& state);
  void startWithTemplates(TemplateSet templates, const HandState& state);
  // Starts from the detector on `image`: returns "" when started, else why
  // not (no hand, the fit failed). `detection` (optional) receives what the
  // detector saw.
  std::string startFromDetector(const cv::Mat& image, HandDetection* detection = nullptr);

  // Tracks one frame (started() must hold). Re-acquisition events are added
  // to the output's events.
  TrackOutput track(const cv::Mat& image);

  // The detector's view of `image` as it would be used to (re)start: the
  // detection, and the state fitted to it when usable (nullopt otherwise).
  struct Fit {
    HandDetection detection;
    std::string why;  // "" when usable
    std::optional<IkResult> ik;
  };
  Fit detectAndFit(const cv::Mat& image, const HandState* near = nullptr);

  Tracker& tracker() { return *tracker_; }
  const Tracker& tracker() const { return *tracker_; }
  const HandModel& model() const { return model_; }  // as started (mirrored to the detected hand)
  const Camera& camera() const { return camera_; }
  HandDetector* detector() { return detector_.get(); }
  int reacquisitions() const { return reacquisitions_; }

 private:
  void makeTracker(const HandModel& m);

  HandModel model_;
  Camera camera_;
  TrackerConfig cfg_;
  std::unique_ptr<HandDetector> detector_;
  GuideConfig guide_;
  std::unique_ptr<Tracker> tracker_;
  bool side_fixed_ = false;  // after the first start, the hand's side stays
  int reacquisitions_ = 0;
};

}  // namespace digiteyes::detect
