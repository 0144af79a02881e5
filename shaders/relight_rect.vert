#version 330 core
// Rectangles of the viewport for the frame passes (relight_app.render.renderer): each vertex is a
// rectangle corner in viewport pixels (integers, so no pixel centre lies on an edge and rectangles
// that share an edge cover every pixel once), two triangles a rectangle. The renderer draws each block
// of the face with the program its pixels need (the relight program's paths, the cheap photo copy
// outside the face). No other attributes; the fragment shaders address texels with texelFetch from
// gl_FragCoord, as with relight.vert.

in vec2 in_pos;
uniform vec2 u_vsize;        // the viewport's size in pixels

void main() {
    gl_Position = vec4(2.0 * in_pos / u_vsize - 1.0, 0.0, 1.0);
}
