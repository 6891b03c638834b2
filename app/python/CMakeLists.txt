# app/python: the Python module `digiteyes` (pybind11, numpy frames): the
# tracker (core/detect's GuidedTracker over core's Tracker) and the hand
# detector for Python programs, with core/synth's sequences for their tests.
# Wiring only, like the rest of app/: the per-frame record is core/record's
# JSON line. Installed into PREFIX/${DIGITEYES_PYTHON_INSTALL_DIR}.
# NO_EXTRAS: no link-time optimisation (the libraries it links are not LTO objects) and no strip.
pybind11_add_module(digiteyes_python NO_EXTRAS module.cpp)
set_target_properties(digiteyes_python PROPERTIES OUTPUT_NAME digiteyes)
target_link_libraries(digiteyes_python PRIVATE digiteyes_core digiteyes_detect digiteyes_synth)
target_compile_definitions(digiteyes_python PRIVATE DIGITEYES_VERSION="${PROJECT_VERSION}")
digiteyes_warnings(digiteyes_python)
install(TARGETS digiteyes_python LIBRARY DESTINATION ${DIGITEYES_PYTHON_INSTALL_DIR})
