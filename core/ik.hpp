// Fitting the model to keypoints (inverse kinematics): to 3D keypoints (mm,
// camera frame) and to 2D keypoints (px, by reprojection with the model's hand
// size). Damped Gauss-Newton with joint limits; palm pose started from the
// rigid palm keypoints (wrist, MCPs, thumb CMC). Also used by click-drag
// initialisation (drag a point to a pixel).
#pragma once

#include <map>
#include <string>

#include "core/camera.hpp"
#include "core/init.hpp"
#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes {

struct IkOptions {
  int iterations = 60;
  double prior_weight = 1e-3;  // pull of the joints toward rest, keeps unobserved DOFs sane
  // 2D, from scratch (no start given): which of the starts' solutions is
  // kept: the least bent (joints nearest rest) of those whose RMS is at most
  // 1 + select_within times the lowest (0 = the lowest RMS). Measured
  // (docs/detection.md "Which fit a start takes").
  double select_within = 0.1;
  // 2D, from scratch: the starts are solved on this many threads (the same
  // result on any number; 1 = the caller's thread only).
  int threads = 2;
  bool fit_shape = false;      // 3D only: scale link lengths to the observed bones
  // The person's palm: move the rigid palm keypoints (the wrist point, the
  // finger anchors that carry the MCP and thumb CMC keypoints) to where the
  // keypoints put them in the fitted palm frame (at most palm_max_move_mm
  // each), then fit again; palm_rounds times. 2D keypoints: along the ray
  // through the keypoint, on the plane through the point parallel to the palm.
  bool fit_palm = false;
  int palm_rounds = 2;
  double palm_max_move_mm = 15;
};

struct IkResult {
  HandState state;
  HandModel model;        // the model used (mirrored or shape-fitted copy)
  double rms = 0;         // mm (3D) or px (2D)
  bool ok = false;
};

IkResult fitKeypoints3d(const HandModel& model, const std::map<std::string, Eigen::Vector3d>& kp,
                        const IkOptions& opt = {});
IkResult fitKeypoints2d(const HandModel& model, const Camera& cam,
                        const std::map<std::string, Eigen::Vector2d>& kp, const IkOptions& opt = {},
                        const HandState* start = nullptr);

// The model with its rigid palm keypoints moved to `observed` (camera frame,
// mm; by keypoint name) in the palm frame of `s`, each by at most max_move_mm.
// The palm keypoints: those on the palm link, and those at the origin of a
// link whose parent is the palm (its anchor moves, and the chain with it).
HandModel movePalmPoints(const HandModel& model, const HandState& s,
                         const std::map<std::string, Eigen::Vector3d>& observed, double max_move_mm);

// Drag target: pull point p_link on `link` to pixel `target`, keeping the rest
// near `start` (the click-drag solver).
HandState dragPoint(const HandModel& model, const Camera& cam, const HandState& start, int link,
                    const Eigen::Vector3d& p_link, const Eigen::Vector2d& target, bool palm_only);

// State from an init file: state as given, or fitted to the keypoints. With
// try_both_hands, the fit is run for the model and its mirror and the better
// one is kept (the returned model says which).
IkResult initialState(const HandModel& model, const Camera& cam, const InitSpec& init,
                      bool try_both_hands = false, const IkOptions& opt = {});

}  // namespace digiteyes
