#version 430
// One pass of the summed-area tables (docs/method.md, step 2) as a parallel prefix sum: one workgroup
// per row (SCAN_ROWS) or per column, each invocation sums a contiguous chunk, the chunk
// totals are scanned in shared memory (Hillis-Steele), then each chunk is written with its
// offset. Tables are padded, (H+1) x (W+1) x C entries, row 0 and column 0 zero.
// Channels (C): 0 = nearness d quantized to 2^24 levels, 1 = the mask m, and with
// HALO_COLORS 2..4 = d * halo_color(id) quantized the same way. Every entry is an unsigned
// 64-bit integer (uint64.glsl), so no window sum ever loses precision (the paper's "long
// integers"); a float32 table of a 512x512 map would keep only ~3 digits of a window.
#include "uint64.glsl"

#define WG 256
layout(local_size_x = WG) in;

layout(r32f, binding = 1) readonly uniform image2D u_depth;
layout(r32i, binding = 2) readonly uniform iimage2D u_ids;
layout(std430, binding = 3) buffer Sat { uvec2 sat[]; };
layout(std430, binding = 5) readonly buffer Selected { uint selected[]; };
layout(std430, binding = 6) readonly buffer Colors { vec4 colors[]; };
uniform ivec2 u_size;  // (width, height)
uniform int u_nsel;  // 0: every foreground pixel
uniform int u_ncolors;
uniform vec3 u_base_color;

const float Q = 16777216.0;  // 2^24 levels of nearness
shared uvec2 s_part[WG * C];

int idx(int y, int x, int c) {
    return (y * (u_size.x + 1) + x) * C + c;
}

#ifdef SCAN_ROWS
void load(int y, int x, out uvec2 v[C]) {
    float z = imageLoad(u_depth, ivec2(x, y)).r;
    int i = imageLoad(u_ids, ivec2(x, y)).r;
    bool on = z < 1.0 && (u_nsel == 0 || (i >= 0 && i < u_nsel && selected[i] != 0u));
    for (int c = 0; c < C; c++) v[c] = uvec2(0u);
    if (on) {
        float d = 1.0 - z;
        v[0] = uvec2(uint(d * Q + 0.5), 0u);
        v[1] = uvec2(1u, 0u);
#ifdef HALO_COLORS
        vec3 col = (i >= 0 && i < u_ncolors) ? colors[i].rgb : u_base_color;
        for (int c = 0; c < 3; c++) v[2 + c] = uvec2(uint(d * col[c] * Q + 0.5), 0u);
#endif
    }
}
#endif

void main() {
    int line = int(gl_WorkGroupID.x);
    int tid = int(gl_LocalInvocationID.x);
#ifdef SCAN_ROWS
    int n = u_size.x;
#else
    int n = u_size.y;
#endif
    int chunk = (n + WG - 1) / WG;
    int a = min(tid * chunk, n);
    int b = min(a + chunk, n);
    uvec2 v[C];
    uvec2 acc[C];
    for (int c = 0; c < C; c++) acc[c] = uvec2(0u);
    for (int k = a; k < b; k++) {
#ifdef SCAN_ROWS
        load(line, k, v);
#else
        for (int c = 0; c < C; c++) v[c] = sat[idx(k + 1, line + 1, c)];
#endif
        for (int c = 0; c < C; c++) acc[c] = add64(acc[c], v[c]);
    }
    for (int c = 0; c < C; c++) s_part[tid * C + c] = acc[c];
    barrier();
    for (int off = 1; off < WG; off <<= 1) {
        uvec2 tmp[C];
        for (int c = 0; c < C; c++) tmp[c] = tid >= off ? s_part[(tid - off) * C + c] : uvec2(0u);
        barrier();
        for (int c = 0; c < C; c++) s_part[tid * C + c] = add64(s_part[tid * C + c], tmp[c]);
        barrier();
    }
    for (int c = 0; c < C; c++) acc[c] = tid > 0 ? s_part[(tid - 1) * C + c] : uvec2(0u);
    for (int k = a; k < b; k++) {
#ifdef SCAN_ROWS
        load(line, k, v);
        for (int c = 0; c < C; c++) {
            acc[c] = add64(acc[c], v[c]);
            sat[idx(line + 1, k + 1, c)] = acc[c];
        }
#else
        for (int c = 0; c < C; c++) {
            acc[c] = add64(acc[c], sat[idx(k + 1, line + 1, c)]);
            sat[idx(k + 1, line + 1, c)] = acc[c];
        }
#endif
    }
}
