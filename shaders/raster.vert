#version 330 core
// Rasterize photo-space triangles (relight_app.render.raster_gl; reference: solver.raster.rasterize).
//
// Orthographic: photo pixel (x, y) (pixel centres at integers, row 0 at the top) of the tile whose
// top-left pixel is u_origin and whose size is u_size lands on the centre of that pixel of the
// viewport. Depth toward the viewer maps linearly from u_depth_range = (far, near) onto NDC z
// (+1 ... -1): the largest depth gets the smallest window z, so the default LESS test keeps it.
//
// w = 1 everywhere, so the default (perspective-correct) interpolation is linear in screen space,
// i.e. barycentric as in the reference. The varyings are deliberately not `noperspective`: Mesa's
// llvmpipe (22.3) misinterpolates noperspective varyings of triangles clipped by the view volume,
// which every tile border does to the triangles crossing it.

in vec2 in_xy;          // photo pixel coordinates
in float in_depth;      // depth toward the viewer, minus the caller's offset
in vec4 in_attr;        // up to four attributes to interpolate

uniform vec2 u_origin;
uniform vec2 u_size;
uniform vec2 u_depth_range;

smooth out vec4 v_attr;
smooth out float v_depth;

invariant gl_Position;

void main() {
    vec2 p = (in_xy - u_origin + 0.5) / u_size;
    float z = 1.0 - 2.0 * (in_depth - u_depth_range.x) / (u_depth_range.y - u_depth_range.x);
    gl_Position = vec4(2.0 * p.x - 1.0, 1.0 - 2.0 * p.y, z, 1.0);
    v_attr = in_attr;
    v_depth = in_depth;
}
