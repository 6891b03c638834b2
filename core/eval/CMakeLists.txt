# core/eval: a track scored against the truth (`digiteyes eval`: per-DOF
# errors, 2D/3D keypoint errors split by visibility, jitter) and the PNG plots
# drawn with OpenCV. Links the tracker library for the record format; the
# tracker library never links it.
add_library(digiteyes_eval STATIC
  eval.cpp
  plot.cpp
)
target_include_directories(digiteyes_eval PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_eval PUBLIC digiteyes_core PRIVATE nlohmann_json::nlohmann_json)
digiteyes_warnings(digiteyes_eval)
