# app: the digiteyes executable; command-line parsing and wiring only.
add_executable(digiteyes
  main.cpp
  common.cpp
  cmd_pose.cpp
  cmd_devices.cpp
  pipeline.cpp
  cmd_track.cpp
  tracking_options.cpp
  calibration.cpp
  cmd_calibrate.cpp
)
target_link_libraries(digiteyes PRIVATE digiteyes_core digiteyes_capture CLI11::CLI11)
# Calibration (calibration.cpp) is the one user of calib3d; core may not link it.
target_link_libraries(digiteyes PRIVATE opencv_calib3d opencv_videoio)
target_compile_definitions(digiteyes PRIVATE DIGITEYES_VERSION="${PROJECT_VERSION}"
  DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}")
digiteyes_warnings(digiteyes)
