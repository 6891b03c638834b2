# A program outside the project that uses digiteyes only through its installed
# CMake package (tests/consumer/run.sh installs the build into a temporary
# prefix and builds this against it; README "Use from C++").
cmake_minimum_required(VERSION 3.25)
project(digiteyes_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)

find_package(digiteyes 0.1 REQUIRED)
add_executable(consumer main.cpp)
# detect: the tracker with the hand detector beside it; synth: the rendered sequence.
target_link_libraries(consumer PRIVATE digiteyes::detect digiteyes::synth)
target_compile_definitions(consumer PRIVATE CONSUMER_DATA_DIR="${digiteyes_DATA_DIR}")
