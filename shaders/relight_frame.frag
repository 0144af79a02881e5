#version 330 core
// One displayed frame of the relit photo; reference: relight_app.render.reference.render, on the formulas
// of solver.relighting (same math, same order).
//
// Textures (RGBA32F, row 0 = the photo's top row, addressed with texelFetch, no filtering):
//   u_image   rgb = photo (gray replicated), a = effective mask (0 where the normal is unusable)
//   u_albedo  rgb = albedo, a = b9 (the ninth SH basis value)
//   u_b0      b1..b4, u_b1 b5..b8 (per-pixel fitted SH basis values b of Eq. 16, 0 outside the face)
//   u_normals rgb = camera-space normal, a = max(E(n; w.l_s), 0) + w.neps, the source part of the shading
//             ratio on the normals (constant per upload, computed at upload; one fetch gives all that
//             ratio needs, where most of a face is relit by it alone)
//   u_blur    rgb = G(I), the Gaussian-blurred photo (computed once at upload by blur.frag)
//   u_ratio   rgb = K = I / (max(b.l_s, 0) + eps) (the source-lighting part of Eq. 16, constant per
//             upload, computed at upload), a = b9
//   u_weight  r = ratio weight k (1: relit by the shading ratio on the normals)
//   u_fieldw  r = weight g of the edge-aware change of light beyond the face, g = its support a
//             (solver.relight.edge_aware; FIELD 1 only)
//   u_field0, u_field1, u_field2: its coefficients P1..P4, P5..P8, (P9, M), at the working scale over the
//             box u_field_box of the photo's pixels, sampled bilinearly (the only filtered textures)
// Modes: 0 = ratio (Eq. 16: I (max(b.l_t,0) + eps) / (max(b.l_s,0) + eps) = K (max(b.l_t,0) + eps);
//                   b.l_t without detail),
//        1 = eq22  (rho sum_i h_i(n) l_i, times clip((I + e) / (G + e), 0, max) with detail).
// The face is then mixed toward the shading ratio on the normals by k (with or without detail):
//   I min(tint (max(E(n; w.(l_t tscale)), 0) + w.neps) / (max(E(n; w.l_s), 0) + w.neps), max)
//   (w the luminance weights, so w.l is the luminance light (9,); tscale = chroma in eq22 mode;
//   solver.relighting.relight_normal_ratio).
// Beyond the face (FIELD 1), the composited relight is mixed by g toward the edge-aware change of light:
//   I clamp(1 + a ((t - 1) M + t sum_i dl_i P_i), 0, max), dl = w.(l_t tscale) - w.l_s (per frame)
//   (solver.relight.edge_aware.apply_field).
// Views: 0 relit, 1 original, 2 split, 3 albedo, 4 normals, 5 shading, 6 mask.

uniform sampler2D u_image;
uniform sampler2D u_albedo;
uniform sampler2D u_b0;
uniform sampler2D u_b1;
uniform sampler2D u_normals;
uniform sampler2D u_blur;
uniform sampler2D u_ratio;
uniform sampler2D u_weight;
uniform sampler2D u_fieldw;
uniform sampler2D u_field0;
uniform sampler2D u_field1;
uniform sampler2D u_field2;
uniform ivec4 u_field_box;   // (x0, y0, x1, y1) of the field's coefficients, the photo's pixels
uniform float u_dl[9];       // the change of the luminance light, w.(l_t tscale) - w.l_s (per frame)

uniform vec3 u_light[9];     // target lighting, per channel (the only per-frame data)
uniform vec3 u_eps;          // the ratio's guard (ratio mode)
uniform float u_lum_light[9];  // the target's luminance light w.(l_t tscale) of that ratio (per frame)
uniform float u_neps;        // that ratio's guard, w.neps
uniform float u_ratio_max;   // its upper cap (solver.relighting.RATIO_MAX)
uniform vec3 u_tint;         // that ratio is one for all channels, times the light's colour change
                             // (solver.relighting.ratio_tint, per frame)
uniform float u_detail_eps;
uniform float u_detail_max;

// MODE, DETAIL, VIEW, PATH, RESAMPLE, FLIP, EXPOSURE and GAMMA are compile-time constants: the renderer
// inserts `#define`s after the #version line and keeps one program per combination. On llvmpipe every
// `if` runs both sides for every pixel (masked SIMD, uniform conditions included), so only the code a
// draw needs is compiled into its program:
//   PATH 1: no ratio weight > 0 in the drawn pixels (eq22 / Eq. 16 alone), 2: the ratio weight is 1 on
//   every face pixel drawn (the shading ratio on the normals alone), 3: both, blended per pixel; the
//   renderer classifies blocks of texels at upload and draws each block with its program;
//   RESAMPLE 1: the output size differs from the maps' (nearest source texel); FLIP 1: output row 0 at
//   the top of the framebuffer (on screen); EXPOSURE / GAMMA 1: the display transfer is applied; FIELD 1:
//   the maps have an edge-aware change of light beyond the face.
#ifndef MODE
#define MODE 0
#endif
#ifndef DETAIL
#define DETAIL 1
#endif
#ifndef VIEW
#define VIEW 0
#endif
#ifndef PATH
#define PATH 3
#endif
#ifndef RESAMPLE
#define RESAMPLE 1
#endif
#ifndef FLIP
#define FLIP 0
#endif
#ifndef EXPOSURE
#define EXPOSURE 1
#endif
#ifndef GAMMA
#define GAMMA 1
#endif
#ifndef FIELD
#define FIELD 0
#endif
uniform int u_split_col;     // split view: output columns < this show the photo
uniform ivec2 u_src_size;    // maps (W, H)
uniform ivec2 u_out_size;    // output (w, h)
uniform ivec2 u_origin;      // this tile's first output pixel
uniform float u_exposure_scale;
uniform float u_inv_gamma;

out vec4 f_color;

// h_i = K_i Y_i of Eq. 5 (solver.sh)
const float PI = 3.14159265358979323846;
const float C0 = 0.28209479177387814;                 // 1 / sqrt(4 pi)
const float C1 = 2.0 * PI / 3.0 * 0.4886025119029199;  // (2 pi / 3) sqrt(3 / (4 pi))
const float C20 = PI / 4.0 * 0.31539156525252005;      // (pi / 4) (1/2) sqrt(5 / (4 pi))
const float C21 = PI / 4.0 * 1.0925484305920792;       // (pi / 4) sqrt(15 / (4 pi))
const float C22 = PI / 4.0 * 0.5462742152960396;       // (pi / 4) (1/2) sqrt(15 / (4 pi))

vec3 irradiance(vec3 n) {    // E(n; l_t) = sum_i h_i(n) l_i (Eq. 4), per channel
    float x = n.x, y = n.y, z = n.z;
    return C0 * u_light[0] + C1 * z * u_light[1] + C1 * y * u_light[2] + C1 * x * u_light[3]
         + C20 * (3.0 * z * z - 1.0) * u_light[4] + C21 * y * z * u_light[5]
         + C21 * x * z * u_light[6] + C21 * x * y * u_light[7] + C22 * (x * x - y * y) * u_light[8];
}

float luminance_irradiance(vec3 n) {   // E(n; w.l_t): one channel, the luminance light
    float x = n.x, y = n.y, z = n.z;
    return C0 * u_lum_light[0] + C1 * z * u_lum_light[1] + C1 * y * u_lum_light[2] + C1 * x * u_lum_light[3]
         + C20 * (3.0 * z * z - 1.0) * u_lum_light[4] + C21 * y * z * u_lum_light[5]
         + C21 * x * z * u_lum_light[6] + C21 * x * y * u_lum_light[7] + C22 * (x * x - y * y) * u_lum_light[8];
}

vec3 shade(vec4 b0, vec4 b1, float b8) {
    return b0.x * u_light[0] + b0.y * u_light[1] + b0.z * u_light[2] + b0.w * u_light[3]
         + b1.x * u_light[4] + b1.y * u_light[5] + b1.z * u_light[6] + b1.w * u_light[7]
         + b8 * u_light[8];
}

vec3 composite(vec3 o, vec3 face, float m) {
    bool use = m > 0.0 && !any(isnan(face)) && !any(isinf(face));
    return use ? clamp(o + m * (face - o), 0.0, 1.0) : o;
}

void main() {
    ivec2 q = ivec2(gl_FragCoord.xy) + u_origin;
#if FLIP
    q.y = u_out_size.y - 1 - q.y;
#endif
    // nearest source texel (exact, relight_app.render.views.sample_index); the identity at the maps'
    // own size (the vector integer division is slow on llvmpipe, ~1/3 of a photo-copy pixel)
#if RESAMPLE
    ivec2 p = ((2 * q + 1) * u_src_size) / (2 * u_out_size);
#else
    ivec2 p = q;
#endif

    vec4 im = texelFetch(u_image, p, 0);
    vec3 I = im.rgb;
    float m = im.a;
    vec3 outc;
    int view = VIEW;
    if (VIEW == 2) view = (q.x < u_split_col) ? 1 : 0;

    if (view == 1) {
        outc = I;
    } else if (view == 6) {
        outc = vec3(m);
    } else if (view == 3) {
        outc = composite(I, clamp(texelFetch(u_albedo, p, 0).rgb, 0.0, 1.0), m);   // Decomposition.albedo
    } else if (view == 4) {
        outc = composite(I, texelFetch(u_normals, p, 0).rgb * 0.5 + 0.5, m);
    } else if (m <= 0.0) {
        outc = I;                       // outside the face: the photo, nothing else is read
    } else {
        vec3 face = vec3(0.0);
        vec4 nk = texelFetch(u_normals, p, 0);
#if PATH == 1
        float kw = 0.0;
#elif PATH == 2
        float kw = 1.0;
#else
        float kw = (view == 5) ? 0.0 : texelFetch(u_weight, p, 0).r;   // the ratio weight; 1 (most of a hybrid face): the ratio alone
#endif
#if PATH != 2
        if (kw < 1.0) {
            if (MODE == 0) {
                vec4 b0 = texelFetch(u_b0, p, 0);
                vec4 b1 = texelFetch(u_b1, p, 0);
                vec4 k = texelFetch(u_ratio, p, 0);
                vec3 target = shade(b0, b1, k.a);
                if (view == 5 || DETAIL == 0) {
                    face = target;
                } else {
                    face = k.rgb * (max(target, 0.0) + u_eps);
                }
            } else {
                vec3 E = irradiance(nk.rgb);
                if (view == 5) {
                    face = E;
                } else {
                    face = texelFetch(u_albedo, p, 0).rgb * E;
                    if (DETAIL == 1) {
                        vec3 G = texelFetch(u_blur, p, 0).rgb;
                        face *= clamp((I + u_detail_eps) / (G + u_detail_eps), 0.0, u_detail_max);
                    }
                }
            }
        }
#endif
#if PATH != 1
        if (kw > 0.0) {
            float r = (max(luminance_irradiance(nk.rgb), 0.0) + u_neps) / nk.a;
            vec3 ratio = I * min(r * u_tint, vec3(u_ratio_max));
#if PATH == 2
            face = ratio;
#else
            face = (kw < 1.0) ? mix(face, ratio, kw) : ratio;
#endif
        }
#endif
        outc = composite(I, face, m);
#if FIELD
        if (view == 0) {
            vec2 fw = texelFetch(u_fieldw, p, 0).rg;
            if (fw.r > 0.0) {
                vec2 uv = (vec2(p - u_field_box.xy) + 0.5) / vec2(u_field_box.zw - u_field_box.xy);
                vec4 c0 = texture(u_field0, uv);
                vec4 c1 = texture(u_field1, uv);
                vec4 c2 = texture(u_field2, uv);
                float pr = c0.x * u_dl[0] + c0.y * u_dl[1] + c0.z * u_dl[2] + c0.w * u_dl[3]
                         + c1.x * u_dl[4] + c1.y * u_dl[5] + c1.z * u_dl[6] + c1.w * u_dl[7] + c2.x * u_dl[8];
                vec3 change = c2.y * (u_tint - 1.0) + pr * u_tint;
                vec3 fac = clamp(1.0 + fw.g * change, 0.0, u_ratio_max);
                outc = clamp(outc + fw.r * (I * fac - outc), 0.0, 1.0);
            }
        }
#endif
    }
#if EXPOSURE
    outc = clamp(outc * u_exposure_scale, 0.0, 1.0);
#endif
#if GAMMA
    outc = vec3(outc.r > 0.0 ? pow(outc.r, u_inv_gamma) : 0.0,
                outc.g > 0.0 ? pow(outc.g, u_inv_gamma) : 0.0,
                outc.b > 0.0 ? pow(outc.b, u_inv_gamma) : 0.0);
#endif
    f_color = vec4(outc, 1.0);
}
