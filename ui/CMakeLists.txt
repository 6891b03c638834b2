# ui: the GLFW window, GL resources, overlays and mouse interaction.
