// Click-drag initialisation: the pose the user is aligning with the frozen
// frame, and what each mouse gesture does to it (in image pixels of the
// pinhole camera the tracker uses):
//   left-drag on the palm (or anywhere off the fingers)  move the hand in the
//       image plane: the grabbed palm point follows the cursor at its depth;
//   left-drag on a finger joint, tip or phalanx  bend that finger: 2D inverse
//       kinematics on the grabbed point through the kinematic Jacobian, with
//       joint limits (core's dragPoint, the solver of --init keypoints2d);
//   scroll  change the distance (the palm centre keeps its pixel);
//   right-drag  rotate about the image axes through the palm centre;
//       with shift, roll about the viewing axis.
// Palm rotation may be set here even for a model whose rotation the tracker
// holds fixed (the two-finger model): initialisation is where it comes from.
//
// Thread: main (ui). It changes only its own pose; the app sends that pose to
// the tracker thread as a command. No GL.
#pragma once

#include <string>

#include <Eigen/Core>

#include "core/camera.hpp"
#include "core/model.hpp"
#include "core/state.hpp"
#include "core/warp.hpp"

namespace digiteyes::ui {

enum class DragKind { kNone, kMovePalm, kBendFinger, kRotate, kRoll };
const char* dragKindName(DragKind k);

// What a press at a pixel would grab.
struct Pick {
  DragKind kind = DragKind::kNone;
  int link = -1;                    // the link carrying the grabbed point
  Eigen::Vector3d p_link{0, 0, 0};  // the grabbed point, link frame, mm
  int keypoint = -1;                // model.keypointNames() index, or -1
  std::string what;                 // "index_finger_tip", "index_middle", "palm"
};

struct InitEditorConfig {
  double keypoint_pick_px = 10;  // a press this close to a keypoint grabs it
  double rotate_deg_per_px = 0.5;
  double distance_step = 0.04;  // fraction of the distance per scroll step
  double min_distance_mm = 80;
};

class InitEditor {
 public:
  // `camera` is the pinhole camera of the displayed image (distortion ignored).
  InitEditor(const HandModel& model, const Camera& camera, const HandState& start,
             InitEditorConfig cfg = {});

  const HandState& state() const { return state_; }
  void setState(const HandState& s);
  // Resets to the pose given at construction (or by setStart).
  void reset() { setState(start_); }
  void setStart(const HandState& s) { start_ = s; }

  Pick pickAt(const Eigen::Vector2d& px) const;
  // button: 0 left, 1 right. Returns what was grabbed (kNone: nothing).
  Pick press(int button, const Eigen::Vector2d& px, bool shift);
  // Returns true when the pose changed.
  bool move(const Eigen::Vector2d& px);
  void release();
  bool scroll(double steps);
  bool dragging() const { return drag_.kind != DragKind::kNone; }
  const Pick& drag() const { return drag_; }
  // Rotation by the given angles about the camera's axes through the palm centre.
  void rotateCamera(double yaw_rad, double pitch_rad, double roll_rad);

 private:
  Eigen::Vector3d palmCentreCamera(const HandState& s) const;

  const HandModel& model_;
  Camera camera_;
  InitEditorConfig cfg_;
  HandState state_, start_;
  Pick drag_;
  Eigen::Vector2d last_px_{0, 0};
  Eigen::Vector3d grab_camera_{0, 0, 0};  // palm drag: grabbed point at press, camera frame
  Eigen::Vector2d grab_px_{0, 0};
  Eigen::Vector3d grab_t_{0, 0, 0};  // palm translation at press
};

}  // namespace digiteyes::ui
