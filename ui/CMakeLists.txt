# ui: the GLFW window, GL resources, overlays and mouse interaction (the live
# view). OpenGL 3.3 core through libepoxy; shaders embedded by shaders/.
# May include core (the tracker library) only: never capture, never app; it
# changes no tracker state itself (app/live_view turns its input into the
# commands of core/session's LiveSession, applied on the tracker thread).
find_package(glfw3 3.3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(EPOXY REQUIRED IMPORTED_TARGET epoxy)
add_library(digiteyes_ui STATIC
  calibrate_view.cpp
  gl.cpp
  init_editor.cpp
  renderer.cpp
  text.cpp
  view.cpp
)
target_include_directories(digiteyes_ui PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_ui PUBLIC digiteyes_core PkgConfig::EPOXY
  PRIVATE glfw digiteyes_shaders opencv_imgproc)
digiteyes_warnings(digiteyes_ui)
