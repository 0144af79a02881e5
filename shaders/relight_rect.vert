#version 330 core
// One axis-aligned rectangle of the viewport for the frame passes (relight_app.render.renderer):
// u_rect = (x0, y0, x1, y1) in normalised device coordinates, drawn as a 4-vertex triangle strip.
// The renderer draws the expensive relight program only over the face's bounding box and the cheap
// photo-copy program over the rest of the frame (up to 4 rectangles). No vertex attributes; the
// fragment shaders address texels with texelFetch from gl_FragCoord, as with relight.vert.

uniform vec4 u_rect;

void main() {
    vec2 c = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    gl_Position = vec4(mix(u_rect.xy, u_rect.zw, c), 0.0, 1.0);
}
