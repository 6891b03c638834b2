# UI tests: the initialisation editor (no GL), the renderer in a real GL
# context under Xvfb (skipped when no X server can start), and the live view
# in a real window driven by real X input events.

# The editor's gestures, against core's projection.
add_executable(test_init_editor test_init_editor.cpp)
target_link_libraries(test_init_editor PRIVATE digiteyes_ui GTest::gtest_main)
target_compile_definitions(test_init_editor PRIVATE DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}")
digiteyes_warnings(test_init_editor)
gtest_discover_tests(test_init_editor DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 ENVIRONMENT "${DIGITEYES_TEST_ENV}")

# The shaders in a real context: pixel formats, undistortion, homography mapping.
add_executable(test_renderer_gl test_renderer_gl.cpp)
target_link_libraries(test_renderer_gl PRIVATE digiteyes_ui GTest::gtest_main opencv_imgproc)
target_compile_definitions(test_renderer_gl PRIVATE DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}")
digiteyes_warnings(test_renderer_gl)
gtest_discover_tests(test_renderer_gl DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 180 ENVIRONMENT "${DIGITEYES_TEST_ENV}" SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")

# `digiteyes live` under Xvfb, driven with xdotool: one driver run (seed-curl
# by hand, then stop-gesture with the hand detector), one ctest test per
# check (tests/ui/live_ui_driver.cpp lists them).
add_executable(live_ui_driver live_ui_driver.cpp)
target_link_libraries(live_ui_driver PRIVATE digiteyes_core nlohmann_json::nlohmann_json opencv_imgcodecs)
digiteyes_warnings(live_ui_driver)
set(_ui_dir "${CMAKE_BINARY_DIR}/ui-test")
add_test(NAME ui_live_session
  COMMAND live_ui_driver $<TARGET_FILE:digiteyes> ${DIGITEYES_DATA_DIR} ${_ui_dir}/work ${_ui_dir}/results)
set_tests_properties(ui_live_session PROPERTIES FIXTURES_SETUP ui_live TIMEOUT 600 RUN_SERIAL TRUE)
foreach(check ui_gl_context ui_fingertip_drag ui_reset_pose ui_palm_drag ui_screenshot_init
    ui_screenshot_track ui_save_files ui_no_gl_errors ui_record_replay ui_accuracy_vs_track ui_accuracy_bars
    ui_auto_align_start ui_auto_align_key ui_auto_align_track ui_detector_off ui_palm_see_through
    ui_synth_frozen ui_synth_track_end ui_synth_eval_vs_track ui_synth_summary ui_hud_track_fps
    ui_hud_order_wrap ui_save_default_dir ui_sigint_status ui_undecodable_named ui_record_write_failure
    ui_live_loop_fps ui_live_udp_out ui_drag_refine_track)
  add_test(NAME ${check} COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/ui_check_result.sh ${_ui_dir}/results/${check}.result)
  set_tests_properties(${check} PROPERTIES FIXTURES_REQUIRED ui_live SKIP_RETURN_CODE 77 TIMEOUT 30)
endforeach()

# `digiteyes calibrate --window` on a rendered chessboard video: corner markers
# and coverage tint in the framebuffer, the count, the keys, the camera file.
add_executable(test_calibrate_window test_calibrate_window.cpp)
target_link_libraries(test_calibrate_window PRIVATE digiteyes_core digiteyes_synth GTest::gtest_main
  nlohmann_json::nlohmann_json opencv_imgcodecs opencv_imgproc opencv_videoio)
target_compile_definitions(test_calibrate_window PRIVATE DIGITEYES_BIN="$<TARGET_FILE:digiteyes>")
add_dependencies(test_calibrate_window digiteyes)
digiteyes_warnings(test_calibrate_window)
# One ctest test for the three: they share one rendered video.
add_test(NAME ui_calibrate_window COMMAND test_calibrate_window)
set_tests_properties(ui_calibrate_window PROPERTIES TIMEOUT 180 RUN_SERIAL TRUE
  SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
