# core: everything numerical. Eigen and OpenCV (core, imgproc, imgcodecs) only;
# nlohmann-json is header-only and used inside .cpp files for the JSON formats.
add_library(digiteyes_core STATIC
  board_render.cpp
  camera.cpp
  capture_templates.cpp
  draw.cpp
  eval.cpp
  ik.cpp
  keypoint_term.cpp
  init.cpp
  kinematics.cpp
  log_filter.cpp
  model.cpp
  output_file.cpp
  onepass.cpp
  plot.cpp
  record.cpp
  reference_pass.cpp
  render.cpp
  scenarios.cpp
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
