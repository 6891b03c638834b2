// The articulated hand model: a tree of rigid links with revolute joints, loaded
// from a YAML parameter file (docs/model-format.md). Pure data plus lookups; the
// kinematics live in kinematics.hpp. Immutable after loading, so it is shared
// read-only by every thread.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace digiteyes {

enum class Side { Right, Left };

struct Joint {
  std::string name;          // DOF name, e.g. "index_mcp"
  Eigen::Vector3d axis;      // unit axis in the link frame, before this joint turns
  double min_rad = 0.0;
  double max_rad = 0.0;
  double rest_rad = 0.0;     // default value (inside the limits)
  int link = -1;             // the link this joint moves
};

struct Keypoint {
  std::string name;          // design.md's 21-point names
  Eigen::Vector3d p_link;    // position in the carrying link's frame, mm
};

// How a link's template plane sits in the link frame (method.md §2).
// Plane: the link's x-y plane, fixed to the link (the report's templates).
// Axial: the plane holds the link's long axis (+y) and turns about it to face
// the camera, like a billboard: a roughly cylindrical finger link looks the same
// when it rolls about its axis, and a fixed plane would narrow as cos(roll);
// with `template_tilt` it also tilts about its own u axis toward the camera
// when the link is foreshortened (see Link::template_tilt).
enum class TemplatePlane { Plane, Axial };

struct Link {
  std::string name;
  int parent = -1;                 // -1 for the root (palm)
  std::string chain;               // "palm", "thumb", "index", ...; the finger it belongs to
  Eigen::Vector3d anchor_mm{0, 0, 0};           // joint origin in the parent frame
  Eigen::Matrix3d parent_R_rest = Eigen::Matrix3d::Identity();  // frame at zero angles
  std::vector<int> joints;         // indices into HandModel::joints, applied in order
  double length_mm = 0;            // along +y of the link frame
  double width_base_mm = 0;        // across x, at v = 0
  double width_tip_mm = 0;         // across x, at v = length
  double thickness_mm = 0;         // along z (the renderer's solid; palm slab thickness)
  // Template boundary: closed polygon in template coordinates (u, v) = (x, y) on the
  // link's template plane z = 0, mm.
  std::vector<Eigen::Vector2d> boundary;
  TemplatePlane template_plane = TemplatePlane::Plane;  // `template: plane|axial`
  // Axial templates only: how far the plane also tilts toward the camera when
  // the link is foreshortened (`template_tilt: k`, 0..1). A link seen at angle
  // theta to its axis projects a plane through the axis as sin(theta), but a
  // rounded solid keeps about its width in view (a finger pointing at the
  // camera is a disc, not a sliver); the tilt makes the template's foreshortening
  // k + (1 - k) sin(theta) instead. 0: no tilt.
  double template_tilt = 0;
  std::vector<Keypoint> keypoints;
};

// A soft anatomical coupling between two joints (the tracker's prior): the
// angle of `joint` stays near `ratio` times the angle of `follows`, within about
// `sigma_rad` (e.g. a finger's DIP flexes with its PIP, DIP ~ 2/3 PIP).
struct JointCoupling {
  int joint = -1, follows = -1;  // indices into HandModel::joints
  double ratio = 0;
  double sigma_rad = 0;
};

class HandModel {
 public:
  std::string name;
  std::string source;              // file it came from (for messages)
  Side side = Side::Right;
  bool palm_rotation_free = true;
  bool palm_translation_free = true;
  std::vector<Link> links;         // parents come before children
  std::vector<Joint> joints;       // in DOF order
  std::vector<JointCoupling> couplings;  // optional (couplings: in the file)
  // Default palm pose (camera frame) used when an init does not give one.
  Eigen::Quaterniond default_camera_R_palm = Eigen::Quaterniond::Identity();
  Eigen::Vector3d default_camera_t_palm_mm{0, 0, 400};

  // Number of update parameters: 3 (palm rotation, if free) + 3 (palm
  // translation, if free) + one per joint.
  int numDofs() const;
  int rotationOffset() const { return palm_rotation_free ? 0 : -1; }
  int translationOffset() const { return palm_translation_free ? (palm_rotation_free ? 3 : 0) : -1; }
  int jointOffset() const { return (palm_rotation_free ? 3 : 0) + (palm_translation_free ? 3 : 0); }
  // Names of the update parameters (palm_rx.. for the local rotation update).
  std::vector<std::string> updateNames() const;

  int linkIndex(const std::string& name) const;   // -1 if absent
  int jointIndex(const std::string& name) const;  // -1 if absent
  std::vector<std::string> keypointNames() const;  // in design.md order (subset)
  // Where a keypoint lives: {link, p_link}; link -1 if absent.
  std::pair<int, Eigen::Vector3d> keypoint(const std::string& name) const;
  // True if link `ancestor` is `link` or on its path to the root.
  bool isAncestorOrSelf(int ancestor, int link) const;
  // The same model for the other hand: the palm frame is mirrored in x.
  HandModel mirrored() const;
};

// The 21 keypoint names of design.md, in their order.
const std::vector<std::string>& keypointConvention();

// Loads a model file; throws InputError naming the file, field and problem.
HandModel loadModel(const std::string& path);
// Parses model text (YAML, with or without the %YAML:1.0 header). `origin` names it.
HandModel parseModel(const std::string& text, const std::string& origin);

// loadModel, mirrored when `hand` ("left" or "right", as --hand takes it)
// names the other side; "" = as in the file. InputError on another word.
HandModel loadModelForHand(const std::string& path, const std::string& hand);

}  // namespace digiteyes
