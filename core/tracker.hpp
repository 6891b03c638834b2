// The layered-template tracker (method.md §2-§5, report Sec. 5): per frame,
// LoG-filter the region the hand can reach, order the templates by
// visibility, and minimise the SSD between the filtered image and the
// composited templates over the state with gradient descent (the report's
// Eq. 12), Gauss-Newton or Levenberg-Marquardt, coarse to fine, with joint
// limits, constant-velocity prediction and loss detection.
//
// Thread: a Tracker is thread-bound; the pipeline's tracker thread owns it.
// Commands from the ui (initialise, capture, reset) are applied by that thread
// between frames.
#pragma once

#include <array>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.hpp"
#include "core/capture_templates.hpp"
#include "core/keypoint_term.hpp"
#include "core/log_filter.hpp"
#include "core/model.hpp"
#include "core/onepass.hpp"
#include "core/pass.hpp"
#include "core/record.hpp"
#include "core/state.hpp"
#include "core/templates.hpp"
#include "core/visibility.hpp"
#include "core/warp.hpp"

namespace digiteyes {

enum class Optimizer { GradientDescent, GaussNewton, LevenbergMarquardt };
enum class PassKind { Reference, OnePass };

enum class OrderKind { Kinematic, Depth };

struct TrackerConfig {
  Optimizer optimizer = Optimizer::LevenbergMarquardt;
  int iterations = 5;            // at the finest level, per frame
  int coarse_iterations = 2;     // per coarser pyramid level
  int pyramid_levels = 2;        // 1 = no pyramid; 2: one half-size level first (docs/tracking.md)
  // Working resolution: frames wider than this are tracked at half size (or
  // a quarter, ...): the LoG, the pyramid and the motion per frame in pixels
  // then stay at the scale the tracker is tuned for (docs/tracking.md:
  // full-hand at 1280x720 loses 40 frames at full size, none at half).
  // Output keypoints are in the frame's pixels. 0 = always full size.
  int max_width = 640;
  double gd_step = 0.5;          // gradient descent step (per DOF, scaled by diag(J^T J))
  double lm_lambda = 1e-2;       // initial Levenberg-Marquardt damping
  double convergence = 1e-4;     // stop when the scaled step is below this
  // Temporal prior toward the predicted state: per DOF class (palm rotation,
  // palm translation, joints), this fraction of the class's mean image
  // curvature. Keeps DOFs the image barely sees (hidden links) where the
  // motion model puts them instead of letting them wander.
  double temporal_prior = 0.02;
  // The model's joint couplings (HandModel::couplings): residual
  // (q_joint - ratio q_follows) / sigma, weighted by this fraction of the joints'
  // mean image curvature times (0.1 rad)^2; 0 = off.
  double coupling_prior = 1.0;
  // Template planes on the skin the camera sees: each link's plane is moved
  // along its z axis by this fraction of half its thickness, toward the camera
  // at initialisation (0 = planes through the bone axes, as in the report).
  double surface_offset = 1.0;
  Deformation deformation = Deformation::Perspective;
  PassKind pass = PassKind::OnePass;
  int threads = 1;               // one-pass row bands in parallel (results do not depend on it)
  PassConfig pass_config;
  FilterConfig filter;
  CaptureConfig capture;
  bool predict = true;           // constant-velocity prediction
  double predict_damping = 0.8;
  int roi_margin_px = 24;        // around the predicted hand, level 0
  bool background_template = false;  // capture I_b from the initial frame
  // Several views per link (method.md §2): when a well-tracked, mostly visible
  // link is seen from a direction more than view_step_deg from all its views,
  // a new view is captured from the current frame at the tracked state.
  // Off by default: a view captured at a slightly wrong state makes that state
  // look right, and the error then grows (docs/tracking.md, measured).
  bool template_views = false;
  double view_step_deg = 20;
  int max_views = 8;
  double view_min_visible = 0.7;
  double view_min_confidence = 0.6;
  // Loss detection: normalised correlation of image and composite, and the
  // visible fraction of the template area.
  double lost_confidence = 0.25;
  double lost_visible_fraction = 0.15;
  double regain_confidence = 0.35;
  // While lost, each frame is solved from the last good state and from the
  // last lost frame's fit; the better fit is the frame's output (flagged
  // lost) when its confidence reaches this, else the last good state.
  bool follow_when_lost = true;  // false: hold the last good state only (the earlier policy)
  double follow_min_confidence = 0.1;
  // Per-frame visibility order (method.md §6). Kinematic: the occlusion graph
  // of core/visibility, built at initialise() with the template planes where
  // the tracker put them; Depth: link template centres sorted by depth (the
  // simple order). A set order_fn overrides both (tests, experiments).
  // Finger re-search (docs/tracking.md): each frame one finger chain in turn
  // is tried at other flexions (the rest pose of its one-sided joints and
  // `finger_search_bend` of their range); a hypothesis with a lower error is
  // refined and kept. Recovers a finger stuck far from the image (curled
  // while the finger opened), which no local solver can.
  bool finger_search = true;
  double finger_search_bend = 0.6;
  int finger_search_iterations = 2;
  // Refine a hypothesis whose error is at most this fraction above the
  // solved state's (0: only one already lower). 0.02 since 2026-12-22: on 26
  // synthetic runs 340 lost frames against 464 with 0.05 (351 with 0), and
  // about 10 % fewer LM iterations per frame (docs/tracking.md item 9).
  double finger_search_slack = 0.02;
  // Every other frame, the chain whose templates matched worst in the last
  // frame (Segmentation::linkConfidence pooled over the chain) is searched
  // instead of the next in turn, when that match is under this (0 = off).
  double finger_search_worst = 0;
  // Keypoint evidence (Tracker::setEvidence, issue 17): a detector's 2D
  // keypoints as a robust term beside the template SSD in the same normal
  // equations (core/keypoint_term). keypoint_weight scales it against the
  // image term: the keypoint term's mean curvature is this fraction of the
  // SSD's (per pyramid level, fixed within the level; 0 = evidence ignored).
  double keypoint_weight = 0.3;
  double keypoint_huber_px = 8;       // Huber threshold, frame pixels
  // A keypoint that the visibility order hides (its pixel owned by another
  // link in the last frame) weighs this much: detectors invent hidden joints.
  double hidden_keypoint_factor = 1.0;
  // Finger re-search only on evidence (issue 17 item 6): with the detector's
  // keypoints for the frame, a re-search hypothesis that moves its finger's
  // keypoints farther from them (mean distance more than this many frame
  // pixels above the solved state's) is not taken, whatever the image says;
  // without evidence the re-search is the image's alone. < 0 = off.
  double search_gate_px = -1;
  OrderKind order = OrderKind::Kinematic;
  // Ambiguity policy (kinematic order): for the occlusion ambiguities whose
  // outlines overlap by at least ambiguity_min_overlap_px (level 0 pixels),
  // most overlapping first, up to max_ambiguity_trials, the alternative order
  // is evaluated at the predicted state and the order with the lower error is
  // kept (VisibilitySequence::choose) and used for the frame.
  bool resolve_ambiguities = true;
  int max_ambiguity_trials = 3;
  double ambiguity_min_overlap_px = 4;
  std::function<std::vector<int>(const HandModel&, const Camera&, const HandState&,
                                 const Eigen::VectorXd& velocity)>
      order_fn;
};

// --threads 0 (automatic): TrackerConfig::threads for this machine: as many
// row bands as cores, at most 2; 1 on a machine of 2 cores or fewer when a
// detector thread works beside the tracker all the time (the look-ahead on
// files: it then has a core to itself; docs/performance.md, session 18).
int automaticTrackerThreads(bool detector_alongside);

struct TrackTimings {
  double filter_ms = 0, order_ms = 0, pass_ms = 0, solve_ms = 0, total_ms = 0;
};

// One frame's keypoints from a detector, in the frame's pixels, in the order of
// keypointConvention() (design.md); weight 0..1 per keypoint (0 = absent).
struct KeypointEvidence {
  std::array<Eigen::Vector2d, 21> px;
  std::array<double, 21> weight{};
  double tolerance_px = 0;  // the detector's uncertainty: no pull within it (frame pixels)
  KeypointEvidence() {
    for (auto& p : px) p.setZero();
  }
  int count() const {
    int c = 0;
    for (double w : weight) c += w > 0;
    return c;
  }
};

struct TrackOutput {
  HandState state;
  bool lost = false;
  double residual = 0;     // RMS of R over the roi, LoG units
  double confidence = 0;
  int iterations = 0;
  int passes = 0;
  std::vector<int> order;  // most visible first
  Segmentation seg;        // at the final state, level 0
  std::vector<bool> keypoint_visible;  // keypointNames order
  // With evidence: how many keypoints it gave and the median distance (frame
  // px) between them and the model's at the final state (-1 without).
  int evidence_keypoints = 0;
  double evidence_px = -1;
  TrackTimings timings;
  std::vector<std::string> events;
};

class Tracker {
 public:
  Tracker(HandModel model, Camera camera, TrackerConfig cfg);
  ~Tracker();
  Tracker(Tracker&&) noexcept;
  Tracker& operator=(Tracker&&) noexcept;

  // Sets the state and captures templates from `image` at it.
  void initialise(const cv::Mat& image, const HandState& state);
  // Sets templates captured before (the state must be set too).
  void setTemplates(TemplateSet t) { templates_ = std::move(t); }
  void setState(const HandState& s);
  const TemplateSet& templates() const { return templates_; }
  const HandState& state() const { return state_; }
  const HandModel& model() const { return model_; }
  // Moves keypoint `name` (a keypointConvention name the model has) to point
  // `p` of link `link`: where this person's landmark sits (the guided
  // tracker's palm shape, core/detect/guided_tracker). Keypoints only: the
  // links, templates and state are unchanged. InputError on an unknown name or link.
  void setKeypointPoint(const std::string& name, int link, const Eigen::Vector3d& p);
  const Camera& camera() const { return camera_; }
  // The camera of the working resolution (TrackerConfig::max_width): the size
  // of the tracker's images and of its template sets.
  const Camera& workCamera() const { return work_camera_; }
  const TrackerConfig& config() const { return cfg_; }
  bool initialised() const { return !templates_.empty(); }
  // Per-link template plane offsets along z (mm), fixed at initialise().
  const std::vector<double>& planeOffsets() const { return plane_z_; }

  // Tracks one frame (8-bit BGR or gray, the camera's size; InputError otherwise).
  TrackOutput track(const cv::Mat& image);
  // Keypoint evidence for the next track() only (non-finite points are dropped).
  void setEvidence(const KeypointEvidence& e);
  // States proposed for the next track() only (e.g. the detector's fit, or
  // the solved state with one finger from it): each is tested against the
  // solved state like a finger re-search hypothesis and kept where the image
  // (and any evidence) gives it a lower error.
  void setHypotheses(std::vector<HandState> h);
  // A proposed whole state for the next track(): tested itself, and as the
  // solved state with each finger's joints taken from it (one hypothesis per finger).
  void setProposal(const HandState& p);

  // The JSON line for a result.
  FrameRecord record(const TrackOutput& out, int64_t frame, double t_s) const;

  // Error and normal equations at `state` on the current filtered frame
  // (after track() or prepare()); for tests and benchmarks.
  void prepare(const cv::Mat& image, const HandState& around);
  PassOutput evaluate(const HandState& state, int level, bool jacobian,
                      const std::vector<int>* order = nullptr) const;
  // The order at `s` (tie-breaks from the last tracked frame; does not advance
  // the frame sequence).
  std::vector<int> orderFor(const HandState& s, const Eigen::VectorXd& velocity) const;
  // The kinematic visibility sequence (null for the depth order or an order_fn).
  const VisibilitySequence* visibility() const { return vis_.get(); }
  const cv::Mat& filtered(int level) const { return log_[level]; }
  cv::Rect roi(int level) const { return roi_[level]; }

 private:
  void filterFrame(const cv::Mat& image, const HandState& around,
                   const std::vector<HandState>& also = {});
  std::vector<HandState> fingerHypotheses(const HandState& s, int chain) const;
  std::vector<int> frameOrder(const HandState& start, const Eigen::VectorXd& velocity, TrackOutput& out);
  void maybeAddViews(const HandState& s, const TrackOutput& out);
  PassInput passInput(const std::vector<LinkWarp>& warps, int level, const std::vector<int>& order,
                      const HandState& s) const;
  PassOutput runPass(const PassInput& in, bool jacobian) const;
  double passEnergy(const PassInput& in) const;  // E alone (the kernel's residual-only mode)
  // `final_pass` (optional): E and the segmentation at the returned state,
  // from the iterations' own passes where one ran there.
  HandState solveLevel(int level, HandState s, int iterations, const std::vector<int>& order,
                       TrackOutput& out, PassOutput* final_pass = nullptr);

  HandModel model_;
  Camera camera_;        // as calibrated (with distortion)
  Camera work_camera_;   // camera_ at the working resolution (with distortion)
  Camera pinhole_;       // the tracker's undistorted camera
  TrackerConfig cfg_;
  TemplateSet templates_;
  HandState state_, prev_state_, last_good_;
  HandState prior_state_;  // the frame's predicted state (temporal prior)
  bool have_prev_ = false;
  bool lost_ = false;
  HandState follow_;        // while lost: the best fit of the last frame (the second start)
  bool have_follow_ = false;
  std::vector<int> prev_order_;
  std::vector<double> plane_z_;
  std::vector<std::vector<int>> search_chains_;  // per finger chain: its one-sided (flexion) joints
  std::vector<std::vector<int>> search_chain_links_;  // per finger chain: its links
  int search_next_ = 0, search_tick_ = 0;
  Segmentation last_seg_;  // the last frame's, for the choice of chain
  // This frame's evidence: observations at level 0 (work pinhole pixels).
  std::vector<KeypointObservation> obs0_;
  std::vector<HandState> hypotheses_;    // this frame's proposed states
  std::optional<HandState> proposal_;    // this frame's proposed whole state
  std::vector<bool> last_kp_visible_;    // keypointNames order, the last frame's
  double kp_scale0_ = 0;                 // level 0's keypoint weight, this frame
  std::vector<KeypointObservation> levelObs(int level) const;
  int searchChain();  // this frame's chain to re-search
  cv::Mat undistort_x_, undistort_y_;
  cv::Mat gray_;
  std::vector<cv::Mat> pyr_, log_;
  std::vector<cv::Rect> roi_;
  std::vector<Camera> level_cams_;
  mutable std::unique_ptr<OnePassKernel> onepass_;
  mutable std::unique_ptr<VisibilitySequence> vis_;
};

// The simple visibility order of the core tracker: links by the depth of
// their template centres, nearest first.
std::vector<int> depthOrder(const HandModel& model, const HandState& s);

const char* optimizerName(Optimizer o);
Optimizer parseOptimizer(const std::string& s);  // gd|gn|lm; InputError otherwise

}  // namespace digiteyes
