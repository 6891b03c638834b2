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

#include <map>

#include <deque>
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
  // Keypoint evidence: the detector runs on every `detect_every`-th frame and
  // its keypoints enter the tracker's normal equations (TrackerConfig's
  // keypoint_weight); 0 = never (start and re-acquisition only).
  int detect_every = 0;
  // What a detection does when it is there: `evidence` (its keypoints in the
  // normal equations, TrackerConfig::keypoint_weight) and/or `propose` (the
  // model fitted to it is proposed to the tracker, whole and finger by finger,
  // and taken only where the templates give it a lower error).
  bool evidence = true;
  bool propose = false;
  // The detector's systematic offsets from the model's keypoints (a person's
  // hand, or a renderer's, is not the hand it learnt; the model's keypoint
  // points are not MediaPipe's), per keypoint in the crop's frame (rotated
  // with the hand, in units of the crop's size): learnt while the track is
  // trusted (not lost, template confidence >= bias_min_confidence) as a
  // running mean with this rate, and taken off the detector's keypoints
  // before they become evidence. 0 = no correction.
  double bias_rate = 0;
  // The evidence's tolerance: this fraction of the detector's crop size
  // (about twice the palm's extent), within which a keypoint does not pull.
  double tolerance = 0;
  double bias_min_confidence = 0.5;
  // How far the detector's keypoints are trusted as evidence (their weights
  // are scaled by it), decided at each start. A start from the detector
  // itself trusts it (1): the model and the templates are its reading of the
  // hand. After a start from a given pose (an init file, the truth, the
  // user's alignment) it is `pose_start_trust`; -1 judges it: the first
  // `trust_frames` detections of the very frames tracked are only compared
  // with the track (their keypoints' median distance from the model's, in
  // units of the hand's size: the model's wrist to middle-finger MCP at its
  // depth), and the median over them sets the trust, 1 at or below
  // trust_full, 0 at or above trust_none, linear between. Measured
  // (docs/detection.md): asl-hand 0.062, the renderer's hands 0.065-0.15,
  // too close for a default.
  double pose_start_trust = 1;
  int trust_frames = 10;
  double trust_full = 0.05;
  double trust_none = 0.07;
  // With a trusted detector: the palm's keypoints (the wrist and the
  // keypoints at the palm's joints: thumb CMC, the four MCPs) move in the palm
  // frame toward where the detector puts them, a running mean with this rate
  // (the first updates average evenly), at most shape_max_mm from the model's
  // points: where this person's landmarks sit (item 5 of issue 17). 0 = never.
  double shape_rate = 0.05;
  double shape_max_mm = 12;
  bool shape_fingers = false;  // the fingers' keypoints too, each in its own link's frame
  // With a trusted detector (trust 1) and this very frame's detection: a
  // finger whose keypoints lie a median of more than this many hand sizes
  // from the detector's disagrees with it. Measured on asl-hand
  // (docs/detection.md "Fingers the detector disagrees with"): at 0.12, 133
  // of 140 fingers over 25 px off the reference and 1 of 500 within 10 px.
  // Such a finger is re-fitted: its joints from the detector's fit, the frame
  // tracked again from there, kept where the finger then agrees better; one
  // that still disagrees is reported (its links' `detector_agrees` false,
  // the frame's confidence scaled by the agreeing share of the fingers). When
  // the palm itself (wrist, thumb CMC, MCPs) disagrees the frame is lost, and
  // re-acquired. 0 = off.
  double finger_disagreement = 0.12;
  // Template refresh (item 4), with a trusted detector and this frame's
  // detection: a chain (the palm, a finger) whose keypoints agree with the
  // detector's within refresh_agreement hand sizes while its links' template
  // match (pooled by visible area) is below refresh_match gets those links'
  // templates recaptured at the tracked state (at most once per
  // refresh_every frames per chain). 0 = off.
  double refresh_agreement = 0;
  double refresh_match = 0.3;
  int refresh_every = 5;
  // A detection whose handedness gives the tracked hand's side a
  // probability below this reads the hand as its mirror image (the landmark
  // network puts the thumb where the little finger is as the palm turns
  // edge-on; docs/detection.md "The other hand"): its keypoints are not
  // evidence, not checked against the track, not learnt from, and a lost
  // frame is not re-acquired from it. 0 = every detection is used.
  double min_side_probability = 0.5;
  bool keep_side = false;  // the user chose the hand (--hand): never mirror the model
  // After a start from the detector, its side was read from one detection:
  // when, within this many frames, at least 3 of the detections (each of its
  // own frame) read the other hand and more than read this one, the track
  // restarts from the frame's detection as the other hand (a hand coming into view, blurred
  // or among skin-coloured clutter, is read as its mirror image on a first
  // frame; docs/detection.md "The side of a start"). 0 = never.
  int side_window = 15;
  IkOptions ik;            // the fit to the detector's keypoints
  // A detection starts or restarts (re-acquires) the tracker only when its
  // presence is at least this; a weaker one is evidence at its presence's
  // weight but no start (the landmark network finds hands in skin-coloured
  // blobs at 0.5-0.9; docs/detection.md "A start from a doubtful detection").
  double start_presence = 0.9;
  // A fit to a detection starts or restarts the tracker only when its RMS is
  // at most this share of the detected hand's size (detect::fitRefusal; 0 =
  // any fit). Measured (docs/detection.md "A fit the model cannot make").
  double max_fit_share = 0.1;
  // Starting from the detector: also fit the person's palm (the wrist point
  // and the finger anchors, IkOptions::fit_palm) to the keypoints; the model
  // then stays for the run (re-acquisition fits the pose only).
  bool fit_palm_at_start = false;
  // A re-acquisition whose fit puts the palm more than this many times as far
  // from the camera as the last frame tracked well (within recrop_frames
  // frames; not lost, confidence >= bias_min_confidence) is read again: the
  // landmark network on the crop where the hand was last seen well, and that
  // reading taken when its presence is at least start_presence, it reads the
  // tracked hand's side (as min_side_probability judges), the model fits it
  // (max_fit_share) and its palm is nearer; else the first reading stands. A
  // landmark crop that has shrunk onto the palm reads the palm and the finger
  // roots as a whole hand of half the size, which the metric model can only
  // put at twice the depth (docs/detection.md "Clutter's collapsed crop").
  // Needs a model with all 21 keypoints (the crop is their box). 0 = off.
  double recrop_depth_ratio = 1.2;
  int recrop_frames = 15;
  // An older frame's detection (trackFrame) moved by the model's keypoint
  // motion is weighed as a fresh one would be, times s^2 / (s^2 + u^2): s this
  // many hand sizes (wrist to middle MCP, in the image), u how far the model's
  // keypoint moved in the last frame times the detection's age in frames
  // (what the motion model cannot know). A still hand keeps the full weight;
  // a constant factor (0.5 before session 21) alternates the weight between
  // the frames with and without their own detection, and the pose with it
  // (asl-hand's jitter 1.28 against 0.94: docs/detection.md "Aged
  // detections"). 0 = the aged detection's weight halved.
  double aged_sigma_hand = 0.03;
};

// The factor on an aged detection's keypoint weight (GuideConfig::aged_sigma_hand):
// s^2 / (s^2 + u^2), s = sigma_px, u = motion_px_per_frame * age_frames;
// 0.5 when sigma_px is not positive.
double agedEvidenceFactor(double sigma_px, double motion_px_per_frame, double age_frames);

class GuidedTracker {
 public:
  // `detector` may be null (the pure method: no auto-start, no re-acquisition).
  GuidedTracker(HandModel model, Camera camera, TrackerConfig cfg, std::unique_ptr<HandDetector> detector,
                GuideConfig guide = {});
  ~GuidedTracker();

  bool hasDetector() const { return detector_ != nullptr; }
  bool started() const { return tracker_ != nullptr && tracker_->initialised(); }

  // Starts at `state`: templates from `image` (or, with `templates`, those).
  // `detector_pose`: the state is the detector's reading of this frame, taken
  // as it is (the live view's auto-alignment, not moved by the user): its
  // keypoints are then trusted as after startFromDetector.
  void start(const cv::Mat& image, const HandState& state, bool detector_pose = false);
  void startWithTemplates(TemplateSet templates, const HandState& state);
  // Starts from the detector on `image`: returns "" when started, else why
  // not (no hand, the fit failed). `detection` (optional) receives what the
  // detector saw.
  std::string startFromDetector(const cv::Mat& image, HandDetection* detection = nullptr);
  // The same from a detection of `image` made elsewhere (the side from its
  // handedness unless GuideConfig::keep_side; no detector needed).
  std::string startFromDetection(const cv::Mat& image, const HandDetection& d);

  // Tracks one frame (started() must hold). Re-acquisition events are added
  // to the output's events.
  TrackOutput track(const cv::Mat& image);
  // The same with this frame's detection given (from a detector elsewhere, e.g.
  // another thread; nullopt = none): it becomes evidence when usable, and is
  // counted as ignored when it holds a hand with a NaN or out-of-frame keypoint.
  // The output's timings.total_ms is this call's wall time, all of it: the
  // tracker's passes and what the guide adds on the frame (a finger re-fit,
  // a re-acquisition's detection, fit and second track, a recapture).
  TrackOutput trackWith(const cv::Mat& image, std::optional<HandDetection> detection);
  // Frame `index` with a detection of frame `detected_frame` (<= index, from
  // the detector thread): the detection of this very frame is evidence as it
  // is; an older one only through the motion model (its keypoints moved by
  // the model's own keypoint motion since that frame, at half the weight).
  TrackOutput trackFrame(const cv::Mat& image, int64_t index, std::optional<HandDetection> detection,
                         int64_t detected_frame);
  // The crop the detector should try for the next frame (the tracker's projected keypoints).
  std::optional<HandRect> nextRegion() const;

  // The frame's JSON line (Tracker::record) with the detector's presence and
  // detector_ms when it ran on the frame.
  FrameRecord record(const TrackOutput& out, int64_t frame, double t_s) const;
  // The line of a frame before the start from the detector: lost, no state,
  // the event "waiting for a hand: WHY" (`why`: startFromDetector's answer).
  static FrameRecord waitingRecord(int64_t frame, double t_s, const std::string& why);

  // A detection and what it gives to (re)start from: the
  // detection, and the state fitted to it when usable (nullopt otherwise).
  struct Fit {
    HandDetection detection;
    std::string why;  // "" when usable
    std::optional<IkResult> ik;
  };
  Fit fitTo(const HandDetection& d, int width, int height, const HandState* near = nullptr,
            const IkOptions* opt = nullptr);
  // The evidence of a usable detection (weight: the presence).
  static KeypointEvidence evidenceOf(const HandDetection& d);
  // Detections with a hand that were not used (a NaN or out-of-frame keypoint).
  int ignoredDetections() const { return ignored_; }
  // Detections not used because they read the other hand (min_side_probability).
  int otherHandDetections() const { return other_hand_; }
  // Restarts as the other hand (GuideConfig::side_window).
  int sideSwitches() const { return side_switches_; }
  // P(the hand is the tracked model's side) by the detection's handedness.
  double sideProbability(const HandDetection& d) const;
  // The detection of the last track() call, if the detector ran.
  const std::optional<HandDetection>& lastDetection() const { return last_det_; }

  Tracker& tracker() { return *tracker_; }
  const Tracker& tracker() const { return *tracker_; }
  const HandModel& model() const { return model_; }  // as started (mirrored to the detected hand)
  const Camera& camera() const { return camera_; }
  HandDetector* detector() { return detector_.get(); }
  // track()'s keypoint evidence (every detect_every-th frame) from these
  // networks instead of the start and re-acquisition detector's
  // (--evidence-models; null: that detector).
  void setEvidenceDetector(std::unique_ptr<HandDetector> d) { evidence_detector_ = std::move(d); }
  int reacquisitions() const { return reacquisitions_; }
  // Of them, those read again where the hand was last seen well (GuideConfig::recrop_depth_ratio).
  int recrops() const { return recrops_; }
  // Fingers re-fitted to a trusted detector that disagreed (finger_disagreement),
  // and finger-frames that still disagreed after it.
  int fingerRefits() const { return finger_refits_; }
  int fingersDisagreeing() const { return fingers_disagreeing_; }
  int templateRefreshes() const { return template_refreshes_; }
  // The chains that disagreed with the detector on the last frame (after any re-fit).
  const std::vector<std::string>& disagreeingChains() const { return disagreeing_; }
  // The detector's trust as evidence (GuideConfig::pose_start_trust): -1
  // while undecided, else 0..1; and the median agreement it was judged on
  // (hand sizes; -1 when it was not judged).
  double trust() const { return trust_; }
  // True while the trust is undecided: the caller should hand over the
  // detection of the frame it tracks (wait for it) rather than an older one.
  bool wantsFreshDetection() const { return started() && trust_ < 0; }
  double trustAgreement() const { return trust_agreement_; }
  // The palm keypoints' learnt offsets (palm frame, mm): the largest one.
  double shapeOffsetMaxMm() const;

 private:
  void makeTracker(const HandModel& m, bool always = false);

  HandModel model_;
  Camera camera_;
  TrackerConfig cfg_;
  std::unique_ptr<HandDetector> detector_;
  std::unique_ptr<HandDetector> evidence_detector_;  // null: detector_
  GuideConfig guide_;
  std::unique_ptr<Tracker> tracker_;
  bool side_fixed_ = false;  // after the first start, the hand's side stays
  int reacquisitions_ = 0;
  int finger_refits_ = 0, fingers_disagreeing_ = 0, template_refreshes_ = 0;
  std::map<std::string, int64_t> refreshed_at_;  // chain -> frames_ when last refreshed
  void refreshTemplates(const cv::Mat& image, const HandDetection& d, TrackOutput& out);
  std::vector<std::string> disagreeing_;
  bool checked_ = false;  // the last frame was checked against a trusted detection
  int ignored_ = 0, other_hand_ = 0;
  int side_for_ = 0, side_against_ = 0;  // this start's detections reading the model's side / the other
  int side_window_left_ = 0;            // frames left to confirm a detector start's side (GuideConfig::side_window)
  int side_switches_ = 0;
  // The start's side confirmed, or (true) the track restarted as the other
  // hand from this frame's detection (`out` then replaced, with the event).
  bool confirmSide(const cv::Mat& image, TrackOutput& out);
  // A start at a fit to a detection: the detector trusted, the model the fit's, templates captured.
  void startAtFit(const cv::Mat& image, const IkResult& ik);
  // A usable detection's side: "" when it may be used, else the event saying
  // it reads the other hand (counted); then its vote for a side.
  std::string screenSide(const HandDetection& d, const cv::Mat& image);
  int64_t frames_ = 0;
  // The last frame tracked well (not lost, confidence >= bias_min_confidence)
  // since the start: its state and frames_ (GuideConfig::recrop_depth_ratio).
  std::optional<HandState> last_good_;
  int64_t last_good_frame_ = -1;
  int recrops_ = 0;
  // A re-acquisition fit that puts the hand farther than it was last seen
  // well, read again there (GuideConfig::recrop_depth_ratio); `f` replaced
  // (and last_det_) when the new reading is taken, with an event in `out`.
  void recropIfFarther(const cv::Mat& image, Fit& f, TrackOutput& out);
  // The learnt offsets (crop frame, crop sizes) and how many updates each had.
  std::array<Eigen::Vector2d, 21> bias_{};
  std::array<int, 21> bias_n_{};
  void learnBias(const HandDetection& d, const HandState& s);
  void resetBias();
  KeypointEvidence correctedEvidence(const HandDetection& d) const;
  // Trust and palm shape.
  double trust_ = -1, trust_agreement_ = -1;
  bool fresh_ = true;  // the detection handed to trackWith is of the frame tracked
  std::vector<double> trust_samples_;
  void resetTrust();
  double agreement(const HandDetection& d, const HandState& s) const;  // median distance / hand size, -1 if none
  // Per keypoint of the convention present in the model: {convention index,
  // distance / hand size}; empty when the hand's size is unknown.
  std::vector<std::pair<size_t, double>> keypointDistances(const HandDetection& d, const HandState& s) const;
  // Per finger chain ("thumb", "index", ...; "palm" for the wrist, thumb CMC
  // and the MCPs): the median keypoint distance in hand sizes.
  std::map<std::string, double> chainDisagreement(const HandDetection& d, const HandState& s) const;
  // GuideConfig::finger_disagreement on a tracked frame (see there).
  TrackOutput checkFingers(const cv::Mat& image, const HandDetection& d, TrackOutput out);
  TrackOutput trackWithUntimed(const cv::Mat& image, std::optional<HandDetection> detection);
  std::vector<std::string> kp_chain_;  // per convention keypoint: its chain in model_ ("" if absent)
  std::string sampleTrust(const HandDetection& d, const HandState& s);  // returns an event when decided
  struct PalmPoint {
    int conv = -1;            // keypointConvention index
    int link = -1;            // the link whose frame holds it
    std::string name;
    Eigen::Vector3d base{0, 0, 0};  // the model's point in the palm frame, mm
    Eigen::Vector3d offset{0, 0, 0};
    int n = 0;
  };
  std::vector<PalmPoint> palm_points_;
  int palm_link_ = -1;
  void resetShape();           // the model's palm points again (after makeTracker or a start)
  void learnShape(const HandDetection& d, const HandState& s);
  std::optional<HandDetection> last_det_;
  // The model's projected keypoints of the last frames (frame index, pixels): the motion model of old detections.
  std::deque<std::pair<int64_t, std::array<Eigen::Vector2d, 21>>> history_;
  std::optional<KeypointEvidence> pending_evidence_;  // set by trackFrame for trackWith
};

}  // namespace digiteyes::detect
