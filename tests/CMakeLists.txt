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
