#version 450
// Direct volume rendering (SPEC 4): post-classified, premultiplied front-to-back compositing
// with early ray termination. Specializations (build.rs defines them; each costs only where
// compiled in): OC corrects opacity for the step, ADAPTIVE takes adaptive steps (SPEC 3b) with
// opacity corrected for each, SHADE Phong-lights every visible sample (SPEC 4b) with gradients
// on the fly (the sampler's or f32 weights by FLAG_EXACT_GRADIENT, a specialization constant);
// SHADE_VOLUME reads precomputed gradients. The
// march itself is glsl/march.glsl's; this pass composites what it visits.
#if defined(PAGED) && defined(SHADE)
// The paged march's segments read the gradient taps too (glsl/paging_march.glsl).
#define PAGED_TAPS 1
#endif
#include "common.glsl"

#if defined(SHADE) || defined(SHADE_VOLUME)
#define SHADED 1
#include "gradient.glsl"

#ifdef SHADE_VOLUME
// Binding 9: the precomputed gradient volume (gradients.comp): per voxel the gradient in value
// units per unit of U, and the normalized value.
layout(set = 0, binding = 9) uniform texture3D gradient_tex;

// With FLAG_GRADIENT_DENSITY, the gradient volume's texel at the sample march_density() read
// last, which is the one march_visit() is given.
vec4 density_texel;

// The voxel gradients and value, read trilinearly at u.
vec4 gradient_texel(vec3 u) {
    return textureLod(sampler3D(gradient_tex, linear_clamp), u * 0.5 + 0.5, 0.0);
}

// A sample's density: with FLAG_GRADIENT_DENSITY from the gradient volume's fourth channel,
// whose filtered read also gives the sample's gradient (one read a visible sample where
// density() and the gradient would take two: VisMale 16% faster); else density().
float march_density(vec3 u) {
    if ((scene_flags & FLAG_GRADIENT_DENSITY) != 0u) {
        density_texel = gradient_texel(u);
        return window(density_texel.w);
    }
    return density(u);
}
#define MARCH_DENSITY march_density
// Clear samples take the volume's own read: the gradient volume's costs about twice as much,
// and only a sample some lane composites needs it (aneurism's preset: 89 -> 104 ms reading
// every sample there, VisMale's pair scene 167 -> 140 ms).
#define MARCH_VISIBLE ((scene_flags & FLAG_GRADIENT_DENSITY) != 0u)
// The two reads of a normalized value differ by the volume read's filter weights (8 bits on
// lavapipe: under 3/512 over three lerps), its 8-bit result (1/510) and the f16 channel
// (2^-12): under 1/64, through the window's scale.
#define MARCH_CLEAR_MARGIN (p.window_scale / 64.0)
#endif

// SPEC 4b's gradient at u: central differences of the trilinear density, or the precomputed
// voxel gradients read trilinearly and taken through the window's scale.
// `general` (PAGED_TAPS): the sample is read the general way, not through a segment.
vec3 sample_gradient(vec3 u, bool general) {
#ifdef SHADE_VOLUME
    vec3 g = (scene_flags & FLAG_GRADIENT_DENSITY) != 0u ? density_texel.xyz
                                                         : gradient_texel(u).xyz;
    return g * p.window_scale;
#else
#ifdef CORNERS
    if ((scene_flags & FLAG_CELL_GRADIENT) != 0u) {
        return gradient_cells(u, p.shade_h);
    }
#endif
#ifdef PAGED_TAPS
    // A sample of a segment reads its taps through the segment's slots; one read the general
    // way, through the page tables. `general` is a constant where the march calls the visit
    // (march_visit or march_visit_general): each call holds one path.
    if (!general) {
        return paged_seg_gradient(u, p.shade_h);
    }
#endif
    return gradient_unit(u, p.shade_h);
#endif
}

// SPEC 4b: the lit colour of a sample classified `c` at u (distance t), or c.rgb where the
// gradient vanishes. `grad_len` returns |g| for the gradient-opacity ramp.
vec3 shade(vec3 rgb, vec3 u, float t, Ray ray, bool general, out float grad_len) {
    // The clip plane does not hide gradient taps: a cut face is lit by the data's own gradient.
    vec3 g = sample_gradient(u, general);
    grad_len = length(g);
    if (grad_len < MIN_GRADIENT) {
        return rgb;
    }
    // V = normalize(eye - p) = -ray direction exactly (p lies on the ray).
    vec3 v = -ray.dir_world;
    vec3 n = world_normal(g, v);
    vec3 l = v;
    if ((scene_flags & FLAG_HEADLIGHT) == 0u) {
        vec3 p_world = p.eye_world.xyz + t * ray.dir_world;
        l = normalize_or(p.light_position.xyz - p_world, n);
    }
    vec3 r = reflect(-l, n);
    vec4 k = p.shade_coeffs;
    return rgb * (k.x * p.light_ambient.rgb + k.y * p.light_diffuse.rgb * max(dot(n, l), 0.0))
        + k.z * p.light_specular.rgb * specular_power(max(dot(r, v), 0.0), k.w);
}
#endif

// The ray's state, shared by the march hooks.
vec3 acc = vec3(0.0);
float alpha = 0.0;
Ray ray;

bool march_more() {
    return true;
}

float march_floor() {
    return -1.0;
}

float march_transmittance() {
    return 1.0 - alpha;
}

// Composites the sample (SPEC 4); true when the ray terminates. `general`: shaded, its taps are
// read the general way (the paged march's samples outside a segment).
bool composite(uint k, float t, vec3 u, float d, uint len, bool general) {
    if (d <= p.threshold) {
        return false;
    }
    vec4 c = classify(d);
#ifdef SHADED
    float grad_len;
    c.rgb = shade(c.rgb, u, t, ray, general, grad_len);
#ifdef PAGED
    if (paged_stop()) {
        return true;  // a gradient tap missed: composite this sample in a later pass
    }
#endif
    if ((scene_flags & FLAG_GRADIENT_OPACITY) != 0u) {
        c.a *= clamp((grad_len - p.gradient_opacity_lo) * p.gradient_opacity_scale, 0.0, 1.0);
    }
#endif
#if defined(ADAPTIVE)
    // The sample stands for `len` lattice steps (the last of a run may be shorter than the
    // stride): alpha' = 1 - (1 - alpha)^(len step / ref); on a lattice step without
    // correction, alpha itself.
    float a = (scene_flags & FLAG_OPACITY_CORRECTION) != 0u || len > 1u
        ? 1.0 - pow(max(1.0 - c.a, 0.0), p.opacity_exponent * float(len))
        : c.a;
#elif defined(OC)
    float a = 1.0 - pow(max(1.0 - c.a, 0.0), p.opacity_exponent);
#else
    float a = c.a;
#endif
    acc += (1.0 - alpha) * c.rgb * a;
    alpha += (1.0 - alpha) * a;
    return alpha >= p.early_termination;
}

bool march_visit(uint k, float t, vec3 u, float d, uint len) {
    return composite(k, t, u, d, len, false);
}

#ifdef PAGED
// The paged march's visit of a sample read the general way.
bool march_visit_general(uint k, float t, vec3 u, float d, uint len) {
    return composite(k, t, u, d, len, true);
}
#define MARCH_VISIT_GENERAL march_visit_general
#endif

// Adaptive builds too: a clear sample adds nothing whatever it stands for.
#define MARCH_CLEAR 1
#include "march.glsl"

void main() {
    load_params();
    uvec2 pix = gl_GlobalInvocationID.xy;
    if (outside_image(pix)) {
        return;
    }
    if (!setup_ray(pix, ray)) {
        write_pixel(pix, vec4(p.background.rgb, 0.0), 0u);
        return;
    }
    Span span = visible_span(ray);
    uint k = span.first;
#ifdef PAGED
    RayState state;
    if (!paged_begin(pix, state)) {
        return;
    }
    uint before = 0u;
    if (state.status == RAY_RUNNING) {
        k = state.k;
        acc = state.acc.rgb;
        alpha = state.acc.a;
        before = state.samples;
    }
    uint samples = before + march(ray, span, k);
    if (paged_stop()) {
        paged_suspend(pix, k, vec4(acc, alpha), samples);
        return;
    }
    paged_complete(pix);
#else
    uint samples = march(ray, span, k);
#endif
    write_pixel(pix, output_color(acc, alpha), samples);
}
