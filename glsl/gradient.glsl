// Gradients and Phong terms shared by the isosurface pass (SPEC 6) and shaded DVR (SPEC 4b).
// Included after common.glsl.

// SPEC 6: a gradient shorter than this has no direction.
const float MIN_GRADIENT = 1e-6;
// Vectors shorter than this are not normalized (their squares stay normal f32 numbers).
const float MIN_LENGTH = 1e-12;

// SPEC 2's trilinear density at u from the 8 texels with f32 weights, instead of the sampler's
// fixed-point weights (8 fractional bits on lavapipe's R8 path).
float density_exact(vec3 u) {
    vec3 x = (u * 0.5 + 0.5) * p.volume_size.xyz - 0.5;
    vec3 f = floor(x);
    vec3 w = x - f;
    ivec3 hi = ivec3(p.volume_size.xyz) - 1;
    ivec3 i0 = clamp(ivec3(f), ivec3(0), hi);
    ivec3 i1 = clamp(ivec3(f) + 1, ivec3(0), hi);
    float c000 = voxel(ivec3(i0.x, i0.y, i0.z));
    float c100 = voxel(ivec3(i1.x, i0.y, i0.z));
    float c010 = voxel(ivec3(i0.x, i1.y, i0.z));
    float c110 = voxel(ivec3(i1.x, i1.y, i0.z));
    float c001 = voxel(ivec3(i0.x, i0.y, i1.z));
    float c101 = voxel(ivec3(i1.x, i0.y, i1.z));
    float c011 = voxel(ivec3(i0.x, i1.y, i1.z));
    float c111 = voxel(ivec3(i1.x, i1.y, i1.z));
    float c00 = mix(c000, c100, w.x);
    float c10 = mix(c010, c110, w.x);
    float c01 = mix(c001, c101, w.x);
    float c11 = mix(c011, c111, w.x);
    return window(mix(mix(c00, c10, w.y), mix(c01, c11, w.y), w.z));
}

// The gradient's density reads, by the filter path (iso.gradient_filter): FLAG_EXACT_GRADIENT
// is a specialization constant, so each pipeline holds one path.
float gradient_sample(vec3 u) {
#ifdef CORNERS
    // A corner-texel sample already takes f32 weights: one fetch, where density_exact takes 8.
    return density(u);
#else
    return (scene_flags & FLAG_EXACT_GRADIENT) != 0u ? density_exact(u) : density(u);
#endif
}

// SPEC 6: central differences in U with offset h along U's axes.
vec3 gradient_unit(vec3 u, float h) {
    return vec3(gradient_sample(u + vec3(h, 0.0, 0.0)) - gradient_sample(u - vec3(h, 0.0, 0.0)),
                gradient_sample(u + vec3(0.0, h, 0.0)) - gradient_sample(u - vec3(0.0, h, 0.0)),
                gradient_sample(u + vec3(0.0, 0.0, h)) - gradient_sample(u - vec3(0.0, 0.0, h)))
        / (2.0 * h);
}

#ifdef CORNERS
// One axis (unit vector e) of SPEC 6's central difference, for a sample s and an offset of
// h_texels along that axis, from corner texels (FLAG_CELL_GRADIENT: h_texels <= 1/2). Each tap
// is clamped into the volume as density() clamps it; at most one of the two leaves the
// sample's cell, by one cell, so one more texel serves both: the neighbour's, or the cell's own.
float cell_difference(CornerSample s, vec3 e, float h_texels) {
    vec3 last = p.volume_size.xyz - 1.0;
    vec3 x_plus = clamp(s.x_raw + e * h_texels, vec3(0.0), last);
    vec3 x_minus = clamp(s.x_raw - e * h_texels, vec3(0.0), last);
    vec3 cell_plus = floor(x_plus);
    vec3 cell_minus = floor(x_minus);
    bool plus_leaves = any(notEqual(cell_plus, s.cell));
    uvec4 other = corners(ivec3(plus_leaves ? cell_plus : cell_minus));
    float plus = corner_lerp(plus_leaves ? other : s.c, x_plus - cell_plus);
    float minus = corner_lerp(plus_leaves ? s.c : other, x_minus - cell_minus);
    return window(plus) - window(minus);
}

// SPEC 6's central differences at u with offset h (in U) from the sample's corner texel and
// one neighbour's per axis: four fetches where gradient_unit takes six, the same taps.
vec3 gradient_cells(vec3 u, float h) {
    CornerSample s = corner_sample(u);
    vec3 h_texels = 0.5 * h * p.volume_size.xyz;
    return vec3(cell_difference(s, vec3(1.0, 0.0, 0.0), h_texels.x),
                cell_difference(s, vec3(0.0, 1.0, 0.0), h_texels.y),
                cell_difference(s, vec3(0.0, 0.0, 1.0), h_texels.z))
        / (2.0 * h);
}
#endif

vec3 normalize_or(vec3 v, vec3 fallback) {
    float len = length(v);
    return len > MIN_LENGTH ? v / len : fallback;
}

// SPEC 6: the world normal N = normalize(M^-T (-g)) of a gradient g in U.
vec3 world_normal(vec3 g, vec3 fallback) {
    vec3 m = p.normal_from_unit[0].xyz * -g.x + p.normal_from_unit[1].xyz * -g.y
        + p.normal_from_unit[2].xyz * -g.z;
    return normalize_or(m, fallback);
}

// max(R.V, 0)^s with 0^0 = 1 (GLSL leaves pow(0, 0) undefined).
float specular_power(float rv, float s) {
    if (s == 0.0) {
        return 1.0;
    }
    return rv > 0.0 ? pow(rv, s) : 0.0;
}
