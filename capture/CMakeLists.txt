# capture: frame sources, the capture thread and the lock-free ring. Depends on
# core's frame type only (plus V4L2 headers, libcamera, OpenCV videoio/imgcodecs,
# libdeflate for the PNG fast path of image folders). Never includes ui or app.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBCAMERA REQUIRED IMPORTED_TARGET libcamera)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
add_library(digiteyes_capture STATIC
  capture_thread.cpp
  pipeline.cpp
  file_source.cpp
  libcamera_source.cpp
  png_decode.cpp
  v4l2_source.cpp
)
target_include_directories(digiteyes_capture PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_capture PUBLIC digiteyes_core Threads::Threads
  PRIVATE opencv_videoio opencv_imgcodecs opencv_imgproc PkgConfig::LIBCAMERA PkgConfig::LIBDEFLATE)
digiteyes_warnings(digiteyes_capture)
