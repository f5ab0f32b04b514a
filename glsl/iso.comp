#version 450
// Isosurfaces (SPEC 6): the first accepted sample above the isovalue, refined by bisection,
// shaded with Phong in world space from a central-difference gradient in U.
//
// Where SPEC 6 leaves room (src/reference/iso.rs decides the same way):
// - One predicate, accepted(t), says what a hit is: the sample at t is not clipped, its density
//   d > threshold and, with tf, LUT(d).a >= min_alpha. "The first visible sample" is the first
//   march sample that passes it; hidden (clipped) and skipped (transparent) samples go on.
// - Refinement bisects [t_prev, t_k] on the same predicate, t_prev being the previous march
//   sample (which failed it: below the isovalue, clipped or skipped) or the box entry for
//   k = 0. The hit is the bracket's upper end after r halvings: always an accepted point, so
//   a refined hit never lands in the clipped half-space or a skipped layer; r = 0 is the lab's
//   t_k. At a clip plane that cuts a solid, the hit converges onto the plane.
// - The colour is LUT(d) at the refined hit's density.
// - Gradient samples ignore the clip plane: the normal is the field's, not the plane's.
// - V = normalize(eye - p) = -ray direction exactly (p lies on the ray), which also covers a
//   hit at t = 0 (camera inside the volume) without a NaN.
// - The march is glsl/march.glsl's: the first accepted sample ends it.
#include "common.glsl"
#include "gradient.glsl"

// LUT filtering in f32 may land an ulp under an entry equal to min_alpha (the default 1.0):
// 2^-16 of slack, far under any TF's meaningful resolution. The reference uses the same.
const float ALPHA_SLACK = 1.0 / 65536.0;
// Validation caps iso.refine_steps at 32; the loop states the bound itself too.
const uint MAX_REFINE = 32u;

bool accepted_density(float d) {
    return d > p.threshold
        && ((scene_flags & FLAG_TF) == 0u || classify(d).a >= p.min_alpha - ALPHA_SLACK);
}

// The first accepted sample, when the march found one.
bool hit = false;
float t_hit = 0.0;
float d_hit = 0.0;

bool march_more() {
    return true;
}

float march_floor() {
    return -1.0;
}

float march_transmittance() {
    return 1.0;
}

bool march_visit(uint k, float t, vec3 u, float d, uint len) {
    if (accepted_density(d)) {
        hit = true;
        t_hit = t;
        d_hit = d;
    }
    return hit;
}

#include "march.glsl"

void main() {
    load_params();
    uvec2 pix = gl_GlobalInvocationID.xy;
    if (outside_image(pix)) {
        return;
    }
    Ray ray;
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
        before = state.samples;
    }
    uint samples = before + march(ray, span, k);
    if (paged_stop()) {
        paged_suspend(pix, k, vec4(0.0), samples);
        return;
    }
    // The hit's refinement and gradient read on from here; a miss there resumes at the hit.
    uint k_hit = k;
#else
    uint samples = march(ray, span, k);
#endif
    if (!hit) {
#ifdef PAGED
        paged_complete(pix);
#endif
        write_pixel(pix, vec4(p.background.rgb, 0.0), samples);
        return;
    }
    // The bracket's lower end: the previous lattice sample (skipped, clipped or below the
    // isovalue, never accepted), or the box entry for the first.
    float t_prev = k == 0u ? ray.t_enter : sample_t(ray, k - 1u);
    // Bisection: accepted(t_hit) holds, accepted(t_prev) does not.
    float t_lo = t_prev;
    for (uint i = 0u; i < min(p.refine_steps, MAX_REFINE); i++) {
        float t_mid = 0.5 * (t_lo + t_hit);
        vec3 u = ray.eye_unit + t_mid * ray.dir_unit;
        bool ok = false;
        float d = 0.0;
#ifdef PAGED
        paged_at(t_mid);
#endif
        if (!clipped(u)) {
            d = density(u);
            samples++;
            ok = accepted_density(d);
        }
        if (ok) {
            t_hit = t_mid;
            d_hit = d;
        } else {
            t_lo = t_mid;
        }
    }
#ifdef PAGED
    if (paged_stop()) {
        paged_suspend(pix, k_hit, vec4(0.0), before);
        return;
    }
#endif
    if ((scene_flags & FLAG_ISO_DEPTH) != 0u) {
        // Debug view for tests (RGBA32F): hit distance and density, unclamped.
#ifdef PAGED
        paged_complete(pix);
#endif
        write_pixel(pix, vec4(t_hit, d_hit, 0.0, 1.0), samples);
        return;
    }
    vec3 u_hit = ray.eye_unit + t_hit * ray.dir_unit;
#ifdef PAGED
    paged_at(t_hit);
#endif
    vec3 g = gradient_unit(u_hit, p.gradient_h);
    samples += 6u;
#ifdef PAGED
    if (paged_stop()) {
        paged_suspend(pix, k_hit, vec4(0.0), before);
        return;
    }
    paged_complete(pix);
#endif
    vec3 v = -ray.dir_world;
    vec3 n = length(g) >= MIN_GRADIENT ? world_normal(g, v) : v;
    vec3 rgb;
    if ((scene_flags & FLAG_SHOW_NORMALS) != 0u) {
        rgb = n * 0.5 + 0.5;
    } else {
        vec3 p_world = p.eye_world.xyz + t_hit * ray.dir_world;
        vec3 l = normalize_or(p.light_position.xyz - p_world, n);
        vec3 r = reflect(-l, n);
        vec3 base = (scene_flags & FLAG_TF) != 0u ? classify(d_hit).rgb : p.color.rgb;
        rgb = p.material_ambient.rgb * p.light_ambient.rgb * base
            + p.material_diffuse.rgb * p.light_diffuse.rgb * base * max(dot(n, l), 0.0)
            + p.material_specular.rgb * p.light_specular.rgb
                * specular_power(max(dot(r, v), 0.0), p.shininess);
    }
    // A = 1 on a hit: the background does not show; intensity does not apply (SPEC 6).
    write_pixel(pix, vec4(clamp(rgb, 0.0, 1.0), 1.0), samples);
}
