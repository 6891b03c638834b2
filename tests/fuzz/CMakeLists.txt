# libFuzzer targets for the loaders of user files (preset `fuzz`: clang with
# address + undefined sanitizers; scripts/fuzz builds and runs them). The
# bodies live in fuzz_targets.cpp, which tests/test_regressions.cpp also
# compiles to replay the inputs kept in regressions/.
#
# Only the core sources the loaders need are compiled here (the whole core
# under clang + sanitizers takes many minutes on 2 cores; CI builds this).
set(DIGITEYES_FUZZ_CORE camera.cpp init.cpp kinematics.cpp model.cpp output_file.cpp record.cpp state.cpp templates.cpp yaml_util.cpp)
list(TRANSFORM DIGITEYES_FUZZ_CORE PREPEND ${PROJECT_SOURCE_DIR}/core/)
add_library(digiteyes_fuzz_targets STATIC fuzz_targets.cpp ${DIGITEYES_FUZZ_CORE})
target_include_directories(digiteyes_fuzz_targets PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_fuzz_targets PUBLIC Eigen3::Eigen opencv_core opencv_imgcodecs PRIVATE nlohmann_json::nlohmann_json PkgConfig::LIBDEFLATE)
target_compile_options(digiteyes_fuzz_targets PUBLIC -Wno-deprecated-enum-enum-conversion)
target_compile_definitions(digiteyes_fuzz_targets PRIVATE DIGITEYES_DATA_DIR="${DIGITEYES_DATA_DIR}")
digiteyes_warnings(digiteyes_fuzz_targets)
foreach(t model camera init templates jsonl)
  add_executable(fuzz_${t} fuzz_${t}.cpp)
  target_link_libraries(fuzz_${t} PRIVATE digiteyes_fuzz_targets)
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer)
  digiteyes_warnings(fuzz_${t})
endforeach()
