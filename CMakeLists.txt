cmake_minimum_required(VERSION 3.25)
project(digiteyes VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(DIGITEYES_WERROR "Treat warnings as errors" OFF)
option(DIGITEYES_BUILD_UI "Build the GLFW view" ON)
option(DIGITEYES_BUILD_BENCH "Build the benchmarks" ON)

# Warnings on per target, not globally, so third-party headers stay quiet.
function(digiteyes_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow)
  if(DIGITEYES_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio calib3d)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

set(DIGITEYES_DATA_DIR "${CMAKE_SOURCE_DIR}/data")

add_subdirectory(core)
add_subdirectory(capture)
if(DIGITEYES_BUILD_UI)
  add_subdirectory(shaders)
  add_subdirectory(ui)
endif()
add_subdirectory(app)

include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
