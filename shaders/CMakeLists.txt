# shaders: GLSL sources, embedded into a generated header at build time
# (<digiteyes/embedded_shaders.hpp>, namespace digiteyes::shaders), so the
# executable needs no shader files at run time. Add a shader here and it is
# compiled and linked by the ui's test mode on every run.
set(DIGITEYES_SHADER_FILES
  frame.vert.glsl
  frame.frag.glsl
  window.vert.glsl
  window.frag.glsl
  shape.vert.glsl
  shape.frag.glsl
  text.vert.glsl
  text.frag.glsl
)
list(TRANSFORM DIGITEYES_SHADER_FILES PREPEND "${CMAKE_CURRENT_SOURCE_DIR}/" OUTPUT_VARIABLE _shader_paths)
string(REPLACE ";" "|" _shader_arg "${_shader_paths}")
set(_shader_header "${CMAKE_CURRENT_BINARY_DIR}/include/digiteyes/embedded_shaders.hpp")
add_custom_command(
  OUTPUT "${_shader_header}"
  COMMAND "${CMAKE_COMMAND}" "-DOUT=${_shader_header}" "-DSOURCES=${_shader_arg}"
          -P "${CMAKE_CURRENT_SOURCE_DIR}/embed_shaders.cmake"
  DEPENDS ${_shader_paths} "${CMAKE_CURRENT_SOURCE_DIR}/embed_shaders.cmake"
  COMMENT "Embedding GLSL shaders"
  VERBATIM)
add_custom_target(digiteyes_shaders_header DEPENDS "${_shader_header}")
add_library(digiteyes_shaders INTERFACE)
target_include_directories(digiteyes_shaders INTERFACE "${CMAKE_CURRENT_BINARY_DIR}/include")
add_dependencies(digiteyes_shaders digiteyes_shaders_header)
