#version 430
// Vicinity shading (docs/method.md, step 4) and halos (step 5) over RC (step 6), one invocation per
// pixel: effects/numba_backend.py's _effects_band with the window sums taken from the exact
// integer tables of sat_scan.comp.glsl. V_C / H_C: channels of the vicinity / halo tables.
// GIVEN_DARK: vicinity shading takes an occlusion operator's darkening from u_given (eq. 5
// with dark given, in place of eq. 6-7), as effects/numba_backend.py does with darkening.
#include "uint64.glsl"

layout(local_size_x = 16, local_size_y = 16) in;

layout(rgba32f, binding = 0) readonly uniform image2D u_color;
layout(r32f, binding = 1) readonly uniform image2D u_depth;
layout(r32i, binding = 2) readonly uniform iimage2D u_ids;
layout(rgba32f, binding = 3) writeonly uniform image2D u_out;
#ifdef GIVEN_DARK
layout(r32f, binding = 4) readonly uniform image2D u_given;
#endif
layout(std430, binding = 3) readonly buffer SatV { uvec2 sat_v[]; };
layout(std430, binding = 4) readonly buffer SatH { uvec2 sat_h[]; };
layout(std430, binding = 5) readonly buffer SelV { uint sel_v[]; };
layout(std430, binding = 6) readonly buffer SelH { uint sel_h[]; };

uniform ivec2 u_size;
uniform vec3 u_background;
uniform bool v_on;
uniform int v_nsel;
uniform int v_size;
uniform float v_factor;
uniform float v_power;
uniform vec3 v_color;
uniform bool h_on;
uniform int h_nsel;
uniform int h_size;
uniform float h_weight;
uniform vec3 h_color;
uniform bool h_blend;

const float Q = 16777216.0;

int idx_v(int y, int x, int c) {
    return (y * (u_size.x + 1) + x) * V_C + c;
}

int idx_h(int y, int x, int c) {
    return (y * (u_size.x + 1) + x) * H_C + c;
}

void main() {
    ivec2 pix = ivec2(gl_GlobalInvocationID.xy);
    if (pix.x >= u_size.x || pix.y >= u_size.y) return;
    int x = pix.x, y = pix.y, w = u_size.x, hgt = u_size.y;
    vec4 rc = imageLoad(u_color, pix);
    vec3 f = clamp(rc.rgb + (1.0 - rc.a) * u_background, 0.0, 1.0);
    float z = imageLoad(u_depth, pix).r;
    int i = imageLoad(u_ids, pix).r;
    bool in_v = z < 1.0 && (v_nsel == 0 || (i >= 0 && i < v_nsel && sel_v[i] != 0u));
    bool in_h = z < 1.0 && (h_nsel == 0 || (i >= 0 && i < h_nsel && sel_h[i] != 0u));
#ifdef GIVEN_DARK
    float given = imageLoad(u_given, pix).r;
    if (given > 0.0) f = clamp(f - given * v_color, 0.0, 1.0);
#endif
    if (v_on && in_v) {
        int y0 = max(y - v_size, 0), y1 = min(y + v_size, hgt - 1) + 1;
        int x0 = max(x - v_size, 0), x1 = min(x + v_size, w - 1) + 1;
        uint n = BOX64(sat_v, idx_v, 1, y0, x0, y1, x1).x;
        if (n > 0u) {
            float avg = to_float(BOX64(sat_v, idx_v, 0, y0, x0, y1, x1)) / Q / float(n);
            float diff = avg - (1.0 - z);
            if (diff > 0.0) {
                float dark = v_factor * pow(diff, v_power);
                f = clamp(f - dark * v_color, 0.0, 1.0);
            }
        }
    }
    if (h_on && !in_h) {
        int y0 = max(y - h_size, 0), y1 = min(y + h_size, hgt - 1) + 1;
        int x0 = max(x - h_size, 0), x1 = min(x + h_size, w - 1) + 1;
        uint n = BOX64(sat_h, idx_h, 1, y0, x0, y1, x1).x;
        if (n > 0u) {
            uvec2 sum_q = BOX64(sat_h, idx_h, 0, y0, x0, y1, x1);
            float sum_d = to_float(sum_q) / Q;
            float resolution = float((y1 - y0) * (x1 - x0));
            float dark = (sum_d / float(n)) * h_weight * float(n) / resolution;
            vec3 hc = h_color;
#if H_C == 5
            if (sum_q != uvec2(0u)) {
                hc = vec3(to_float(BOX64(sat_h, idx_h, 2, y0, x0, y1, x1)),
                          to_float(BOX64(sat_h, idx_h, 3, y0, x0, y1, x1)),
                          to_float(BOX64(sat_h, idx_h, 4, y0, x0, y1, x1))) / to_float(sum_q);
            }
#endif
            if (h_blend) {
                float t = clamp(dark, 0.0, 1.0);
                f = (1.0 - t) * f + t * hc;
            } else {
                f += dark * hc;
            }
            f = clamp(f, 0.0, 1.0);
        }
    }
    imageStore(u_out, pix, vec4(f, 1.0));
}
