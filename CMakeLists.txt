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
option(DIGITEYES_FUZZ "Build the libFuzzer targets (clang; preset fuzz)" OFF)

# Warnings on per target, not globally, so third-party headers stay quiet.
function(digiteyes_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow)
  if(DIGITEYES_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio calib3d dnn)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)
# libdeflate: gzip'd template files (core/templates.cpp) and the PNG fast path (capture/png_decode.cpp)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET GLOBAL libdeflate)

set(DIGITEYES_DATA_DIR "${CMAKE_SOURCE_DIR}/data")

# cmake --install (core/package): libraries in LIBDIR, headers in
# include/digiteyes, data in share/digiteyes, the Python module below.
include(GNUInstallDirs)
set(DIGITEYES_PYTHON_INSTALL_DIR "lib/python3/dist-packages" CACHE STRING
  "Where cmake --install puts the Python module, relative to the prefix")

# An installable library of core: position-independent (the Python module and
# other programs' shared libraries link it; -fno-semantic-interposition keeps
# the inlining of the executable's code), headers from the source tree when
# building and from include/digiteyes when installed, exported as digiteyes::NAME.
function(digiteyes_library target export_name)
  set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE ON EXPORT_NAME ${export_name})
  target_compile_options(${target} PRIVATE -fno-semantic-interposition)
  target_include_directories(${target} PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/digiteyes> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
endfunction()

add_subdirectory(core)
add_subdirectory(capture)
if(DIGITEYES_BUILD_UI)
  add_subdirectory(shaders)
  add_subdirectory(ui)
endif()
add_subdirectory(app)

include(CTest)
# The Python module (app/python): with pybind11 (scripts/packages-test.txt);
# the tests need it, the demo does not.
if(NOT DIGITEYES_FUZZ)
  # Debian's interpreter, whose numpy and pytest the tests use, before any other python3 on PATH.
  if(NOT DEFINED PYTHON_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(PYTHON_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "The Python the module is built for")
  endif()
  if(BUILD_TESTING)
    find_package(pybind11 2.10 CONFIG REQUIRED)
  else()
    find_package(pybind11 2.10 CONFIG QUIET)
  endif()
  if(pybind11_FOUND)
    add_subdirectory(app/python)
  endif()
endif()
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
if(DIGITEYES_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
