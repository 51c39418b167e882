#version 430
// vom-volume's darkening (occlusion/volume_field.py, step 4), one invocation per pixel:
// _term_kernel in float32. The fields are 3D textures of their cells (z, y, x arrays, texel
// (i, j, k) = cell [k, j, i]), interpolated by hand as on the CPU: the texture unit's
// trilinear weights have 8 fractional bits (llvmpipe's and NVIDIA's), which moved 1-2% of a
// real scan's terms by more than 0.02 (a trace step's exit taken differently). A lookup
// beyond the outer cell centres is 0, as on the CPU. Writes dark = factor * term^power
// (eq. 7; the caller gives factor / 4 for this fraction operator), 0 off the selection.

layout(local_size_x = 16, local_size_y = 16) in;

layout(r32f, binding = 1) readonly uniform image2D u_depth;
layout(r32i, binding = 2) readonly uniform iimage2D u_ids;
layout(rgba32f, binding = 3) readonly uniform image2D u_normal;
layout(r32f, binding = 4) writeonly uniform image2D u_dark;
layout(std430, binding = 5) readonly buffer Sel { uint sel[]; };
layout(std430, binding = 7) readonly buffer Axes { float axes[]; };  // xs (W), then ys (H)

uniform sampler3D u_dist;  // R8: distance to the outside / (255 u_unit) mm
uniform sampler3D u_box0;  // R32F: the nested boxes' means, outer first
uniform sampler3D u_box1;
uniform sampler3D u_box2;

uniform ivec2 u_size;
uniform int u_nsel;
uniform float u_z_offset;
uniform float u_extent;
uniform float u_focal;
uniform bool u_perspective;
uniform vec3 u_view_to_world[3];  // rows of the (3, 3) view -> world rotation
uniform vec4 u_march_view[3];     // rows of the (3, 4) view mm -> march field cells
uniform vec3 u_march_dir[3];      // rows of world directions -> march field cells
uniform vec3 u_dist_cells;        // (x, y, z) cells of the march field
uniform float u_unit;             // DIST_UNIT_MM
uniform vec4 u_box_view[3];
uniform vec3 u_box_dir[3];
uniform vec3 u_box_cells;
uniform vec3 u_block_mm;
uniform vec3 u_halves;            // the boxes' half-sizes, mm
uniform vec3 u_weights;
uniform int u_steps;
uniform float u_tolerance;
uniform float u_max_push;
uniform float u_reach;
uniform float u_radius;
uniform float u_factor;
uniform float u_power;

float cells(sampler3D s, vec3 n, vec3 b) {
    if (any(lessThan(b, vec3(0.0))) || any(greaterThanEqual(b, n - 1.0))) return 0.0;
    ivec3 i = ivec3(b);
    vec3 f = b - vec3(i);
    float c000 = texelFetch(s, i, 0).r, c100 = texelFetch(s, i + ivec3(1, 0, 0), 0).r;
    float c010 = texelFetch(s, i + ivec3(0, 1, 0), 0).r, c110 = texelFetch(s, i + ivec3(1, 1, 0), 0).r;
    float c001 = texelFetch(s, i + ivec3(0, 0, 1), 0).r, c101 = texelFetch(s, i + ivec3(1, 0, 1), 0).r;
    float c011 = texelFetch(s, i + ivec3(0, 1, 1), 0).r, c111 = texelFetch(s, i + ivec3(1, 1, 1), 0).r;
    float c00 = c000 * (1.0 - f.x) + c100 * f.x, c01 = c010 * (1.0 - f.x) + c110 * f.x;
    float c10 = c001 * (1.0 - f.x) + c101 * f.x, c11 = c011 * (1.0 - f.x) + c111 * f.x;
    return (c00 * (1.0 - f.y) + c01 * f.y) * (1.0 - f.z) + (c10 * (1.0 - f.y) + c11 * f.y) * f.z;
}

vec3 rows3(vec3 m[3], vec3 v) {
    return vec3(dot(m[0], v), dot(m[1], v), dot(m[2], v));
}

vec3 rows4(vec4 m[3], vec3 v) {
    vec4 h = vec4(v, 1.0);
    return vec3(dot(m[0], h), dot(m[1], h), dot(m[2], h));
}

// _leave: sphere tracing on the distance from p along e; -1 when it does not get out.
float leave(vec3 p, vec3 e) {
    float t = 0.0;
    for (int s = 0; s < u_steps; ++s) {
        float d = 255.0 * u_unit * cells(u_dist, u_dist_cells, p + t * e);
        t += d;
        if (t > u_max_push) return -1.0;
        if (d <= u_tolerance) return t;
    }
    return -1.0;
}

void main() {
    ivec2 pix = ivec2(gl_GlobalInvocationID.xy);
    if (pix.x >= u_size.x || pix.y >= u_size.y) return;
    float depth = imageLoad(u_depth, pix).r;
    int id = imageLoad(u_ids, pix).r;
    bool in_sel = depth < 1.0 && (u_nsel == 0 || (id >= 0 && id < u_nsel && sel[id] != 0u));
    if (!in_sel) {
        imageStore(u_dark, pix, vec4(0.0));
        return;
    }
    float z = u_z_offset + depth * u_extent;
    float scale = u_perspective ? z / u_focal : 1.0;
    vec3 v = vec3(axes[pix.x] * scale, axes[u_size.x + pix.y] * scale, z);
    vec3 n = imageLoad(u_normal, pix).xyz;
    // a. leave the material along the normal, else towards the viewer
    vec3 p = rows4(u_march_view, v);
    float t = leave(p, rows3(u_march_dir, n));
    if (t < 0.0) {
        vec3 w = u_perspective ? rows3(u_view_to_world, v)
                               : vec3(u_view_to_world[0].z, u_view_to_world[1].z,
                                      u_view_to_world[2].z);
        n = -normalize(w);
        t = leave(p, rows3(u_march_dir, n));
    }
    if (t < 0.0) t = u_max_push;
    // b. the nested boxes, each touching the plane through q from in front
    vec3 e = rows3(u_box_dir, n);
    vec3 q = rows4(u_box_view, v) + t * e;
    vec3 a = abs(e) * u_block_mm;
    float l1 = a.x + a.y + a.z;
    float reach = u_reach * dot(a, u_block_mm);
    float c0 = u_halves.x * l1 + reach;
    float c1 = u_halves.y * l1 + reach;
    float c2 = u_halves.z * l1 + reach;
    float total = u_weights.x * cells(u_box0, u_box_cells, q + c0 * e)
                + u_weights.y * cells(u_box1, u_box_cells, q + c1 * e)
                + u_weights.z * cells(u_box2, u_box_cells, q + c2 * e);
    // c. the transmittance of a path of length R through the mean extinction
    float term = 1.0 - exp(-u_radius * total);
    float dark = term > 0.0 ? u_factor * pow(term, u_power) : 0.0;
    imageStore(u_dark, pix, vec4(dark, 0.0, 0.0, 0.0));
}
