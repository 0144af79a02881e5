"""GLSL shaders of the renderer, loaded by name."""
