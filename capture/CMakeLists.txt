# capture: frame sources, the capture thread and the lock-free ring. Depends on
# core's frame type only.
add_library(digiteyes_capture INTERFACE)
target_include_directories(digiteyes_capture INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_capture INTERFACE digiteyes_core Threads::Threads)
