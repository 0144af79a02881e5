#version 330 core
// Fragment stage of raster.vert. Writes the interpolated attributes, the interpolated depth and the
// triangle id + 1 (0 = not covered) of the fragment that wins the depth test.
//
// Compiled with MATCH_TRIANGLE defined for the passes that draw attributes 4..7, 8..11, ...: those
// keep, per pixel, only the fragment of the triangle that won the first pass (u_triangle_ids), so
// every group of attributes comes from the same triangle without a second depth test.

smooth in vec4 v_attr;
smooth in float v_depth;

#ifdef MATCH_TRIANGLE
uniform isampler2D u_triangle_ids;
#endif

layout(location = 0) out vec4 f_attr;
layout(location = 1) out float f_depth;
layout(location = 2) out int f_triangle;

void main() {
    int id = gl_PrimitiveID + 1;
#ifdef MATCH_TRIANGLE
    if (texelFetch(u_triangle_ids, ivec2(gl_FragCoord.xy), 0).r != id) discard;
#endif
    f_attr = v_attr;
    f_depth = v_depth;
    f_triangle = id;
}
