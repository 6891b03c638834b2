# shaders: GLSL sources, embedded into a generated header at build time.
