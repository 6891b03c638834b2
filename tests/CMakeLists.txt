find_package(GTest REQUIRED)
include(GoogleTest)

# One GoogleTest executable per subject; tests of core never link the ui.
function(digiteyes_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE digiteyes_core GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}"
    DIGITEYES_BIN="$<TARGET_FILE:digiteyes>")
  digiteyes_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
endfunction()

digiteyes_test(test_model test_model.cpp)
digiteyes_test(test_kinematics test_kinematics.cpp)
digiteyes_test(test_camera test_camera.cpp)
digiteyes_test(test_cli test_cli.cpp)
# Calibration code lives in app (it links calib3d); the test compiles it in.
digiteyes_test(test_calibrate test_calibrate.cpp ../app/calibration.cpp)
target_link_libraries(test_calibrate PRIVATE opencv_calib3d opencv_videoio)
digiteyes_test(test_pass_jacobian test_pass_jacobian.cpp)
digiteyes_test(test_onepass test_onepass.cpp)
# Capture: the SPSC ring (also under the tsan preset), file and folder sources, the pipeline.
digiteyes_test(test_ring test_ring.cpp)
target_link_libraries(test_ring PRIVATE digiteyes_capture)
