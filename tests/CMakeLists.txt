find_package(GTest REQUIRED)
include(GoogleTest)

# testing::TempDir() of every GoogleTest test: a folder of this build tree
# (TEST_TMPDIR), not the machine's /tmp, so that test runs of two build trees
# at the same time (a CI clone beside a working tree) never share a file.
set(DIGITEYES_TEST_TMPDIR "${CMAKE_BINARY_DIR}/test-tmp")
file(MAKE_DIRECTORY "${DIGITEYES_TEST_TMPDIR}")
set(DIGITEYES_TEST_ENV "TEST_TMPDIR=${DIGITEYES_TEST_TMPDIR}")

# One GoogleTest executable per subject; tests of core never link the ui.
# Every test may use the ground truth (core/synth) and the evaluation (core/eval).
function(digiteyes_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE digiteyes_core digiteyes_synth digiteyes_eval GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}"
    DIGITEYES_BIN="$<TARGET_FILE:digiteyes>")
  digiteyes_warnings(${name})
  # The executable's name as a label: `ctest -L '^(test_a|test_b)$'` picks executables (scripts/test-reliability).
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900 LABELS ${name}
    ENVIRONMENT "${DIGITEYES_TEST_ENV}")
endfunction()

digiteyes_test(test_model test_model.cpp)
digiteyes_test(test_kinematics test_kinematics.cpp)
digiteyes_test(test_camera test_camera.cpp)
digiteyes_test(test_cli test_cli.cpp)
digiteyes_test(test_output_file test_output_file.cpp)
# `live` refusals before its window opens (no display needed).
digiteyes_test(test_live_cli test_live_cli.cpp)
# Ground truth: the independent renderer, scenarios and synth; the evaluator, plots and eval.
digiteyes_test(test_render test_render.cpp)
digiteyes_test(test_eval test_eval.cpp)
target_link_libraries(test_eval PRIVATE nlohmann_json::nlohmann_json)
# Calibration code lives in app (it links calib3d); the test compiles it in.
digiteyes_test(test_calibrate test_calibrate.cpp)
target_link_libraries(test_calibrate PRIVATE digiteyes_calib opencv_videoio)
digiteyes_test(test_pass_jacobian test_pass_jacobian.cpp)
digiteyes_test(test_onepass test_onepass.cpp)
digiteyes_test(test_filter test_filter.cpp)
digiteyes_test(test_tracking test_tracking.cpp)
# The rough alignment snapped onto the hand from the image (core/align_refine).
digiteyes_test(test_align_refine test_align_refine.cpp)
target_link_libraries(test_align_refine PRIVATE digiteyes_detect nlohmann_json::nlohmann_json opencv_videoio)
target_compile_definitions(test_align_refine PRIVATE DIGITEYES_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
# Reliability (docs/reliability.md): fuzz-found inputs replayed with the fuzz targets' code.
digiteyes_test(test_regressions test_regressions.cpp fuzz/fuzz_targets.cpp)
target_compile_definitions(test_regressions PRIVATE DIGITEYES_FUZZ_DIR="${CMAKE_CURRENT_SOURCE_DIR}/fuzz")
target_link_libraries(test_regressions PRIVATE PkgConfig::LIBDEFLATE)  # writes gzip'd inputs
digiteyes_test(test_guards test_guards.cpp)
digiteyes_test(test_faults test_faults.cpp)
target_link_libraries(test_faults PRIVATE digiteyes_capture opencv_videoio)
# Visibility ordering (Eq. 5, 6, Fig. 7, App. A) against a template depth render and the scenarios.
digiteyes_test(test_visibility test_visibility.cpp)
# General 2D geometry (core/geometry) against brute force.
digiteyes_test(test_geometry test_geometry.cpp)
# Capture: the SPSC ring (also under the tsan preset), file and folder sources, the pipeline.
# test_ring needs only the ring header and core's Frame (opencv_core), not the
# libraries, so the tsan build of it compiles one file.
add_executable(test_ring test_ring.cpp)
target_include_directories(test_ring PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(test_ring PRIVATE opencv_core Threads::Threads GTest::gtest_main)
digiteyes_warnings(test_ring)
gtest_discover_tests(test_ring DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300 LABELS test_ring
  ENVIRONMENT "${DIGITEYES_TEST_ENV}")
# The same test under the thread sanitizer (the tsan preset's build-tsan).
add_test(NAME test_ring_tsan COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tsan_ring.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(test_ring_tsan PROPERTIES TIMEOUT 900 SKIP_RETURN_CODE 77)
digiteyes_test(test_sources test_sources.cpp)
target_link_libraries(test_sources PRIVATE digiteyes_capture opencv_videoio)
digiteyes_test(test_pipeline test_pipeline.cpp ../app/source_schemes.cpp)
target_link_libraries(test_pipeline PRIVATE digiteyes_capture)
if(DIGITEYES_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_executable(bench_ring bench_ring.cpp)
  target_link_libraries(bench_ring PRIVATE digiteyes_capture benchmark::benchmark)
  digiteyes_warnings(bench_ring)
  # One Google Benchmark executable per subject, on core (run them from a release build).
  function(digiteyes_bench name)
    add_executable(${name} ${ARGN})
    target_link_libraries(${name} PRIVATE digiteyes_core digiteyes_synth benchmark::benchmark)
    target_compile_definitions(${name} PRIVATE DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}")
    digiteyes_warnings(${name})
  endfunction()
  digiteyes_bench(bench_visibility bench_visibility.cpp)
  digiteyes_bench(bench_pass bench_pass.cpp)
  # The hand detector's inferences (scripts/bench runs it; its own main takes --threads N).
  add_executable(bench_detect bench_detect.cpp)
  target_link_libraries(bench_detect PRIVATE digiteyes_detect digiteyes_synth benchmark::benchmark opencv_videoio)
  target_compile_definitions(bench_detect PRIVATE DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}"
    DIGITEYES_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
  digiteyes_warnings(bench_detect)
endif()
# Real drivers (vivid, vimc) in a QEMU guest: one boot runs every check
# (tests/vm/run_vm_checks.sh); each check is its own ctest test that reads the
# boot's result and reports SKIPPED (exit 77) with the reason when no VM could run.
add_executable(capture_probe vm/capture_probe.cpp)
target_link_libraries(capture_probe PRIVATE digiteyes_capture digiteyes_core CLI11::CLI11)
digiteyes_warnings(capture_probe)
set(DIGITEYES_VM_RESULTS "${CMAKE_BINARY_DIR}/vm-results")
add_test(NAME vm_boot COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/vm/run_vm_checks.sh boot
  $<TARGET_FILE:capture_probe> $<TARGET_FILE:digiteyes> ${DIGITEYES_VM_RESULTS})
set_tests_properties(vm_boot PROPERTIES FIXTURES_SETUP vm TIMEOUT 900 RUN_SERIAL TRUE SKIP_RETURN_CODE 77)
foreach(check v4l2_yuyv_60 v4l2_mjpeg_fallback devices_lists_vivid libcamera_vimc_30 pipeline_vivid_100 track_vivid_100
    error_no_device error_not_capture error_unsupported_size device_removed)
  add_test(NAME vm_${check} COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/vm/run_vm_checks.sh result ${check}
    ${DIGITEYES_VM_RESULTS})
  set_tests_properties(vm_${check} PROPERTIES FIXTURES_REQUIRED vm SKIP_RETURN_CODE 77 TIMEOUT 30)
endforeach()
# The live view (tests/ui): editor, renderer under Xvfb, `live` driven by X events.
if(DIGITEYES_BUILD_UI)
  add_subdirectory(ui)
endif()
# The hand detector (core/detect): decoding, crops, the networks on asl-hand (../shared/data, skipped
# when absent), automatic start and re-acquisition of the tracker.
digiteyes_test(test_detect test_detect.cpp)
target_link_libraries(test_detect PRIVATE digiteyes_detect nlohmann_json::nlohmann_json opencv_videoio)
target_compile_definitions(test_detect PRIVATE DIGITEYES_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
# The shipped networks are what scripts/convert-hand-models makes of the upstream files (skipped without them).
add_test(NAME detect_models_reproducible COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/detect_models_reproducible.sh
  ${PROJECT_SOURCE_DIR})
set_tests_properties(detect_models_reproducible PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77)
# MediaPipe's full landmark network: the shipped ONNX is what scripts/convert-landmark-tflite makes of the TFLite beside it.
add_test(NAME landmark_tflite_reproducible COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/landmark_tflite_reproducible.sh
  ${PROJECT_SOURCE_DIR})
set_tests_properties(landmark_tflite_reproducible PROPERTIES TIMEOUT 300)
# docs/bad-input.md (issue 18): the table of bad inputs is what the program says today.
add_test(NAME bad_input_table_current COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/bad_input_table_current.sh
  $<TARGET_FILE:digiteyes> ${PROJECT_SOURCE_DIR})
set_tests_properties(bad_input_table_current PROPERTIES TIMEOUT 300)
# Issue 19: the tracked JSON lines of every synthetic scenario are the stored ones (no change of behaviour).
add_test(NAME track_digests COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/track_digests.sh $<TARGET_FILE:digiteyes>)
set_tests_properties(track_digests PROPERTIES TIMEOUT 600)
# Issue 19: the tracker library links no renderer, scenario, evaluation or plotting code.
add_test(NAME core_link_check COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/core_link_check.sh $<TARGET_FILE:digiteyes_core> ${PROJECT_SOURCE_DIR})
# scripts/asl_metrics.py's 3D figures (palm normal, centred shape against MediaPipe's world
# landmarks) on hand-made hands with known answers; python3 is a test package (scripts/packages-test.txt).
find_program(DIGITEYES_PYTHON3 python3)
if(DIGITEYES_PYTHON3)
  add_test(NAME asl_metrics_3d COMMAND ${DIGITEYES_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/asl_metrics_test.py)
  set_tests_properties(asl_metrics_3d PROPERTIES ENVIRONMENT "PYTHONDONTWRITEBYTECODE=1")
endif()
# Issue 21: scripts/test runs every step after a failure and its summary says which failed (stub steps, real ctest).
add_test(NAME scripts_test_runs_every_step COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/scripts_test_runs_every_step.sh ${PROJECT_SOURCE_DIR})
digiteyes_test(test_detect_cli test_detect_cli.cpp)
target_link_libraries(test_detect_cli PRIVATE nlohmann_json::nlohmann_json)
# The detector's keypoints as a term of the tracker's energy: gradient and curvature against central differences.
digiteyes_test(test_keypoint_term test_keypoint_term.cpp)
# Issue 20: other programs. consumer_install: `cmake --install` into a temporary prefix,
# tests/consumer built against it (find_package and pkg-config) and run, the installed
# executable and module finding their data there. python_module: tests/python with
# Debian's pytest on the built module.
add_test(NAME consumer_install COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run.sh ${PROJECT_BINARY_DIR}
  ${PROJECT_SOURCE_DIR} "$<$<TARGET_EXISTS:digiteyes_python>:${PYTHON_EXECUTABLE}>" ${DIGITEYES_PYTHON_INSTALL_DIR})
set_tests_properties(consumer_install PROPERTIES TIMEOUT 600)
if(TARGET digiteyes_python)
  add_test(NAME python_module COMMAND ${PYTHON_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(python_module PROPERTIES TIMEOUT 600 ENVIRONMENT
    "PYTHONPATH=$<TARGET_FILE_DIR:digiteyes_python>;PYTHONDONTWRITEBYTECODE=1;DIGITEYES_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endif()
# Issue 20 items 3-4: --out udp://HOST:PORT against a loopback receiver and a dead port, --overlay-video.
digiteyes_test(test_streams test_streams.cpp)
target_link_libraries(test_streams PRIVATE digiteyes_capture opencv_videoio)
# Issue 20 item 5: the README's UDP example, run as written there (so it cannot drift).
add_test(NAME readme_udp_example COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/readme_udp_example.sh ${PROJECT_SOURCE_DIR}
  $<TARGET_FILE_DIR:digiteyes>)
set_tests_properties(readme_udp_example PROPERTIES TIMEOUT 300)
# core/session's pure parts (the camera's detector wait).
digiteyes_test(test_session_parts test_session_parts.cpp)
target_link_libraries(test_session_parts PRIVATE digiteyes_session)
