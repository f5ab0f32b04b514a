// Shared by every ray-marching pass: bindings, parameters, ray setup, sampling, classification,
// output (SPEC.md sections 2-4). Included by build.rs, which maps errors back to this file.

// 8x8 = 64 invocations: a whole wave on most GPUs, square for coherent neighbouring rays.
layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

#ifdef PAIRS
// Binding 11: the volume as slice pairs (the PAIRS layout, src/render/upload.rs): layer z of an
// RG 2D array holds slice z in r and slice z + 1 in g (the last slice twice), R8G8_UNORM or
// R16G16_UNORM. One bilinear read at layer z gives both slices, so a trilinear sample is one
// filtered read and a lerp instead of a 3D filtered read (on lavapipe, half the texel fetches).
layout(set = 0, binding = 11) uniform texture2DArray volume_pairs;
#elif defined(CORNERS)
// Binding 13: the volume as corner texels (the CORNERS layout, src/render/upload.rs): texel
// (x, y, z) of an RGBA16UI (8-bit data) or RGBA32UI (16-bit) 3D texture holds the eight voxels
// of the cell from voxel (x, y, z), the last ones clamped: r = (x, y, z) and (x + 1, y, z) in
// the low and high half, g the same at y + 1, b at z + 1, a at y + 1 and z + 1. One fetch and
// seven f32 lerps give a trilinear sample: on lavapipe, cheaper than a filtered read while the
// texture stays in the CPU's cache (8 bytes per 8-bit voxel; docs/perf.md §10).
layout(set = 0, binding = 13) uniform utexture3D volume_corners;
#else
// Binding 0: the volume, R8_UNORM or R16_UNORM, sampled with binding 1 (PAGED: the brick pool,
// glsl/paging.glsl; PAGED_PAIRS: binding 11 holds it).
layout(set = 0, binding = 0) uniform texture3D volume_tex;
#endif
// Binding 1: linear filtering, clamp to edge: SPEC 2's trilinear rule.
layout(set = 0, binding = 1) uniform sampler linear_clamp;
// Binding 2: the transfer function LUT (256 x RGBA), sampled with binding 1.
layout(set = 0, binding = 2) uniform texture1D lut_tex;
// Binding 3: the output image; its format is fixed per build (OUT_FORMAT: rgba8 or rgba32f).
layout(set = 0, binding = 3, OUT_FORMAT) uniform writeonly image2D out_image;
// Binding 4: samples taken per pixel (one uint each), for samples-per-second figures; written
// only by a frame with FLAG_COUNT (a store per pixel: 6% of a small volume's MIP on lavapipe).
layout(set = 0, binding = 4, std430) buffer SampleCounts { uint sample_counts[]; };

// Flag bits in Params.flags (src/render/params.rs has the same values).
const uint FLAG_CLIP = 1u;
const uint FLAG_JITTER = 2u;
const uint FLAG_TF = 4u;
const uint FLAG_OPACITY_CORRECTION = 8u;
const uint FLAG_SHOW_NORMALS = 16u;
const uint FLAG_EXACT_GRADIENT = 32u;
const uint FLAG_ISO_DEPTH = 64u;
const uint FLAG_SKIP = 128u;
const uint FLAG_SHADE = 256u;
const uint FLAG_HEADLIGHT = 512u;
const uint FLAG_ADAPTIVE = 1024u;
const uint FLAG_GRADIENT_OPACITY = 2048u;
const uint FLAG_SKIP_ENTRY = 4096u;
const uint FLAG_CLEAR = 8192u;
const uint FLAG_COUNT = 16384u;
const uint FLAG_CELL_GRADIENT = 32768u;
const uint FLAG_GRADIENT_DENSITY = 65536u;
const uint FLAG_BLUE_NOISE = 131072u;
const uint FLAG_REGIONS = 262144u;  // read by ADAPTIVE builds only (adaptive_stride)

// Binding 12: the blue-noise tile (src/scene/jitter.rs), R32_SFLOAT 64 x 64, read texel by
// texel with FLAG_BLUE_NOISE (SPEC 3's "blue_noise").
layout(set = 0, binding = 12) uniform texture2D blue_noise_tex;
const uint BLUE_NOISE_TILE = 64u;

// Binding 6: per brick, (min, max) of its normalized voxel values with a one-voxel apron and
// the largest neighbouring-voxel difference there, w unused (written by minmax.comp once per
// volume, read back by the host).
layout(set = 0, binding = 6, std430) buffer BrickRanges { vec4 brick_range[]; };
// Binding 7: per brick, x = -1 where no sample in it can add anything for the current transfer
// function, threshold and pass; else x bounds how much one lattice sample's premultiplied
// contribution can differ from another's inside the brick, and y how much it can change from
// one lattice sample to the next: the error bounds of adaptive steps (SPEC 3b); z is the brick's
// largest normalized voxel value (binding 6's y), w unused. Built by the host from binding 6
// (src/render/skipping.rs), an RGBA32F 3D texture over the brick grid: on lavapipe a texel fetch
// is far cheaper than a storage-buffer read at a per-ray index (docs/perf.md §7).
layout(set = 0, binding = 7) uniform texture3D brick_info_tex;

// Binding 5: per-frame parameters; field for field the Rust struct `Params` (its `flags` reach
// the passes as `scene_flags` below).
struct Params {
    mat4 unit_from_world;
    vec4 eye_unit;          // xyz
    vec4 cam_forward;       // xyz world, w = tan(fov_y / 2)
    vec4 cam_right;         // xyz world, w = width / height
    vec4 cam_up;            // xyz world
    vec4 background;        // rgb
    vec4 color;             // rgb multiplies the composited colour, a unused
    vec4 clip_plane;        // (a, b, c, d) in U
    vec4 volume_size;       // xyz voxel counts as floats
    float step;             // world units
    float threshold;
    float early_termination;
    float intensity;
    float window_lo;
    float window_scale;     // 1 / (hi - lo)
    float opacity_exponent; // step / reference_step
    uint max_steps;
    uint width;
    uint height;
    uint flags;
    uint voxel_bits;        // 8 or 16: the volume's precision (the CORNERS layout decodes by it)
    // Isosurface pass (SPEC 6); the other passes ignore these.
    mat4 normal_from_unit;  // M^-T in the upper 3x3: gradients from U to the world
    vec4 eye_world;         // xyz
    vec4 light_position;    // xyz world
    vec4 light_ambient;     // rgb La
    vec4 light_diffuse;     // rgb Ld
    vec4 light_specular;    // rgb Ls
    vec4 material_ambient;  // rgb ka
    vec4 material_diffuse;  // rgb kd
    vec4 material_specular; // rgb ks
    float shininess;
    float gradient_h;       // central-difference offset in U
    float min_alpha;
    uint refine_steps;      // bisection halvings, at most 32 (the scene check)
    // Empty-space skipping.
    uvec4 brick_grid;       // xyz bricks per axis, w voxels per brick side
    // Shaded DVR (SPEC 4b) and adaptive sampling (SPEC 3b).
    vec4 shade_coeffs;      // ka, kd, ks, shininess
    float shade_h;          // central-difference offset in U for shaded DVR
    float gradient_opacity_lo;
    float gradient_opacity_scale;  // 1 / (hi - lo)
    float adaptive_error;   // a ray's error budget: SPEC 3b's E times BUDGET_PER_ERROR (skipping.rs)
    float clear_below;      // DVR: a sample with d <= this adds nothing (threshold, LUT opacity 0)
    // Progressive refinement: the frame reads the noise this many pixels on, then adds the
    // rotation modulo 1 (0, 0, 0 for the scene's own image; src/scene/jitter.rs FrameOffset).
    uint jitter_shift_x;
    uint jitter_shift_y;
    float jitter_rotation;
};

// Read through an index the host pushes (always 0), not at constant offsets. On lavapipe a
// uniform read at a constant offset that decides a branch is inlined into the shader, which is
// then compiled again for every command buffer: 4 ms a frame (docs/perf.md §8). A pushed index
// keeps the reads scalar (the same for every lane) and the shader as built.
layout(push_constant) uniform ParamsIndex { uint params_index; } pc;
layout(set = 0, binding = 5, std140) uniform ParamsBlock { Params params[1]; };
// The parameters, private to the invocation: load_params() fills them first thing in main().
Params p;

// The scene's FLAG_* bits (Params.flags): build.rs turns every read of this variable into
// specialization constant 0, and the host builds a pipeline per flag set. On a SIMD CPU driver
// both sides of every branch run, masked; a flag known when the pipeline is built removes the
// code of the features a scene leaves off (Engine DVR: 16% fewer instructions, docs/perf.md §8).
uint scene_flags;

// True when `b` holds in every active invocation of the subgroup: build.rs turns every call of
// this function into subgroupAll (naga's GLSL front end has none).
bool subgroup_all(bool b) {
    return b;
}

void load_params() {
    p = params[pc.params_index];
}

struct Ray {
    vec3 eye_unit;
    vec3 dir_unit;   // the world unit direction carried into U: t stays world distance
    vec3 dir_world;  // unit length
    float t_enter;
    float t_exit;
    float jitter;
};

// SPEC 3: the ray through the centre of pixel `pix`, entering and leaving U by the slab test.
bool setup_ray(uvec2 pix, out Ray ray) {
    vec2 ndc = vec2(2.0 * (float(pix.x) + 0.5) / float(p.width) - 1.0,
                    1.0 - 2.0 * (float(pix.y) + 0.5) / float(p.height));
    float k = p.cam_forward.w;
    vec3 dir_world = normalize(p.cam_forward.xyz + ndc.x * k * p.cam_right.w * p.cam_right.xyz
                               + ndc.y * k * p.cam_up.xyz);
    ray.eye_unit = p.eye_unit.xyz;
    ray.dir_world = dir_world;
    ray.dir_unit = (p.unit_from_world * vec4(dir_world, 0.0)).xyz;
    // IEEE division by a zero component gives +-inf, which the min/max below handle.
    vec3 inv = 1.0 / ray.dir_unit;
    vec3 ta = (vec3(-1.0) - ray.eye_unit) * inv;
    vec3 tb = (vec3(1.0) - ray.eye_unit) * inv;
    vec3 t_lo = min(ta, tb);
    vec3 t_hi = max(ta, tb);
    ray.t_enter = max(max(max(t_lo.x, t_lo.y), t_lo.z), 0.0);
    ray.t_exit = min(min(t_hi.x, t_hi.y), t_hi.z);
    // SPEC 3: interleaved gradient noise (Jimenez 2014), or the blue-noise tile, read at the
    // frame's shift and rotated by its rotation (both 0 outside progressive refinement).
    uvec2 q = pix + uvec2(p.jitter_shift_x, p.jitter_shift_y);
    float noise = (scene_flags & FLAG_BLUE_NOISE) != 0u
        ? texelFetch(sampler2D(blue_noise_tex, linear_clamp),
                     ivec2(q % uvec2(BLUE_NOISE_TILE)), 0).r
        : fract(52.9829189 * fract(0.06711056 * float(q.x) + 0.00583715 * float(q.y)));
    ray.jitter = (scene_flags & FLAG_JITTER) != 0u ? fract(noise + p.jitter_rotation) : 0.0;
    return ray.t_enter < ray.t_exit;
}

// SPEC 3: the clip plane hides samples on its positive side.
bool clipped(vec3 u) {
    return (scene_flags & FLAG_CLIP) != 0u && dot(p.clip_plane.xyz, u) + p.clip_plane.w > 0.0;
}

// SPEC 2: the window applied to a normalized (interpolated) value v.
float window(float v) {
    return clamp((v - p.window_lo) * p.window_scale, 0.0, 1.0);
}

#ifdef CORNERS
// The corner texel of the cell from voxel i.
uvec4 corners(ivec3 i) {
    return texelFetch(usampler3D(volume_corners, linear_clamp), i, 0);
}

// The largest voxel value a channel's half holds: 255 or 65535.
uint voxel_max() {
    return (1u << p.voxel_bits) - 1u;
}

// The trilinear value (before the window) of the cell whose corner texel is c, at weights w.
float corner_lerp(uvec4 c, vec3 w) {
    uint m = voxel_max();
    vec4 along_x = mix(vec4(c & m), vec4(c >> p.voxel_bits), w.x);
    vec2 along_y = mix(along_x.xz, along_x.yw, w.y);
    return mix(along_y.x, along_y.y, w.z) / float(m);
}

// Where a sample at u falls: its texel coordinate before and after clamping into the volume
// (then the cell's far corners, clamped where the texels were packed, are the sampler's clamp
// to edge), its cell, the weights in it and the cell's texel.
struct CornerSample {
    vec3 x_raw;
    vec3 cell;
    vec3 w;
    uvec4 c;
};

CornerSample corner_sample(vec3 u) {
    CornerSample s;
    s.x_raw = (u * 0.5 + 0.5) * p.volume_size.xyz - 0.5;
    vec3 x = clamp(s.x_raw, vec3(0.0), p.volume_size.xyz - 1.0);
    s.cell = floor(x);
    s.w = x - s.cell;
    s.c = corners(ivec3(s.cell));
    return s;
}
#endif

#ifdef PAGED
#include "paging.glsl"
#endif

// The normalized voxel at texel i (inside the volume).
float voxel(ivec3 i) {
#ifdef PAGED
    return paged_voxel(i);
#elif defined(PAIRS)
    return texelFetch(sampler2DArray(volume_pairs, linear_clamp), i, 0).r;
#elif defined(CORNERS)
    return float(corners(i).r & voxel_max()) / float(voxel_max());
#else
    return texelFetch(sampler3D(volume_tex, linear_clamp), i, 0).r;
#endif
}

// SPEC 2: the trilinear sample at u in U (uvw = (u + 1) / 2) of the normalized values, before
// the window.
float trilinear(vec3 u) {
#ifdef PAGED
    return paged_trilinear(u);
#elif defined(PAIRS)
    vec3 uvw = u * 0.5 + 0.5;
    // Clamp to edge along z as the sampler does along x and y: texel z in [0, n - 1], where the
    // last layer pairs the last slice with itself.
    float n = p.volume_size.z;
    float z = clamp(uvw.z * n - 0.5, 0.0, n - 1.0);
    float layer = floor(z);
    vec2 v = textureLod(sampler2DArray(volume_pairs, linear_clamp), vec3(uvw.xy, layer), 0.0).rg;
    return mix(v.x, v.y, z - layer);
#elif defined(CORNERS)
    CornerSample s = corner_sample(u);
    return corner_lerp(s.c, s.w);
#else
    return textureLod(sampler3D(volume_tex, linear_clamp), u * 0.5 + 0.5, 0.0).r;
#endif
}

// SPEC 2: the density at u, the trilinear sample through the window.
float density(vec3 u) {
    return window(trilinear(u));
}

// SPEC 4: (d, d, d, d) or LUT(d), the LUT read at texel coordinate d N - 0.5 by the sampler.
vec4 classify(float d) {
    return (scene_flags & FLAG_TF) != 0u ? textureLod(sampler1D(lut_tex, linear_clamp), d, 0.0)
                                     : vec4(d);
}

// SPEC 4: the output rule for premultiplied colour c and opacity a.
vec4 output_color(vec3 c, float a) {
    vec3 rgb = c * p.intensity * p.color.rgb + (1.0 - a) * p.background.rgb;
    return vec4(clamp(rgb, 0.0, 1.0), a);
}

// SPEC 3: the lattice sample k of a ray is at t = t0 + (k + j) step.
float sample_t(Ray ray, uint k) {
    return ray.t_enter + (float(k) + ray.jitter) * p.step;
}

// The visible lattice samples of a ray are the indices [first, end): t_k < t_exit, k < max_steps
// and, with the clip plane on, not hidden. The plane's half-space meets the ray in one interval,
// so they are consecutive. Each end is guessed by formula and then moved by the exact per-sample
// test, so the span is what testing every sample would give; the marching loops then test
// nothing per sample.
struct Span {
    uint first;
    uint end;
};

// The lattice index nearest the guess `x`, as a uint in [0, max_steps] (the float stays in range).
uint lattice_index(float x) {
    return min(uint(clamp(x, 0.0, 4.0e9)), p.max_steps);
}

// How far the guesses can be off: a few ulps of t, far under one step. Bounds the fix-up loops.
const uint SPAN_FIXUPS = 4u;

Span visible_span(Ray ray) {
    Span s;
    s.first = 0u;
    s.end = lattice_index(ceil((ray.t_exit - ray.t_enter) / p.step - ray.jitter));
    for (uint i = 0u; i < SPAN_FIXUPS && s.end > 0u && sample_t(ray, s.end - 1u) >= ray.t_exit; i++) {
        s.end--;
    }
    for (uint i = 0u; i < SPAN_FIXUPS && s.end < p.max_steps && sample_t(ray, s.end) < ray.t_exit; i++) {
        s.end++;
    }
    if ((scene_flags & FLAG_CLIP) == 0u) {
        return s;
    }
    // Along the ray the plane's value is s0 + t s1; it hides where that is > 0.
    float s0 = dot(p.clip_plane.xyz, ray.eye_unit) + p.clip_plane.w;
    float s1 = dot(p.clip_plane.xyz, ray.dir_unit);
    if (s1 == 0.0) {
        s.end = s0 > 0.0 ? 0u : s.end;
        return s;
    }
    uint k = lattice_index(ceil((-s0 / s1 - ray.t_enter) / p.step - ray.jitter));
    if (s1 > 0.0) {
        // Visible up to the plane: the first hidden index ends the span.
        for (uint i = 0u; i < SPAN_FIXUPS && k > 0u && clipped(ray.eye_unit + sample_t(ray, k - 1u) * ray.dir_unit); i++) {
            k--;
        }
        for (uint i = 0u; i < SPAN_FIXUPS && k < p.max_steps && !clipped(ray.eye_unit + sample_t(ray, k) * ray.dir_unit); i++) {
            k++;
        }
        s.end = min(s.end, k);
    } else {
        // Visible from the plane on: the first visible index starts it.
        for (uint i = 0u; i < SPAN_FIXUPS && k > 0u && !clipped(ray.eye_unit + sample_t(ray, k - 1u) * ray.dir_unit); i++) {
            k--;
        }
        for (uint i = 0u; i < SPAN_FIXUPS && k < p.max_steps && clipped(ray.eye_unit + sample_t(ray, k) * ray.dir_unit); i++) {
            k++;
        }
        s.first = k;
    }
    s.end = max(s.end, s.first);
    return s;
}

// Binding 7's texel for brick b.
vec4 brick_info(ivec3 b) {
    return texelFetch(sampler3D(brick_info_tex, linear_clamp), b, 0);
}

// The brick holding the point at distance t, and its box in U.
// Per axis, where in U the bricks of index f begin: brick b spans texel x in [b side,
// (b + 1) side), and the outer bricks reach the box faces (f = 0 at -1, f = the grid's side at 1).
vec3 brick_faces(ivec3 f) {
    vec3 inner = 2.0 * (vec3(f) * float(p.brick_grid.w) + 0.5) / p.volume_size.xyz - 1.0;
    return mix(mix(inner, vec3(-1.0), equal(f, ivec3(0))), vec3(1.0),
               equal(f, ivec3(p.brick_grid.xyz)));
}

ivec3 brick_box(Ray ray, float t, out vec3 lo, out vec3 hi) {
    vec3 x = ((ray.eye_unit + t * ray.dir_unit) * 0.5 + 0.5) * p.volume_size.xyz - 0.5;  // texel space
    ivec3 b = clamp(ivec3(floor(x / float(p.brick_grid.w))), ivec3(0),
                    ivec3(p.brick_grid.xyz) - 1);
    lo = brick_faces(b);
    hi = brick_faces(b + 1);
    return b;
}

// The brick holding the point at distance t, and where the ray leaves it.
ivec3 brick_at(Ray ray, float t, out float brick_end) {
    vec3 lo;
    vec3 hi;
    ivec3 b = brick_box(ray, t, lo, hi);
    vec3 face = mix(lo, hi, greaterThan(ray.dir_unit, vec3(0.0)));
    vec3 t_face = (face - ray.eye_unit) / ray.dir_unit;
    // A ray parallel to a slab never leaves the brick through it (and 0 / 0 must not be NaN).
    t_face = mix(t_face, vec3(3.0e38), equal(ray.dir_unit, vec3(0.0)));
    brick_end = min(min(t_face.x, t_face.y), t_face.z);
    return b;
}

// The brick holding the point at distance t, and where the ray enters it.
ivec3 brick_entered_at(Ray ray, float t, out float brick_start) {
    vec3 lo;
    vec3 hi;
    ivec3 b = brick_box(ray, t, lo, hi);
    vec3 face = mix(hi, lo, greaterThan(ray.dir_unit, vec3(0.0)));
    vec3 t_face = (face - ray.eye_unit) / ray.dir_unit;
    t_face = mix(t_face, vec3(-3.0e38), equal(ray.dir_unit, vec3(0.0)));
    brick_start = max(max(t_face.x, t_face.y), t_face.z);
    return b;
}

// Entry and exit skipping (FLAG_SKIP_ENTRY, where few bricks are empty and walking every run
// would cost more than it saves): the span without the lattice samples in the empty bricks a
// ray crosses before its first non-empty brick and after its last. What remains is one run.
// Samples are assigned to bricks as next_run assigns them, so the image does not change.
Span occupied_span(Ray ray, Span s) {
    // Bounded as next_run's walk; each pass removes at least one sample.
    uint crossings = p.brick_grid.x + p.brick_grid.y + p.brick_grid.z + 3u;
    for (uint i = 0u; i < crossings && s.first < s.end; i++) {
        float brick_end;
        ivec3 b = brick_at(ray, sample_t(ray, s.first), brick_end);
        if (brick_info(b).x >= 0.0) {
            break;
        }
        float past = ceil((brick_end - ray.t_enter) / p.step - ray.jitter);
        s.first = min(max(lattice_index(past), s.first + 1u), s.end);
    }
    for (uint i = 0u; i < crossings && s.end > s.first; i++) {
        float brick_start;
        ivec3 b = brick_entered_at(ray, sample_t(ray, s.end - 1u), brick_start);
        if (brick_info(b).x >= 0.0) {
            break;
        }
        // The first lattice index at or past the brick's entry: it and every later one lie in
        // this brick or in the empty ones after it.
        float first = ceil((brick_start - ray.t_enter) / p.step - ray.jitter);
        s.end = max(min(lattice_index(first), s.end - 1u), s.first);
    }
    return s;
}

// Non-empty bricks one run may span: longer runs mean fewer trips between the brick test and
// the sampling loop (lanes of a wave diverge less), shorter ones less look-ahead wasted on rays
// that terminate early. 64 (in effect: up to the next empty brick) against 4 made VisMale DVR
// 3% faster and changed nothing on Engine and Daisy (docs/perf.md §6). A pass may define
// PASS_RUN_BRICKS to take another (MIP: its bricks are judged against the running maximum
// only at a run's start).
const uint RUN_BRICKS = 64u;
// Adaptive steps span at most this many lattice steps: half a 16-voxel brick at one step per
// voxel, so a step never jumps over a brick's worth of structure.
const uint MAX_STRIDE = 8u;
// Trilinear filtering in f32 may land an ulp above the largest of its texels: a brick's maximum
// is raised by this before it is compared with a ray's running maximum (MIP).
const float RANGE_SLACK = 1.0 / 1048576.0;

// SPEC 3b: the longest stride m (8, 4, 2 or 1 lattice steps) for the n lattice samples of a
// brick whose info is `info`, within what is left of the ray's error budget E - spent. One
// sample standing for m lattice samples errs by at most min((m - 1) x, y m (m - 1) / 2) in
// premultiplied contribution (each of the others differs from it by at most x, and by at most y
// per step between them); that reaches the pixel through the transmittance on entering the
// brick (it only falls), for each of the brick's ceil(n / m) samples. The sum over the ray stays
// within E.
uint adaptive_stride(vec2 info, uint n, float transmittance, inout float spent) {
    for (uint m = MAX_STRIDE; m > 1u; m /= 2u) {
        float fm = float(m);
        float per_sample = min((fm - 1.0) * info.x, info.y * fm * (fm - 1.0) * 0.5);
#ifdef ADAPTIVE
        if ((scene_flags & FLAG_REGIONS) != 0u) {
            // Per-region steps against the integral (SPEC 3c, docs/studies/README.md): each
            // brick on its own, the longest stride whose bound per lattice step, at the ray's
            // transmittance, is within p.adaptive_error (a threshold the probes chose).
            if (per_sample * transmittance <= p.adaptive_error * fm) {
                return m;
            }
            continue;
        }
#endif
        float cost = per_sample * float((n + m - 1u) / m) * transmittance;
        if (spent + cost <= p.adaptive_error) {
            spent += cost;
            return m;
        }
    }
    return 1u;
}

// Empty-space skipping. Moves k past the bricks the ray meets from sample k on that add
// nothing, and returns the end (exclusive) of the run of samples from the new k that need no
// test: those up to the next empty brick, looking at most RUN_BRICKS non-empty bricks ahead (the
// whole span without skipping). A brick adds nothing when the mask says so, or (MIP) when its
// maximum density cannot beat `floor_d`, the ray's running maximum (-1 for other passes). With
// adaptive steps a run is one brick (per-region steps: the bricks of one stride) and `stride`
// its step in lattice steps (else 1), chosen for the ray's transmittance on entering it and its
// error budget spent so far (`spent`). Skipped samples would add exactly nothing, so the
// image does not change. While k < span.end the result is > k, so a caller's loop always
// advances; it never exceeds span.end. A run spans at most `max_bricks` non-empty bricks.
uint next_run(Ray ray, inout uint k, Span span, float floor_d, float transmittance,
              uint max_bricks, inout float spent, out uint stride) {
    stride = 1u;
    if ((scene_flags & FLAG_SKIP) == 0u) {
        return span.end;  // no skipping, or only at the ends (occupied_span)
    }
    bool adaptive = (scene_flags & FLAG_ADAPTIVE) != 0u;
    uint run_end = k;
    uint run_bricks = 0u;
    // The brick of sample k, by its position; then the bricks the ray crosses, one face at a
    // time (a 3D DDA: each crossing costs a comparison and one face, no division of the box).
    vec3 lo;
    vec3 hi;
    ivec3 b = brick_box(ray, sample_t(ray, k), lo, hi);
    bvec3 up = greaterThan(ray.dir_unit, vec3(0.0));
    ivec3 dir_step = ivec3(mix(vec3(-1.0), vec3(1.0), up));
    ivec3 last = ivec3(p.brick_grid.xyz) - 1;
    // A ray parallel to a slab never leaves the brick through it (and 0 / 0 must not be NaN).
    bvec3 flat_axis = equal(ray.dir_unit, vec3(0.0));
    vec3 t_next = mix((mix(lo, hi, up) - ray.eye_unit) / ray.dir_unit, vec3(3.0e38), flat_axis);
    // Bounded: a ray crosses at most the sum of the grid's sides in bricks (+ slack for rays
    // that graze a face and meet a brick twice through rounding).
    uint crossings = p.brick_grid.x + p.brick_grid.y + p.brick_grid.z + 3u;
    for (uint i = 0u; i < crossings && run_end < span.end; i++) {
        float brick_end = min(min(t_next.x, t_next.y), t_next.z);
        // The first lattice index at or past the exit.
        float first = ceil((brick_end - ray.t_enter) / p.step - ray.jitter);
        uint past = min(lattice_index(first), span.end);
        // A brick the ray only grazes between two samples (a corner) holds none of them.
        if (past > run_end) {
            vec4 info = brick_info(b);
            bool empty = info.x < 0.0
                || (floor_d >= 0.0 && window(info.z + RANGE_SLACK) <= floor_d);
            if (empty) {
                if (run_bricks > 0u) {
                    break;  // the run ends where the next empty bricks begin
                }
                k = past;  // skip: nothing in this brick can add anything
            } else {
                run_bricks++;
                if (adaptive) {
                    uint m = adaptive_stride(info.xy, past - run_end, transmittance, spent);
                    // Per-region steps (max_bricks > 1): a run of the longest stride goes on
                    // through the bricks that take it at the transmittance on entering the
                    // run (it only falls, so each would take it on its own too); any other
                    // stride is a run of one brick, judged at its own entry.
                    if (run_bricks > 1u && (m != MAX_STRIDE || stride != MAX_STRIDE)) {
                        break;
                    }
                    stride = m;
                }
                if (run_bricks >= max_bricks) {
                    return past;
                }
            }
            run_end = past;
        }
        // Into the next brick through the face the ray meets first.
        int a = t_next.x <= t_next.y ? (t_next.x <= t_next.z ? 0 : 2)
                                     : (t_next.y <= t_next.z ? 1 : 2);
        b[a] += dir_step[a];
        if (b[a] < 0 || b[a] > last[a]) {
            // Out of the grid: the rest of the span lies past the box (rounding only).
            break;
        }
        t_next[a] = (brick_faces(b + ivec3(up))[a] - ray.eye_unit[a]) / ray.dir_unit[a];
    }
    return max(run_end, min(k + 1u, span.end));
}

bool outside_image(uvec2 pix) {
    return pix.x >= p.width || pix.y >= p.height;
}

void write_pixel(uvec2 pix, vec4 value, uint samples) {
    imageStore(out_image, ivec2(pix), value);
    if ((scene_flags & FLAG_COUNT) != 0u) {
        sample_counts[pix.y * p.width + pix.x] = samples;
    }
}

#ifdef PAGED
#include "paging_march.glsl"
#endif
