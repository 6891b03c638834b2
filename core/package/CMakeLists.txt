# core/package: what `cmake --install build --prefix P` puts in P for other
# programs: the tracker library (digiteyes::core), the hand detector
# (digiteyes::detect) and the ground-truth renderer (digiteyes::synth: a
# separate library, so a program that links core alone gets none of it; a
# consumer needs it only to render a synthetic sequence, as tests/consumer
# does), their headers in P/include/digiteyes/core/..., the data they read at
# run time in P/share/digiteyes (core/data_dir.hpp finds it), the CMake package
# (find_package(digiteyes)) and pkg-config files digiteyes.pc (core + detect)
# and digiteyes-synth.pc. The executable and the Python module install from
# app/ and app/python/.
set(_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/digiteyes)

install(TARGETS digiteyes_core digiteyes_detect digiteyes_synth EXPORT digiteyesTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
# The headers of the three libraries (core/eval, core/calib and this folder are not installed).
install(DIRECTORY ${PROJECT_SOURCE_DIR}/core/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/digiteyes/core
  FILES_MATCHING PATTERN "*.hpp"
  PATTERN eval EXCLUDE PATTERN calib EXCLUDE PATTERN package EXCLUDE)
# The data: hand models, the default camera, the detector's networks with their
# LICENSE and provenance, the background image of the clutter scenario (not the
# TFLite source of the full landmark network: only its conversion is run).
install(DIRECTORY ${DIGITEYES_DATA_DIR}/ DESTINATION ${CMAKE_INSTALL_DATADIR}/digiteyes PATTERN "*.tflite" EXCLUDE)

install(EXPORT digiteyesTargets NAMESPACE digiteyes:: DESTINATION ${_cmake_dir})
include(CMakePackageConfigHelpers)
configure_package_config_file(digiteyesConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/digiteyesConfig.cmake
  INSTALL_DESTINATION ${_cmake_dir} PATH_VARS CMAKE_INSTALL_DATADIR)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/digiteyesConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/digiteyesConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/digiteyesConfigVersion.cmake
  DESTINATION ${_cmake_dir})

# pkg-config: relocatable (prefix from the .pc file's own folder), so an
# install with --prefix anywhere works.
set(_pc_dir ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
file(RELATIVE_PATH DIGITEYES_PC_TO_PREFIX "/${_pc_dir}" "/")
string(REGEX REPLACE "/$" "" DIGITEYES_PC_TO_PREFIX "${DIGITEYES_PC_TO_PREFIX}")
foreach(pc digiteyes digiteyes-synth)
  configure_file(${pc}.pc.in ${CMAKE_CURRENT_BINARY_DIR}/${pc}.pc @ONLY)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/${pc}.pc DESTINATION ${_pc_dir})
endforeach()
