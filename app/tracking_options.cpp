#include "app/tracking_options.hpp"

#include <charconv>

#include "app/common.hpp"
#include "core/error.hpp"
#include "core/session/session_parts.hpp"
#include "core/visibility.hpp"

namespace digiteyes::app {

int TrackingOptions::detectEvery() const {
  (void)detectorWaitMs(false);  // InputError on a bad --detector-wait
  if (!(evidence_tolerance >= 0 && evidence_tolerance <= 1)) throw InputError("--evidence-tolerance: expected 0..1");
  if (!(evidence_bias_rate >= 0 && evidence_bias_rate <= 1)) throw InputError("--evidence-bias-rate: expected 0..1");
  if (detect_every < 0 || detect_every > 1000)
    throw InputError("--detect-every: expected 0..1000 frames, got " + std::to_string(detect_every));
  return detect_every;
}

int TrackingOptions::detectorWaitMs(bool live) const {
  if (detector_wait.empty()) return live ? session::kWaitWithinFramePeriod : 1000;
  if (detector_wait == "frame") return session::kWaitWithinFramePeriod;
  int ms = -1;
  const char* end = detector_wait.data() + detector_wait.size();
  const auto [p, ec] = std::from_chars(detector_wait.data(), end, ms);
  if (ec != std::errc() || p != end || ms < 0 || ms > 10000) throw InputError("--detector-wait: expected 0..10000 ms or frame, got '" + detector_wait + "'");
  return ms;
}

bool TrackingOptions::detectorOn() const {
  if (detector == "on") return true;
  if (detector == "off") return false;
  throw InputError("--detector: expected on or off, got '" + detector + "'");
}

double TrackingOptions::poseStartTrust() const {
  if (evidence == "auto") return 0;
  if (evidence == "on") return 1;
  if (evidence == "judge") return -1;
  throw InputError("--evidence: expected auto, on or judge, got '" + evidence + "'");
}

void TrackingOptions::applyGuide(detect::GuideConfig& g) const {
  g.tolerance = evidence_tolerance;
  g.bias_rate = evidence_bias_rate;
  g.fit_palm_at_start = fit_palm;
  g.ik.select_within = fit_select_within;
  g.max_fit_share = max_fit_share;
  g.start_presence = start_presence;
  g.side_window = side_window;
  g.recrop_depth_ratio = recrop_depth_ratio;
  g.propose = propose;
  g.pose_start_trust = poseStartTrust();  // InputError unless auto|on|judge
  g.trust_frames = trust_frames;
  g.shape_rate = shape_rate;
  g.shape_fingers = shape_fingers;
  g.finger_disagreement = finger_disagreement;
  g.min_side_probability = min_side_probability;
  g.refresh_agreement = refresh_agreement;
  g.refresh_match = refresh_match;
}

void TrackingOptions::add(CLI::App& c) {
  c.add_option("--detector", detector,
               "on: the hand detector starts the tracker when no pose is given and restarts it when it is lost; "
               "off: the pure layered-template method")
      ->capture_default_str();
  c.add_option("--detect-every", detect_every,
               "With the detector on: its keypoints enter the tracker's equations on every N-th frame (0: only "
               "to start and to re-acquire)")
      ->capture_default_str();
  c.add_option("--keypoint-weight", keypoint_weight,
               "Weight of the detector's keypoints against the template SSD (fraction of its curvature; 0 = off)")
      ->capture_default_str();
  c.add_option("--hidden-keypoint-factor", hidden_keypoint_factor,
               "Weight factor of a detector keypoint that the visibility order hides (1 = as visible)")
      ->capture_default_str();
  c.add_option("--detector-wait", detector_wait,
               "With --detect-every: how long (ms) the tracker waits for the detection of the frame it tracks "
               "before it uses an older one; 0: never waits; frame: as long as the frame periods of a "
               "--detect-every cycle leave after the tracker's own time on its frames, so that it keeps the "
               "camera's rate (the default for cameras and --realtime); default for files 1000, so that a "
               "file gives the same output on every run");
  c.add_flag("--propose", propose,
             "With --detect-every: the model fitted to each detection is proposed to the tracker (whole and per "
             "finger) and taken only where the templates give it a lower error");
  c.add_flag("--fit-palm", fit_palm,
             "Starting from the detector: also fit the palm (wrist point, finger anchors) to its keypoints "
             "(off: on asl-hand the detector's wrist is 17 px from MediaPipe's reference, the model's 3; "
             "docs/detection.md)");
  c.add_option("--fit-select-within", fit_select_within,
               "Fitting the model to a detection from scratch (start, re-acquisition): of the solutions whose RMS "
               "is within this fraction of the lowest, the one with the joints nearest rest (0: the lowest RMS)")
      ->check(numberIn(0, 10, "a fraction in 0..10", false))
      ->capture_default_str();
  c.add_option("--max-fit-share", max_fit_share,
               "A fit to a detection starts or restarts the tracker only when its RMS is at most this share of the "
               "detected hand's size (the diagonal of its keypoints' box); 0: any fit")
      ->check(numberIn(0, 1, "a share in 0..1", false))
      ->capture_default_str();
  c.add_option("--start-presence", start_presence,
               "A detection starts or re-acquires the tracker only when the landmark network's presence is at "
               "least this (weaker ones are still evidence)")
      ->check(numberIn(0, 1, "a presence in 0..1", false))
      ->capture_default_str();
  c.add_option("--recrop-depth-ratio", recrop_depth_ratio,
               "A re-acquisition whose fit puts the hand more than this many times as far as it was last tracked "
               "well is read again on the crop where it was (a landmark crop shrunk onto the palm reads a hand of "
               "half the size); 0: never")
      ->check(zeroOrRatio(10))
      ->capture_default_str();
  c.add_option("--side-window", side_window,
               "After a start from the detector: when within this many frames its detections mostly read the "
               "other hand, restart as that hand (0: never)")
      ->check(CLI::Range(0, 100000))
      ->capture_default_str();
  c.add_option("--evidence-tolerance", evidence_tolerance,
               "No pull from a detector keypoint within this fraction of the detector's crop size")
      ->capture_default_str();
  c.add_option("--evidence-bias-rate", evidence_bias_rate,
               "Rate of the running mean of the detector's offsets from the trusted model (0 = no correction)")
      ->capture_default_str();
  c.add_option("--evidence", evidence,
               "With --detect-every: auto: the detector's keypoints are evidence when it started the track, "
               "none after a given pose (--init, a folder's truth); on: always; judge: after a given pose, as far "
               "as they agree with the first --trust-frames frames' track")
      ->capture_default_str();
  c.add_option("--trust-frames", trust_frames, "--evidence judge: frames the detector is judged on")
      ->capture_default_str()
      ->check(numberIn(0, 1000, "0..1000 frames", true));
  c.add_option("--shape-rate", shape_rate,
               "With a trusted detector: rate at which the palm's keypoints (wrist, thumb CMC, MCPs) move to where "
               "it puts them on this hand (0: the model's points)")
      ->capture_default_str()
      ->check(numberIn(0, 1, "a rate in 0..1", false));
  c.add_flag("--shape-fingers", shape_fingers, "With --shape-rate: the fingers' keypoints too (experiment)");
  c.add_option("--finger-disagreement", finger_disagreement,
               "With a trusted detector: a finger farther than this (hand sizes, median of its keypoints) from "
               "the frame's detection is re-fitted to it, or reported (links' detector_agrees); the palm that far "
               "off makes the frame lost (0: off)")
      ->capture_default_str()
      ->check(numberIn(0, 10, "0..10 hand sizes", false));
  c.add_option("--min-handedness", min_side_probability,
               "A detection whose handedness gives the tracked hand's side less than this probability reads its "
               "mirror image: not used as evidence, nor to re-acquire (0: every detection is used)")
      ->capture_default_str()
      ->check(numberIn(0, 1, "a probability in 0..1", false));
  c.add_option("--refresh-agreement", refresh_agreement,
               "With a trusted detector: a palm or finger within this many hand sizes of its keypoints whose "
               "templates match below --refresh-match gets its templates recaptured (0: never)")
      ->capture_default_str()
      ->check(numberIn(0, 1, "0..1 hand sizes", false));
  c.add_option("--refresh-match", refresh_match, "See --refresh-agreement: the template match below which")
      ->capture_default_str()
      ->check(numberIn(-1, 1, "a correlation in -1..1", false));
  c.add_option("--detector-models", detector_models,
               "The hand detector's networks for starts and re-acquisitions: full or lite (MediaPipe Hands' "
               "2022 landmark networks, shipped), 2020 (the default, data/models/mediapipe-hands), or a folder "
               "holding palm_detection.onnx and hand_landmark.onnx");
  c.add_option("--evidence-models", evidence_models,
               "The networks whose keypoints are evidence (--detect-every; the detector thread): as "
               "--detector-models, or same (its networks). Default: full with the default --detector-models, "
               "else same");
  c.add_flag("--detector-flip", detector_flip, kDetectorFlipHelp);
  c.add_option("--optimizer", optimizer, "gd (the report's gradient descent), gn or lm")->capture_default_str();
  c.add_option("--iterations", iterations, "Iterations per frame at full resolution (default: gd 2, gn/lm 5)")
      ->check(numberIn(1, 100, "1..100 iterations", true));
  c.add_option("--pyramid", pyramid, "Pyramid levels, coarse to fine (1 = none)")->capture_default_str();
  c.add_option("--max-width", max_width,
               "Track frames wider than this at half size (or a quarter...): the scale the tracker is tuned "
               "for; keypoints stay in the frame's pixels (0 = full size)")
      ->capture_default_str();
  c.add_option("--deformation", deformation, "affine (the report's) or perspective")->capture_default_str();
  c.add_option("--pass", pass, "reference (list-priority) or onepass (scan-line)")->capture_default_str();
  c.add_option("--threads", threads,
               "Threads of the one-pass kernel's row bands (results do not depend on it; 0 = 2 where the "
               "machine has 2 or more cores, else 1; `track` on a file of a 2-core machine: 1 while the "
               "detector thread looks ahead)")
      ->capture_default_str();
  c.add_flag("--no-boundary", no_boundary, "Drop the occlusion-boundary term (ablation)");
  c.add_flag("--no-windows", no_windows, "No window functions: every template fully visible (ablation)");
  c.add_option("--huber", huber, "Huber threshold on residuals, LoG units (0 = plain SSD)");
  c.add_option("--log-size", log_size, "LoG kernel size (odd)")->capture_default_str();
  c.add_option("--log-sigma", log_sigma, "LoG sigma, px")->capture_default_str();
  c.add_option("--gd-step", gd_step, "Gradient-descent step")->capture_default_str();
  c.add_flag("--background", background, "Capture a background template from the first frame");
  c.add_flag("--views", views,
             "Capture more template views while tracking (off by default: a view taken at a slightly wrong "
             "state confirms that state; docs/tracking.md)");
  c.add_flag("--no-views", no_views, "One template view per link (the default; kept for old command lines)");
  c.add_flag("--no-finger-search", no_finger_search,
             "No finger re-search (each frame one finger tried open and bent; ablation)");
  c.add_option("--finger-search-slack", finger_search_slack,
               "Refine a re-search hypothesis whose error is at most this fraction above the solved state's "
               "(0: only one already lower)")
      ->capture_default_str();
  c.add_option("--search-gate", search_gate_px,
               "Finger re-search only on evidence: with the detector's keypoints (--detect-every), a hypothesis "
               "that moves its finger's keypoints more than this many px farther from them is refused (-1 = off)")
      ->capture_default_str();
  c.add_option("--prior", prior, "Temporal prior weight (fraction of the image curvature; 0 = off)")->capture_default_str();
  c.add_option("--coupling", coupling,
               "Weight of the model's joint couplings (e.g. DIP ~ 2/3 PIP; 0 = off)")->capture_default_str();
  c.add_option("--order", order, "Visibility order: kinematic or depth")->capture_default_str();
  c.add_option("--ambiguity", ambiguity,
               "Occlusion ambiguities (kinematic order): error (evaluate both orders, keep the lower error) or "
               "graph (the graph's tie-break)")
      ->capture_default_str();
}

TrackerConfig TrackingOptions::config() const {
  TrackerConfig cfg;
  cfg.optimizer = parseOptimizer(optimizer);
  cfg.iterations = iterations > 0 ? iterations : (cfg.optimizer == Optimizer::GradientDescent ? 2 : 5);
  if (iterations != -1 && (iterations < 1 || iterations > 100))
    throw InputError("--iterations: expected 1..100, got " + std::to_string(iterations));
  if (pyramid < 1 || pyramid > 5) throw InputError("--pyramid: expected 1..5 levels");
  cfg.pyramid_levels = pyramid;
  if (max_width != 0 && (max_width < 64 || max_width > 100000))
    throw InputError("--max-width: expected 0 (full size) or 64..100000 px");
  cfg.max_width = max_width;
  if (deformation == "affine") cfg.deformation = Deformation::Affine;
  else if (deformation == "perspective") cfg.deformation = Deformation::Perspective;
  else throw InputError("--deformation: expected affine or perspective, got '" + deformation + "'");
  if (pass == "reference") cfg.pass = PassKind::Reference;
  else if (pass == "onepass") cfg.pass = PassKind::OnePass;
  else throw InputError("--pass: expected reference or onepass, got '" + pass + "'");
  if (threads < 0 || threads > 64) throw InputError("--threads: expected 0 (automatic) or 1..64");
  cfg.threads = threads > 0 ? threads : automaticTrackerThreads(false);
  cfg.pass_config.boundary_term = !no_boundary;
  cfg.pass_config.windows = !no_windows;
  if (!(huber >= 0 && huber <= 1e6)) throw InputError("--huber: expected 0..1e6 LoG units");
  cfg.pass_config.huber_k = huber;
  if (log_size < 3 || log_size % 2 == 0 || log_size > 61) throw InputError("--log-size: expected an odd size 3..61");
  if (!(log_sigma > 0.3 && log_sigma < 20)) throw InputError("--log-sigma: expected 0.3..20");
  cfg.filter.ksize = log_size;
  cfg.filter.sigma = log_sigma;
  if (!(gd_step > 0 && gd_step <= 2)) throw InputError("--gd-step: expected (0, 2]");
  cfg.gd_step = gd_step;
  cfg.background_template = background;
  if (views && no_views) throw InputError("--views and --no-views: give one of them");
  cfg.template_views = views;
  cfg.finger_search = !no_finger_search;
  if (!(finger_search_slack >= 0 && finger_search_slack <= 1)) throw InputError("--finger-search-slack: expected 0..1");
  cfg.finger_search_slack = finger_search_slack;
  if (!(search_gate_px >= -1 && search_gate_px <= 1000))
    throw InputError("--search-gate: expected -1 (off) or 0..1000 px");
  cfg.search_gate_px = search_gate_px;
  if (!(prior >= 0 && prior <= 10)) throw InputError("--prior: expected 0..10");
  cfg.temporal_prior = prior;
  if (!(coupling >= 0 && coupling <= 100)) throw InputError("--coupling: expected 0..100");
  cfg.coupling_prior = coupling;
  if (!(keypoint_weight >= 0 && keypoint_weight <= 1000)) throw InputError("--keypoint-weight: expected 0..1000");
  cfg.keypoint_weight = keypoint_weight;
  if (!(hidden_keypoint_factor >= 0 && hidden_keypoint_factor <= 1))
    throw InputError("--hidden-keypoint-factor: expected 0..1");
  cfg.hidden_keypoint_factor = hidden_keypoint_factor;
  if (order != "kinematic" && order != "depth") throw InputError("--order: expected kinematic or depth");
  if (ambiguity != "error" && ambiguity != "graph")
    throw InputError("--ambiguity: expected error or graph, got '" + ambiguity + "'");
  cfg.resolve_ambiguities = ambiguity == "error";
  return cfg;
}

void TrackingOptions::applyOrder(TrackerConfig& cfg, const HandModel& model) const {
  // kinematic: the visibility order derived from the kinematics (core/visibility);
  // depth: link template centres sorted by depth (the simple order).
  // The tracker builds the kinematic order itself at initialise(), with its
  // template plane offsets (TrackerConfig::order).
  (void)model;
  cfg.order = order == "depth" ? OrderKind::Depth : OrderKind::Kinematic;
}

}  // namespace digiteyes::app
