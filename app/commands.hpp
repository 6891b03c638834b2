// Subcommands of the digiteyes executable. Each registers its options on the
// CLI11 app and returns the function to run when it is chosen; app/main.cpp wires them.
#pragma once

#include <functional>

#include <CLI/CLI.hpp>

namespace digiteyes::app {

using Run = std::function<int()>;

void addPoseCommand(CLI::App& app, Run& run);
void addDevicesCommand(CLI::App& app, Run& run);
void addTrackCommand(CLI::App& app, Run& run);
void addCalibrateCommand(CLI::App& app, Run& run);

}  // namespace digiteyes::app
