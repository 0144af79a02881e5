#version 330 core
// One 1-D pass of the separable, normalised Gaussian of the detail ratio image (Sec. 7.1);
// reference: solver.render_ref.gaussian_blur. Clamp-to-edge sampling by clamped texelFetch.
// u_dir = (1, 0) blurs along rows (first pass), (0, 1) along columns (second pass).

#define MAX_RADIUS 32

uniform sampler2D u_src;
uniform ivec2 u_dir;
uniform int u_radius;
uniform float u_weights[MAX_RADIUS + 1];

out vec4 f_color;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 hi = textureSize(u_src, 0) - 1;
    vec3 acc = u_weights[0] * texelFetch(u_src, p, 0).rgb;
    for (int k = 1; k <= u_radius; ++k) {
        vec3 lo = texelFetch(u_src, clamp(p - k * u_dir, ivec2(0), hi), 0).rgb;
        vec3 up = texelFetch(u_src, clamp(p + k * u_dir, ivec2(0), hi), 0).rgb;
        acc += u_weights[k] * (lo + up);
    }
    f_color = vec4(acc, 1.0);
}
