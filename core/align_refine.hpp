// core/align_refine: snaps a rough, hand-given alignment of the model onto the
// hand in one frame, from the image alone, before the templates are captured
// (a drag 20 px / 15 degrees off would otherwise give templates of the wrong
// pixels, and the track stays off).
//
// The score is the usual one of model-based hand fitting (Stenger et al.): a
// silhouette term and an edge term. A colour model of the hand is learnt from
// the frame under the rough model (inside its projected template outlines,
// eroded) against a band around it; each pixel gets the log ratio of the two
// colour likelihoods, and a pose scores the sum of that ratio over the
// model's silhouette (the union of its links' outlines, core/warp's
// computeWarps) plus a chamfer term: how near the silhouette's outline lies
// to the frame's edges (Canny, distance transform). A derivative-free
// coordinate search, coarse to fine, moves the palm in the image (translation,
// rotation about the viewing axis, scale as depth) and then the joints finger
// by finger within their limits; the colour model is then learnt again at
// the pose found and the search repeated.
//
// Guarded: the refined pose is taken only when the score improves clearly,
// the hand model separates the colours under it from those around it (a
// model over empty background does not), and the palm moved at most
// max_move_px and turned at most max_rotation_deg; otherwise the rough pose
// is kept and the report says why.
//
// A pure function: no state, any thread. OpenCV and Eigen only.
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "core/camera.hpp"
#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes {

struct RefineConfig {
  double max_move_px = 60;         // the palm centre's largest move in the image
  double max_rotation_deg = 35;    // the largest turn about the viewing axis
  double max_scale_change = 0.25;  // the palm's image size within 1 -+ this
  bool joints = true;              // also the joints, finger by finger (else the palm only)
  // The joints' prior: a change of d rad costs joint_prior * d^2 per pixel of
  // the rough silhouette (the score's unit).
  double joint_prior = 2.0;
  int rounds = 2;            // colour model learnt again at the pose found, this many times in all
  double edge_weight = 1.0;  // the chamfer term against the silhouette term (0: colours only)
  // Accepted when the score (per pixel of the rough silhouette) gains at least
  // this much and the colours under the model separate from those around it by
  // at least min_contrast (0..1).
  double min_gain = 0.25;
  double min_contrast = 0.35;
};

struct RefineReport {
  bool accepted = false;
  // Refused only because the search found no clear gain: the hand is under
  // the model already (the pose given is kept, which is fine).
  bool already_aligned = false;
  std::string reason;          // why it was refused (empty when accepted)
  double moved_px = 0;         // the palm centre's move in the image (candidate)
  double max_keypoint_px = 0;  // the largest keypoint move (candidate)
  double rotated_deg = 0;      // the turn about the viewing axis (candidate)
  double scale = 1;            // the palm's image-size ratio (candidate)
  double score_before = 0,
         score_after = 0;  // per pixel of the rough silhouette, the last colour model
  double contrast = 0;     // how well the colours under the candidate separate (0..1)
  int evaluations = 0;
  double ms = 0;
  // One line for a HUD or a log: what it did, or why not.
  std::string summary() const;
};

struct RefineResult {
  HandState state;      // the refined pose when accepted, else the rough one
  HandState candidate;  // the search's best pose, accepted or not
  RefineReport report;
};

// Refines `rough` on `bgr` (8-bit BGR, or grey, the camera's size; undistorted
// like the tracker's images: the pinhole part of `camera` is used). Throws
// InputError naming what is wrong for an empty image, another type or size,
// or a state that does not fit the model or is not finite.
RefineResult refineAlignment(const HandModel& model, const Camera& camera, const cv::Mat& bgr,
                             const HandState& rough, const RefineConfig& cfg = {});

}  // namespace digiteyes
