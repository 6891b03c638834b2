// Shared option handling for the subcommands: model and camera loading with
// --hand and --fov, data-folder defaults.
#pragma once

#include <optional>
#include <string>

#include "core/camera.hpp"
#include "core/model.hpp"

namespace digiteyes::app {

std::string dataPath(const std::string& relative);  // the shipped data folder
std::string defaultModelPath();
// Loads the model and mirrors it when `hand` names the other side ("" = as in file).
HandModel loadModelForHand(const std::string& path, const std::string& hand);
// From --camera, or from --fov and an image size when no file is given.
Camera cameraFromOptions(const std::string& camera_path, double fov_deg, int width, int height);

}  // namespace digiteyes::app
