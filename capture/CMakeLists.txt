# capture: the I/O and threads around the tracker. In: frame sources (image
# folder, video file, V4L2, libcamera, functions), the capture thread and the
# lock-free ring. The pipeline's threads (pipeline.*: capture -> ring ->
# tracker thread -> sinks, the shutdown order). Out: --out's line sinks
# (line_sinks.*: files through core's JsonLinesWriter, UDP datagrams) and
# --overlay-video (overlay_video.*, OpenCV's VideoWriter). May include core
# (its frame, record and output-file types) only, plus V4L2 headers,
# libcamera, OpenCV videoio/imgcodecs, libdeflate for the PNG fast path of
# image folders and POSIX sockets. Never includes ui or app; the sessions
# (core/session) are handed to the pipeline as callbacks by app.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBCAMERA REQUIRED IMPORTED_TARGET libcamera)
add_library(digiteyes_capture STATIC
  capture_thread.cpp
  pipeline.cpp
  file_source.cpp
  line_sinks.cpp
  overlay_video.cpp
  libcamera_source.cpp
  png_decode.cpp
  v4l2_source.cpp
)
target_include_directories(digiteyes_capture PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_capture PUBLIC digiteyes_core Threads::Threads
  PRIVATE opencv_videoio opencv_imgcodecs opencv_imgproc PkgConfig::LIBCAMERA PkgConfig::LIBDEFLATE)
digiteyes_warnings(digiteyes_capture)
