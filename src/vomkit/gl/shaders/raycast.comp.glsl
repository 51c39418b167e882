#version 430
// Ray casting, one invocation per pixel: the numba kernel (raycaster/numba_backend.py) line for
// line (gradient from one neighbourhood, integer specular power), so that the two backends
// make the same buffers. Defines set by gl/raycast.py:
//   VOLUME_SAMPLER, LABEL_SAMPLER: sampler3D / isampler3D / usampler3D for the voxel types;
//   RAYS_FROM_FRAME: generate the rays here from the view frame (camera.generate_rays and
//   raycaster/setup.py in float32) instead of reading the per-pixel set-up from an SSBO.
// Trilinear interpolation is done by hand from texelFetch (8 fetches), not by the texture
// unit: hardware filtering weights have 8 fractional bits, which moves the threshold crossing
// (depth) and the gradient away from the CPU's results.
layout(local_size_x = 8, local_size_y = 8) in;

uniform VOLUME_SAMPLER u_volume;
uniform LABEL_SAMPLER u_labels;
uniform usampler3D u_occupancy;
// Phong at the voxels (u_at_voxels): each voxel's normal code (raycaster/normals.py) and
// every code's (diffuse factor, specular term) this frame.
uniform usampler3D u_codes;
layout(std430, binding = 3) readonly buffer Terms { vec2 terms[]; };
layout(std430, binding = 0) readonly buffer Lut { vec4 lut[]; };
layout(std430, binding = 1) readonly buffer Rays { vec4 rays[]; };  // 4 vec4 per pixel
// Pre-integration (u_preint): the integrals of transfer.segment_integrals, (T, K_r, K_g, K_b)
// per entry e as three vec4: seg[3e] their float32 value, seg[3e + 1] what float32 leaves
// of it (the two sum to the float64 integral), seg[3e + 2] the entry's own difference
// (entry e + 1 minus entry e). A difference between two table positions is then exact to
// float32's precision of the difference itself, not of the integrals (up to about 2e6).
layout(std430, binding = 2) readonly buffer Seg { vec4 seg[]; };
layout(rgba32f, binding = 0) writeonly uniform image2D u_color;
layout(r32f, binding = 1) writeonly uniform image2D u_depth;
layout(r32i, binding = 2) writeonly uniform iimage2D u_ids;
// The normal buffer (RayBuffers.normal, xyz; w = 0), bound and written only when u_normals.
layout(rgba32f, binding = 3) writeonly uniform image2D u_normal;

uniform ivec2 u_size;  // (width, height)
uniform ivec3 u_dims;  // (nx, ny, nz)
uniform int u_nlut;
uniform float u_lut_lo;
uniform float u_lut_inv;
uniform float u_step;
uniform float u_threshold;
uniform float u_termination;
uniform int u_id_steps;
uniform bool u_has_labels;
uniform bool u_shade;
uniform bool u_at_voxels;  // Phong's terms at the voxels, interpolated (u_codes, terms)
uniform bool u_normals;  // also write u_normal
uniform float u_ka;
uniform float u_kd;
uniform float u_ks;
uniform float u_shininess;
uniform int u_shininess_int;  // whole shininess (fast path), else -1
uniform mat3 u_gmat;
uniform vec3 u_light;
uniform bool u_skip;
uniform int u_block;
uniform bool u_preint;
uniform float u_seg_len;  // a segment's length in voxels of opacity unit
// Depth refinement (RaycastParams.refine_depth): fine samples a voxel (0: off), those of its
// first round, at most so many a step in it, and the samples each later round takes in the
// length of one of the round before (numba_backend._refined_crossing).
uniform int u_refine;
uniform int u_refine_coarse;
uniform int u_refine_max;
uniform int u_refine_split;

#ifdef RAYS_FROM_FRAME
uniform vec3 u_center;
uniform vec3 u_forward;
uniform vec3 u_right;
uniform vec3 u_up;
uniform float u_distance;
uniform float u_half_height;
uniform bool u_perspective;
uniform mat3 u_inv3;  // world -> voxel index (x, y, z)
uniform vec3 u_inv_t;
uniform bool u_crop_on;  // clip the rays to the crop box [u_crop_lo, u_crop_hi] (world mm)
uniform vec3 u_crop_lo;
uniform vec3 u_crop_hi;
uniform float u_zmin;
uniform float u_extent;
uniform bool u_jitter_on;
uniform sampler2D u_jitter;  // r32f, pixel_jitter() of raycaster/setup.py
#endif

float voxel(int i, int j, int k) {
    return float(texelFetch(u_volume, ivec3(i, j, k), 0).r);
}

float trilinear(vec3 p) {
    vec3 q = clamp(p, vec3(0.0), vec3(u_dims - 1));
    ivec3 b = min(ivec3(q), u_dims - 2);
    vec3 f = q - vec3(b);
    int i = b.x, j = b.y, k = b.z;
    float c00 = voxel(i, j, k) * (1.0 - f.x) + voxel(i + 1, j, k) * f.x;
    float c01 = voxel(i, j + 1, k) * (1.0 - f.x) + voxel(i + 1, j + 1, k) * f.x;
    float c10 = voxel(i, j, k + 1) * (1.0 - f.x) + voxel(i + 1, j, k + 1) * f.x;
    float c11 = voxel(i, j + 1, k + 1) * (1.0 - f.x) + voxel(i + 1, j + 1, k + 1) * f.x;
    float c0 = c00 * (1.0 - f.y) + c01 * f.y;
    float c1 = c10 * (1.0 - f.y) + c11 * f.y;
    return c0 * (1.0 - f.z) + c1 * f.z;
}

// Value and gradient (per voxel index) from one neighbourhood, as the numba kernel's
// _cell_gradient: the trilinear interpolation of per-voxel central differences (edges
// clamped), 32 fetches.
float trilinear_gradient(vec3 p, out vec3 grad) {
    vec3 q = clamp(p, vec3(0.0), vec3(u_dims - 1));
    ivec3 b = min(ivec3(q), u_dims - 2);
    vec3 g = q - vec3(b);
    vec3 u = 1.0 - g;
    int i = b.x, j = b.y, k = b.z;
    int im = max(i - 1, 0), ip = min(i + 2, u_dims.x - 1);
    int jm = max(j - 1, 0), jp = min(j + 2, u_dims.y - 1);
    int km = max(k - 1, 0), kp = min(k + 2, u_dims.z - 1);
    float a000 = voxel(i, j, k), a001 = voxel(i + 1, j, k);
    float a010 = voxel(i, j + 1, k), a011 = voxel(i + 1, j + 1, k);
    float a100 = voxel(i, j, k + 1), a101 = voxel(i + 1, j, k + 1);
    float a110 = voxel(i, j + 1, k + 1), a111 = voxel(i + 1, j + 1, k + 1);
    float v = ((a000 * u.x + a001 * g.x) * u.y + (a010 * u.x + a011 * g.x) * g.y) * u.z
        + ((a100 * u.x + a101 * g.x) * u.y + (a110 * u.x + a111 * g.x) * g.y) * g.z;
    // d/dx at the 8 corners: corner x = i uses (i+1, i-1), corner x = i+1 uses (i+2, i).
    float x00 = (a001 - voxel(im, j, k)) * u.x + (voxel(ip, j, k) - a000) * g.x;
    float x01 = (a011 - voxel(im, j + 1, k)) * u.x + (voxel(ip, j + 1, k) - a010) * g.x;
    float x10 = (a101 - voxel(im, j, k + 1)) * u.x + (voxel(ip, j, k + 1) - a100) * g.x;
    float x11 = (a111 - voxel(im, j + 1, k + 1)) * u.x + (voxel(ip, j + 1, k + 1) - a110) * g.x;
    grad.x = 0.5 * ((x00 * u.y + x01 * g.y) * u.z + (x10 * u.y + x11 * g.y) * g.z);
    float y00 = (a010 - voxel(i, jm, k)) * u.y + (voxel(i, jp, k) - a000) * g.y;
    float y01 = (a011 - voxel(i + 1, jm, k)) * u.y + (voxel(i + 1, jp, k) - a001) * g.y;
    float y10 = (a110 - voxel(i, jm, k + 1)) * u.y + (voxel(i, jp, k + 1) - a100) * g.y;
    float y11 = (a111 - voxel(i + 1, jm, k + 1)) * u.y + (voxel(i + 1, jp, k + 1) - a101) * g.y;
    grad.y = 0.5 * ((y00 * u.x + y01 * g.x) * u.z + (y10 * u.x + y11 * g.x) * g.z);
    float z00 = (a100 - voxel(i, j, km)) * u.z + (voxel(i, j, kp) - a000) * g.z;
    float z01 = (a101 - voxel(i + 1, j, km)) * u.z + (voxel(i + 1, j, kp) - a001) * g.z;
    float z10 = (a110 - voxel(i, j + 1, km)) * u.z + (voxel(i, j + 1, kp) - a010) * g.z;
    float z11 = (a111 - voxel(i + 1, j + 1, km)) * u.z + (voxel(i + 1, j + 1, kp) - a011) * g.z;
    grad.z = 0.5 * ((z00 * u.x + z01 * g.x) * u.y + (z10 * u.x + z11 * g.x) * g.y);
    return v;
}

// Phong at the voxels: the terms of the 8 voxels around p, interpolated (the numba
// kernel's _corner_terms and _trilinear8).
vec2 voxel_terms(vec3 p) {
    vec3 q = clamp(p, vec3(0.0), vec3(u_dims - 1));
    ivec3 b = min(ivec3(q), u_dims - 2);
    vec3 g = q - vec3(b);
    vec3 u = 1.0 - g;
    vec2 t000 = terms[texelFetch(u_codes, b, 0).r];
    vec2 t001 = terms[texelFetch(u_codes, b + ivec3(1, 0, 0), 0).r];
    vec2 t010 = terms[texelFetch(u_codes, b + ivec3(0, 1, 0), 0).r];
    vec2 t011 = terms[texelFetch(u_codes, b + ivec3(1, 1, 0), 0).r];
    vec2 t100 = terms[texelFetch(u_codes, b + ivec3(0, 0, 1), 0).r];
    vec2 t101 = terms[texelFetch(u_codes, b + ivec3(1, 0, 1), 0).r];
    vec2 t110 = terms[texelFetch(u_codes, b + ivec3(0, 1, 1), 0).r];
    vec2 t111 = terms[texelFetch(u_codes, b + ivec3(1, 1, 1), 0).r];
    return ((t000 * u.x + t001 * g.x) * u.y + (t010 * u.x + t011 * g.x) * g.y) * u.z
        + ((t100 * u.x + t101 * g.x) * u.y + (t110 * u.x + t111 * g.x) * g.y) * g.z;
}

// base ** n for a whole n >= 0 by squaring (the numba kernel's _int_power).
float int_power(float base, int n) {
    float result = 1.0;
    while (n > 0) {
        if ((n & 1) != 0) result *= base;
        base *= base;
        n >>= 1;
    }
    return result;
}

// Phong at the samples: (diffuse factor, specular term) of the world gradient w, two-sided
// (the numba kernel's _phong).
vec2 sample_terms(vec3 w, vec3 h) {
    float gl = length(w);
    if (!(gl > 1e-12)) return vec2(u_ka + u_kd, 0.0);
    float ndl = abs(dot(w, u_light)) / gl;
    float ndh = abs(dot(w, h)) / gl;
    float spec;
    if (u_ks == 0.0) {
        spec = 0.0;
    } else if (u_shininess_int >= 0) {
        spec = u_ks * int_power(ndh, u_shininess_int);
    } else {
        spec = ndh > 0.0 ? u_ks * pow(ndh, u_shininess) : 0.0;
    }
    return vec2(u_ka + u_kd * ndl, spec);
}

// The integrals' difference from table position (j, fj) to (i, fi) (entries and fractions).
vec4 seg_difference(int i, float fi, int j, float fj) {
    return (seg[3 * i] - seg[3 * j]) + (seg[3 * i + 1] - seg[3 * j + 1])
        + fi * seg[3 * i + 2] - fj * seg[3 * j + 2];
}

// The table opacity (a step's) of the trilinear value at voxel point p.
float opacity_at(vec3 p) {
    float u = clamp((trilinear(p) - u_lut_lo) * u_lut_inv, 0.0, float(u_nlut) - 1.0);
    int li = min(int(u), u_nlut - 2);
    float f = u - float(li);
    return lut[li].a * (1.0 - f) + lut[li + 1].a * f;
}

// One round of numba_backend._fine_crossing (_fine_round): count samples, per a step, from
// base steps past p on, ext summed before them. Returns the number of the first whose length
// reaches need (-1: none); start, ext, ahead, last_start, last_ext as there.
int fine_round(vec3 p, vec3 v, float need, float ext_in, float base, int per, int count,
               out float start_out, out float ext_out, out float ahead,
               out float last_start, out float last_ext) {
    float target = exp(-(need - ext_in) * float(per));
    float product = 1.0, last = 1.0;
    ahead = base;
    last_start = base;
    for (int m = 0; m < count; m++) {
        float start = base + float(m) / float(per);
        ahead = start + 0.5 / float(per);
        float clear = 1.0 - clamp(opacity_at(p + ahead * v), 0.0, 1.0);
        if (product * clear <= target) {
            start_out = start;
            ext_out = ext_in - log(product) / float(per);
            last_ext = ext_in - log(last) / float(per);
            return m;
        }
        last = product;
        last_start = start;
        product *= clear;
    }
    start_out = base;
    ext_out = ext_in;
    last_ext = ext_in;
    return -1;
}

// numba_backend._refined_crossing and _fine_crossing: how far past the sample at p (step v,
// acc0 accumulated before it), in steps, the fine samples find the crossing of the
// threshold (0: none does).
float refined_crossing(vec3 p, vec3 v, float acc0, int back) {
    float rest = 1.0 - u_threshold;
    if (rest <= 0.0 || acc0 >= u_threshold) return 0.0;
    // (less a little: a whole number of samples a step whatever the rounding of v)
    int n = clamp(int(ceil(length(v) * float(u_refine_coarse) - 1e-3)), 1, u_refine_max);
    int finest = n * max(u_refine / u_refine_coarse, 1);
    float need = log((1.0 - acc0) / rest);
    if (back > 0) {
        float a = opacity_at(p - v);
        if (a > 0.0 && a < 1.0) need -= log(1.0 - a);
    }
    float start, ext, ahead, ls, le;
    int m = fine_round(p, v, need, 0.0, -0.5 - float(back), n, n * (2 + back), start, ext,
                       ahead, ls, le);
    if (m < 0) return 0.0;
    int per = n;
    while (per < finest) {
        bool before = m > 0;
        per *= u_refine_split;
        float start2, ext2, ahead2, ls2, le2;
        m = fine_round(p, v, need, ext, start, per, u_refine_split, start2, ext2, ahead2, ls2,
                       le2);
        if (m == 0 && before) {  // reached at once: it may lie in the length before
            m = fine_round(p, v, need, le, ls, per, 2 * u_refine_split, start2, ext2, ahead2,
                           ls2, le2);
        }
        if (m < 0) return ahead2;
        start = start2;
        ext = ext2;
        ahead = ahead2;
        ls = ls2;
        le = le2;
    }
    return ahead;
}

int nearest_label(vec3 p) {
    ivec3 idx = clamp(ivec3(floor(p + 0.5)), ivec3(0), u_dims - 1);
    return int(texelFetch(u_labels, idx, 0).r);
}

void main() {
    ivec2 pix = ivec2(gl_GlobalInvocationID.xy);
    if (pix.x >= u_size.x || pix.y >= u_size.y) return;
    int col = pix.x, row = pix.y;
    vec3 o, d, view_dir;
    float t0, t1, z0, dz;
#ifdef RAYS_FROM_FRAME
    float aspect = float(u_size.x) / float(u_size.y);
    float xs = ((float(col) + 0.5) / float(u_size.x) * 2.0 - 1.0) * aspect * u_half_height;
    float ys = (1.0 - (float(row) + 0.5) / float(u_size.y) * 2.0) * u_half_height;
    vec3 plane = u_center + xs * u_right + ys * u_up;
    vec3 origin_w;
    if (u_perspective) {
        origin_w = u_center - u_distance * u_forward;
        view_dir = normalize(plane - origin_w);
    } else {
        origin_w = plane - u_distance * u_forward;
        view_dir = u_forward;
    }
    o = u_inv3 * origin_w + u_inv_t;
    d = u_inv3 * view_dir;
    // Slab intersection with the box of voxel centres [0, n-1] (raycaster/setup.py).
    vec3 hi = vec3(u_dims - 1);
    float tmin = 0.0, tmax = 3.0e38;
    bool miss = false;
    for (int a = 0; a < 3; a++) {
        if (d[a] == 0.0) {
            miss = miss || o[a] < 0.0 || o[a] > hi[a];
        } else {
            float inv_d = 1.0 / d[a];
            float ta = (0.0 - o[a]) * inv_d;
            float tb = (hi[a] - o[a]) * inv_d;
            tmin = max(tmin, min(ta, tb));
            tmax = min(tmax, max(ta, tb));
        }
    }
    if (u_crop_on) {
        // The crop box's slabs in world mm (vomkit.crop.clip_interval, raycaster/setup.py).
        for (int a = 0; a < 3; a++) {
            if (view_dir[a] == 0.0) {
                miss = miss || origin_w[a] < u_crop_lo[a] || origin_w[a] > u_crop_hi[a];
            } else {
                float inv_d = 1.0 / view_dir[a];
                float ta = (u_crop_lo[a] - origin_w[a]) * inv_d;
                float tb = (u_crop_hi[a] - origin_w[a]) * inv_d;
                tmin = max(tmin, min(ta, tb));
                tmax = min(tmax, max(ta, tb));
            }
        }
    }
    t0 = tmin;
    t1 = miss ? -1.0 : tmax;
    z0 = (dot(origin_w, u_forward) - u_zmin) / u_extent;
    dz = dot(view_dir, u_forward) / u_extent;
    if (u_jitter_on) t0 += texelFetch(u_jitter, pix, 0).r * u_step;
    // The ray's step and samples (RaySetup.steps, sample_counts): pre-integrated, its path
    // in the fewest whole segments of at most u_step (rays.whole_segments), the last sample
    // at the exit; else u_step from the entry to the last sample at or before the exit.
    float ray_step = u_step;
    int n_steps = t1 >= t0 ? int(floor((t1 - t0) / u_step)) + 1 : 0;
    if (u_preint && t1 > t0) {
        float span = t1 - t0;
        float m = max(ceil(span / u_step * (1.0 - 1e-5)), 1.0);  // WHOLE_SLACK in float32
        ray_step = span / m;
        n_steps = int(m) + 1;
    }
#else
    int base = 4 * (row * u_size.x + col);
    vec4 r0 = rays[base], r1 = rays[base + 1], r2 = rays[base + 2], r3 = rays[base + 3];
    o = r0.xyz;
    t0 = r0.w;
    d = r1.xyz;
    t1 = r1.w;
    view_dir = r2.xyz;
    z0 = r2.w;
    dz = r3.x;
    float ray_step = r3.y;
    int n_steps = int(r3.z);
#endif
    vec4 acc = vec4(0.0);
    float hit_z = 1.0;
    int hit_id = 0;
    bool hit = false;
    vec3 nsum = vec3(0.0);  // the normal's compositing-weighted sum (u_normals)
    vec3 h = u_light - view_dir;
    float hn = length(h);
    if (hn > 0.0) h /= hn;
    int s = 0;
    // Pre-integration: the sample before (table position, its entry and fraction, number).
    float pu = 0.0, pf = 0.0;
    int pi = 0, pidx = -2;
    while (s < n_steps) {
        float t = t0 + float(s) * ray_step;
        vec3 p = o + t * d;
        if (u_skip) {
            // The cell the trilinear sample reads, hence its block.
            ivec3 cell = min(ivec3(clamp(p, vec3(0.0), vec3(u_dims - 1))), u_dims - 2);
            ivec3 blk = cell / u_block;
            if (texelFetch(u_occupancy, blk, 0).r == 0u) {
                // Jump to the first regular sample past this block's box.
                float t_out = 3.0e38;
                bool bounded = false;
                for (int a = 0; a < 3; a++) {
                    if (d[a] > 0.0) {
                        t_out = min(t_out, (float((blk[a] + 1) * u_block) - o[a]) / d[a]);
                        bounded = true;
                    } else if (d[a] < 0.0) {
                        t_out = min(t_out, (float(blk[a] * u_block) - o[a]) / d[a]);
                        bounded = true;
                    }
                }
                if (!bounded) break;
                int s_next = int(ceil((t_out - t0) / ray_step));
                s = s_next > s ? s_next : s + 1;
                continue;
            }
        }
        vec3 g = vec3(0.0);
        // The gradient where shading or the normal (up to the depth sample) needs it.
        bool want_grad = (u_shade && !u_at_voxels) || (u_normals && !hit);
        float v = want_grad ? trilinear_gradient(p, g) : trilinear(p);
        float u = clamp((v - u_lut_lo) * u_lut_inv, 0.0, float(u_nlut) - 1.0);
        int li = min(int(u), u_nlut - 2);
        float f = u - float(li);
        vec4 rgba;
        float a;
        float sigma = 0.0;
        if (u_preint) {
            // The segment from the sample before (the numba kernel's): where that sample was
            // skipped, its value now.
            bool front = pidx == s - 1;
            if (!front && s > 0) {
                float vp = trilinear(o + (t - ray_step) * d);
                pu = clamp((vp - u_lut_lo) * u_lut_inv, 0.0, float(u_nlut) - 1.0);
                pi = min(int(pu), u_nlut - 2);
                pf = pu - float(pi);
                front = true;
            }
            vec4 diff = vec4(0.0);
            float slope = 0.0;
            if (front) {
                float du = u - pu;
                if (abs(du) < 1e-3) {  // numba_backend.SEGMENT_FLAT: the entry's own slopes
                    diff = seg[3 * li + 2];
                    slope = diff.x;
                } else {
                    diff = seg_difference(li, f, pi, pf);
                    slope = diff.x / du;
                }
            }
            pu = u;
            pi = li;
            pf = f;
            pidx = s;
            if (!(slope > 0.0)) {
                s += 1;
                continue;
            }
            sigma = u_seg_len * (ray_step / u_step) * slope;
            a = 1.0 - exp(-sigma);
            rgba = vec4(diff.yzw / diff.x, a);
        } else {
            rgba = lut[li] * (1.0 - f) + lut[li + 1] * f;
            a = rgba.a;
            if (a <= 0.0) {
                s += 1;
                continue;
            }
        }
        float a0 = acc.a;
        vec3 c = rgba.rgb;
        float wgt = (1.0 - acc.a) * a;
        vec3 w = vec3(0.0);
        if (want_grad) {
            w = u_gmat * g;
            if (u_normals && !hit) {
                // Each sample's gradient turned to face the viewer, weighted.
                if (dot(w, view_dir) > 0.0) {
                    nsum -= wgt * w;
                } else {
                    nsum += wgt * w;
                }
            }
        }
        if (u_shade && u_at_voxels) {
            vec2 dt = voxel_terms(p);
            // A segment: the mean of its two ends' terms (the numba kernel's trapezoid rule).
            if (u_preint) dt = 0.5 * (dt + voxel_terms(o + (t - ray_step) * d));
            c = c * dt.x + dt.y;
        } else if (u_shade) {
            vec2 dt = sample_terms(w, h);
            if (u_preint) {  // a segment: the mean of its two ends' terms, as at the voxels
                vec3 gf;
                trilinear_gradient(o + (t - ray_step) * d, gf);
                dt = 0.5 * (dt + sample_terms(u_gmat * gf, h));
            }
            c = c * dt.x + dt.y;
        }
        acc.rgb += wgt * c;
        acc.a += wgt;
        if (!hit && acc.a >= u_threshold) {
            hit = true;
            float th = t;
            if (u_preint && u_threshold < 1.0) {
                // The crossing inside the segment, its extinction taken as even along it.
                float x = log((1.0 - a0) / (1.0 - u_threshold)) / sigma;
                th = t - (1.0 - min(x, 1.0)) * ray_step;
            } else if (!u_preint && u_refine > 0) {
                // Point sampling: finer samples through this sample's step.
                th = t + refined_crossing(p, d * u_step, a0, s > 0 ? 1 : 0) * u_step;
            }
            hit_z = clamp(z0 + th * dz, 0.0, 1.0);
            if (u_has_labels) {
                hit_id = nearest_label(o + th * d);
                for (int m = 1; hit_id == 0 && m <= u_id_steps; m++) {
                    hit_id = nearest_label(o + (th + float(m) * ray_step) * d);
                }
            }
        }
        if (acc.a >= u_termination) break;
        s += 1;
    }
    imageStore(u_color, pix, min(acc, vec4(1.0)));
    imageStore(u_depth, pix, vec4(hit_z));
    imageStore(u_ids, pix, ivec4(hit_id));
    if (u_normals) {
        vec3 nrm = vec3(0.0);
        if (hit) {
            float nl = length(nsum);
            // No gradient up to the depth sample: face the viewer.
            nrm = nl > 1e-12 ? nsum / nl : -view_dir;
        }
        imageStore(u_normal, pix, vec4(nrm, 0.0));
    }
}
