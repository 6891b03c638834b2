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
  align_refine.cpp
  bounded_sample.cpp
  camera.cpp
  capture_templates.cpp
  data_dir.cpp
  draw.cpp
  geometry.cpp
  ik.cpp
  keypoint_fit.cpp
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
digiteyes_library(digiteyes_core core)
target_link_libraries(digiteyes_core PUBLIC Eigen3::Eigen opencv_core opencv_imgproc opencv_imgcodecs
  PRIVATE $<BUILD_INTERFACE:nlohmann_json::nlohmann_json>
  # libdeflate by name once installed: the package config finds no pkg-config targets
  $<BUILD_INTERFACE:PkgConfig::LIBDEFLATE> $<INSTALL_INTERFACE:deflate>)
target_compile_options(digiteyes_core PUBLIC -Wno-deprecated-enum-enum-conversion)
# Where core/data_dir.cpp looks for the shipped data (its header says in which order):
# the source tree's data/ for code in this build tree, share/digiteyes relative
# to an installed module or program, and the configured install prefix's.
file(RELATIVE_PATH _python_to_data "/${DIGITEYES_PYTHON_INSTALL_DIR}" "/${CMAKE_INSTALL_DATADIR}/digiteyes")
file(RELATIVE_PATH _bin_to_data "/${CMAKE_INSTALL_BINDIR}" "/${CMAKE_INSTALL_DATADIR}/digiteyes")
set_property(SOURCE data_dir.cpp APPEND PROPERTY COMPILE_DEFINITIONS
  DIGITEYES_SOURCE_DATA_DIR="${DIGITEYES_DATA_DIR}" DIGITEYES_BUILD_DIR="${PROJECT_BINARY_DIR}"
  DIGITEYES_INSTALL_DATA_DIR="${CMAKE_INSTALL_FULL_DATADIR}/digiteyes"
  DIGITEYES_MODULE_TO_DATA="${_python_to_data}" DIGITEYES_PROGRAM_TO_DATA="${_bin_to_data}")
digiteyes_warnings(digiteyes_core)
add_subdirectory(detect)
add_subdirectory(synth)
add_subdirectory(eval)
add_subdirectory(calib)
add_subdirectory(session)
# cmake --install: the libraries above that other programs link, their headers,
# the data, the CMake package and the pkg-config files.
add_subdirectory(package)
