# core/session: the tracker side of the commands, below app so that app only
# parses options and wires parts: the `track` session (set-up from an init
# file, a synth folder's truth or the detector; per-frame tracking with the
# detector thread's evidence; records, overlays, summary), the `live` session
# (its state machine driven by the ui's commands), the `detect` session (the
# detector alone, the model fitted to it, records, overlays), and what they
# share (session_parts). May include core and core/detect; never capture, ui or app
# (the pipeline and the sinks that do network or video I/O are given to it as
# callbacks and interfaces: LineSink, ImageSink).
add_library(digiteyes_session STATIC
  live_session.cpp
  detect_session.cpp
  session_parts.cpp
  track_session.cpp
)
target_include_directories(digiteyes_session PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(digiteyes_session PUBLIC digiteyes_core digiteyes_detect)
digiteyes_warnings(digiteyes_session)
