# app: the digiteyes executable; command-line parsing and wiring only.
add_executable(digiteyes
  main.cpp
  common.cpp
  cmd_pose.cpp
)
target_link_libraries(digiteyes PRIVATE digiteyes_core digiteyes_capture CLI11::CLI11)
target_compile_definitions(digiteyes PRIVATE DIGITEYES_VERSION="${PROJECT_VERSION}"
  DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}")
digiteyes_warnings(digiteyes)
