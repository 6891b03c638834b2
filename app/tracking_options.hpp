// Tracker options shared by `track` and `live`: registered on a CLI11
// subcommand, turned into a TrackerConfig.
#pragma once

#include <string>

#include <CLI/CLI.hpp>

#include "core/detect/guided_tracker.hpp"
#include "core/tracker.hpp"

namespace digiteyes::app {

struct TrackingOptions {
  std::string optimizer = "lm";
  int iterations = -1;  // -1: the optimizer's default (gd 2, as the report; gn/lm 5)
  int pyramid = 2;
  int max_width = 640;
  std::string deformation = "perspective";
  std::string pass = "onepass";
  int threads = 0;  // one-pass kernel row bands (TrackerConfig::threads); 0 = min(2, cores)
  bool no_boundary = false;
  bool no_windows = false;
  double huber = 0;
  int log_size = 13;
  double log_sigma = 2.0;
  double gd_step = 0.5;
  bool background = false;
  std::string order = "kinematic";
  std::string ambiguity = "error";
  bool views = false;
  bool no_views = false;
  bool no_finger_search = false;
  double finger_search_slack = TrackerConfig{}.finger_search_slack;
  double search_gate_px = TrackerConfig{}.search_gate_px;  // finger re-search gated by the detector's keypoints
  double prior = 0.02;
  double coupling = 1.0;
  std::string detector = "on";  // the hand detector (core/detect): start, re-acquire; off = the pure method

  std::string detector_models;  // folder of palm_detection.onnx and hand_landmark.onnx ("" = shipped)
  std::string evidence_models;  // --evidence-models ("" = detect::evidenceNetworks' default)
  bool detector_flip = false;   // --detector-flip: DetectorConfig::flip_average
  // Keypoint evidence on every N-th frame (from the detector thread); 0 = the
  // detector only starts and re-acquires. Whether it is used after a given
  // pose is --evidence's (docs/detection.md, "Keypoint evidence").
  int detect_every = 2;
  double keypoint_weight = TrackerConfig{}.keypoint_weight;
  double hidden_keypoint_factor = TrackerConfig{}.hidden_keypoint_factor;
  std::string detector_wait;      // --detector-wait: MS or "frame"; "": detectorWaitMs's choice
  bool fit_palm = false;          // detect::GuideConfig::fit_palm_at_start
  double fit_select_within = IkOptions{}.select_within;  // detect::GuideConfig::ik.select_within
  double max_fit_share = detect::GuideConfig{}.max_fit_share;
  double start_presence = detect::GuideConfig{}.start_presence;
  int side_window = detect::GuideConfig{}.side_window;
  double recrop_depth_ratio = detect::GuideConfig{}.recrop_depth_ratio;
  bool propose = false;           // detect::GuideConfig::propose
  double evidence_tolerance = 0;  // detect::GuideConfig::tolerance
  double evidence_bias_rate = 0;  // detect::GuideConfig::bias_rate
  // auto: evidence when the detector started the track, none after a given
  // pose; on: always; judge: after a given pose, as far as the detector agrees
  // with the first frames' track (detect::GuideConfig::pose_start_trust).
  std::string evidence = "auto";
  int trust_frames = detect::GuideConfig{}.trust_frames;  // detect::GuideConfig::trust_frames
  double shape_rate = detect::GuideConfig{}.shape_rate;
  bool shape_fingers = false;   // detect::GuideConfig::shape_rate
  double finger_disagreement = detect::GuideConfig{}.finger_disagreement;
  double min_side_probability = detect::GuideConfig{}.min_side_probability;
  double refresh_agreement = detect::GuideConfig{}.refresh_agreement;
  double refresh_match = detect::GuideConfig{}.refresh_match;
  int detectEvery() const;      // throws InputError outside 0..1000
  // --detector-wait in ms (session::kWaitWithinFramePeriod for "frame"), or
  // when not given: "frame" for live sources (what the camera's frame period
  // leaves after the tracker's own time: the tracker keeps the camera's rate),
  // 1000 ms for files (each frame's own detection: the same output on every
  // run, at the detector's rate or the tracker's, the slower). InputError on
  // anything else than 0..10000 or "frame".
  int detectorWaitMs(bool live) const;

  bool detectorOn() const;  // throws InputError unless on|off
  double poseStartTrust() const;  // --evidence as detect::GuideConfig::pose_start_trust; InputError otherwise
  // The guided tracker's options (evidence, trust, shape, disagreement,
  // refresh) into `g`, as track, detect and live all use them; InputError on
  // a bad --evidence.
  void applyGuide(detect::GuideConfig& g) const;

  void add(CLI::App& c);
  TrackerConfig config() const;  // throws InputError on bad values
  // Sets the per-frame visibility order function for `model` (--order).
  void applyOrder(TrackerConfig& cfg, const HandModel& model) const;
};

}  // namespace digiteyes::app
