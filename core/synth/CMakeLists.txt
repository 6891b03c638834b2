# core/synth: the ground truth the tracker is measured against -- an
# independent renderer of the hand model (solids with per-pixel depth, not
# the tracker's templates), the named scenarios of `digiteyes synth` and the
# synth: source, and rendered calibration boards. Links the tracker library
# for the model, kinematics and camera; the tracker library never links it.
add_library(digiteyes_synth STATIC
  board_render.cpp
  render.cpp
  scenarios.cpp
)
digiteyes_library(digiteyes_synth synth)
target_link_libraries(digiteyes_synth PUBLIC digiteyes_core PRIVATE $<BUILD_INTERFACE:nlohmann_json::nlohmann_json>)
digiteyes_warnings(digiteyes_synth)
