// From a detection to the tracker's world: the detector's 21 keypoints by the
// design.md names, a sanity check (found, finite, in the frame), the hand side
// from the network's handedness, and the model fitted to the keypoints (2D
// inverse kinematics, core/ik) for automatic initialisation, re-acquisition
// and `digiteyes detect`'s per-frame 3D fit. Pure functions; any thread.
#pragma once

#include <map>
#include <string>

#include <Eigen/Core>

#include "core/camera.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/ik.hpp"
#include "core/model.hpp"
#include "core/record.hpp"

namespace digiteyes::detect {

// The 21 keypoints by name (keypointConvention order).
std::map<std::string, Eigen::Vector2d> keypointMap(const HandDetection& d);

// Why a detection cannot be used, or "" when it can: not found, a non-finite
// keypoint, or keypoints far outside the frame (more than `margin` of the
// frame's size beyond its border: the crop then covers no hand).
std::string unusableReason(const HandDetection& d, int width, int height, double margin = 0.25);

// A detection on a width x height frame as a line of `digiteyes detect`'s
// output (no fit): lost unless usable, ms, presence, handedness, palm_ms,
// landmark_ms, the palm detector's event, "ignored: WHY" for a hand that is
// not usable, and the 21 keypoints2d when usable. frame and t stay 0.
FrameRecord detectionRecord(const HandDetection& d, int width, int height);

// The model for the detected hand: `model` as it is when `keep_side` (the
// user said --hand), else mirrored when its side differs from the
// detection's handedness.
HandModel modelForDetection(const HandModel& model, const HandDetection& d, bool keep_side);

// How far the model's fit to a detection is off, as a share of the detected
// hand's size (the diagonal of its 21 keypoints' bounding box): `rms` px over
// that diagonal; 0 when the detection has no extent.
double fitShare(const HandDetection& d, double rms);
// "" when a fit of RMS `rms` px may start (or restart) the tracker: its share
// of the hand's size (fitShare) is at most `max_share` (0 = any fit); else
// why not, with both figures. A model that cannot take the detected hand's
// shape (two fingers where the detector reads five, a fixed palm turned
// away) leaves such a fit; the track it starts is wrong from its first frame.
std::string fitRefusal(const HandDetection& d, double rms, double max_share);

// "" when the detection may start the tracker: not found (the fit says so
// itself), or its presence at least `min_presence`; else "a doubtful hand
// (presence P; a start needs M)".
std::string doubtfulStart(const HandDetection& d, double min_presence);

// The model fitted to the detection's 2D keypoints (the model's hand size
// gives the depth). `start` (optional) seeds the fit.
IkResult fitDetection(const HandModel& model, const Camera& cam, const HandDetection& d,
                      const HandState* start = nullptr, const IkOptions& opt = {});

}  // namespace digiteyes::detect
