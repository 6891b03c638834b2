# core: the tracker library (digiteyes_core): the model, kinematics, camera,
# templates, warps, visibility, passes, solver and tracker, with their file
# formats and drawing. Eigen and OpenCV (core, imgproc, imgcodecs) only;
# nlohmann-json is header-only and used inside .cpp files for the JSON formats.
# Below it, each its own library that links digiteyes_core, never the other way:
#   core/detect  the hand detector (networks on OpenCV's dnn), digiteyes_detect
#   core/synth   ground truth: renderer, scenarios, calibration boards, digiteyes_synth
#   core/eval    evaluation against the truth and plots, digiteyes_eval
#   core/calib   chessboard camera calibration (OpenCV calib3d), digiteyes_calib
#   core/session the track and live sessions (core/detect too), digiteyes_session
add_library(digiteyes_core STATIC
  bounded_sample.cpp
  camera.cpp
  capture_templates.cpp
  draw.cpp
  geometry.cpp
  ik.cpp
  keypoint_term.cpp
  init.cpp
  kinematics.cpp
  log_filter.cpp
  model.cpp
  output_file.cpp
  onepass.cpp
  record.cpp
  reference_pass.cpp
  state.cpp
  templates.cpp
  tracker.cpp
  visibility.cpp
  warp.cpp
  yaml_util.cpp
)
target_include_directories(digiteyes_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_core PUBLIC Eigen3::Eigen opencv_core opencv_imgproc opencv_imgcodecs
  PRIVATE nlohmann_json::nlohmann_json)
target_compile_options(digiteyes_core PUBLIC -Wno-deprecated-enum-enum-conversion)
digiteyes_warnings(digiteyes_core)
add_subdirectory(detect)
add_subdirectory(synth)
add_subdirectory(eval)
add_subdirectory(calib)
add_subdirectory(session)
