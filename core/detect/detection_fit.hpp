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

// The model fitted to the detection's 2D keypoints (the model's hand size
// gives the depth). `start` (optional) seeds the fit.
IkResult fitDetection(const HandModel& model, const Camera& cam, const HandDetection& d,
                      const HandState* start = nullptr, const IkOptions& opt = {});

}  // namespace digiteyes::detect
