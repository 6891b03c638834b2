#include "app/common.hpp"

#include <filesystem>

#include "core/error.hpp"

namespace digiteyes::app {

std::string dataPath(const std::string& relative) {
  // Installed or build-tree data: DIGITEYES_DATA overrides the compiled-in path.
  const char* env = std::getenv("DIGITEYES_DATA");
  std::filesystem::path base = env ? env : DIGITEYES_DATA_DIR;
  return (base / relative).string();
}

detect::DetectorConfig detectorConfig(const std::string& folder) {
  return folder.empty() ? detect::defaultDetectorConfig(dataPath("")) : detect::detectorConfigIn(folder);
}

std::string defaultModelPath() { return dataPath("models/full-hand.yaml"); }

HandModel loadModelForHand(const std::string& path, const std::string& hand) {
  HandModel m = loadModel(path);
  if (hand.empty()) return m;
  if (hand != "left" && hand != "right")
    throw InputError("--hand: expected 'left' or 'right', got '" + hand + "'");
  Side want = hand == "left" ? Side::Left : Side::Right;
  return want == m.side ? m : m.mirrored();
}

Camera cameraFromOptions(const std::string& camera_path, double fov_deg, int width, int height) {
  if (!camera_path.empty()) return loadCamera(camera_path);
  if (!(fov_deg > 1 && fov_deg < 179)) throw InputError("--fov: expected degrees in (1, 179)");
  return Camera::fromFov(fov_deg, width, height);
}

}  // namespace digiteyes::app
