#version 330 core
// Full-viewport triangle for the renderer's per-pixel passes (relight_app.render.renderer).
// No vertex attributes: the three corners come from gl_VertexID. The fragment shaders address
// texels with texelFetch from gl_FragCoord, so no texture coordinates are interpolated.

void main() {
    vec2 p = vec2(float((gl_VertexID & 1) << 2), float((gl_VertexID & 2) << 1)) - 1.0;
    gl_Position = vec4(p, 0.0, 1.0);
}
