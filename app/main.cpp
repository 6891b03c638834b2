// The digiteyes executable: parses the command line and runs one subcommand.
// Bad input surfaces as InputError: printed once, exit status 2.
#include <iostream>

#include <CLI/CLI.hpp>
#include <opencv2/core/utils/logger.hpp>

#include "app/commands.hpp"
#include "core/error.hpp"

#ifndef DIGITEYES_VERSION
#define DIGITEYES_VERSION "0.0.0"
#endif

int main(int argc, char** argv) {
  // Our own messages name the file and problem; OpenCV's warnings would repeat them.
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_ERROR);
  CLI::App app{"digiteyes: layered-template articulated hand tracking (Rehg & Kanade, 1994)"};
  app.set_version_flag("--version", std::string("digiteyes ") + DIGITEYES_VERSION);
  app.require_subcommand(1);
  digiteyes::app::Run run;
  digiteyes::app::addPoseCommand(app, run);
  digiteyes::app::addDevicesCommand(app, run);
  digiteyes::app::addTrackCommand(app, run);
  digiteyes::app::addDetectCommand(app, run);
  digiteyes::app::addCalibrateCommand(app, run);
  digiteyes::app::addSynthCommand(app, run);
  digiteyes::app::addEvalCommand(app, run);
  digiteyes::app::addMetagraphCommand(app, run);
#ifdef DIGITEYES_HAVE_UI
  digiteyes::app::addLiveCommand(app, run);
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return run ? run() : 0;
  } catch (const digiteyes::InputError& e) {
    std::cerr << "digiteyes: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "digiteyes: internal error: " << e.what() << "\n";
    return 3;
  }
}
