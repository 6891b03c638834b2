// The initial-pose file (--init): {"state": {DOF: value}}, {"keypoints3d":
// {name: [x, y, z]}} (mm, camera frame) or {"keypoints2d": {name: [x, y]}} (px).
#pragma once

#include <map>
#include <string>

#include <Eigen/Core>

namespace digiteyes {

struct InitSpec {
  std::string origin;
  std::map<std::string, double> state;
  std::map<std::string, Eigen::Vector3d> keypoints3d;
  std::map<std::string, Eigen::Vector2d> keypoints2d;
  bool hasState() const { return !state.empty(); }
};

// Throws InputError naming the file, the field and what is wrong.
InitSpec parseInit(const std::string& text, const std::string& origin);
InitSpec loadInit(const std::string& path);

}  // namespace digiteyes
