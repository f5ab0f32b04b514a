#version 450
// Pre-integrated direct volume rendering (SPEC 4): the DVR loop of dvr.comp, but each segment
// between consecutive samples adds the TF integrated over it (src/transfer/preint.rs has the
// model), looked up by (front density, back density) instead of a point lookup per sample.
// The entry point (when jitter puts the first sample past it) and the exit point are samples
// too, so the whole ray is integrated (src/reference/preint.rs does the same in f64).
#include "common.glsl"

// Binding 8: the pre-integration table, RGBA32F premultiplied colour and opacity of one
// step-long segment (x = front density, y = back density), sampled with binding 1.
layout(set = 0, binding = 8) uniform texture2D preint_tex;

// Entry i of n holds density i / (n - 1), so 0 and 1 sit on texel centres.
vec4 segment(float d_front, float d_back) {
    vec2 n = vec2(textureSize(sampler2D(preint_tex, linear_clamp), 0));
    vec2 uv = (vec2(d_front, d_back) * (n - 1.0) + 0.5) / n;
    return textureLod(sampler2D(preint_tex, linear_clamp), uv, 0.0);
}

// 1 - exp(-x) for x >= 0 without f32 cancellation for small x (error under 1e-7 relative).
float one_minus_exp(float x) {
    return x < 0.01 ? x * (1.0 - x * (0.5 - x / 6.0)) : 1.0 - exp(-x);
}

// -ln(1 - a) for a in [0, 1), the same way (the series' first dropped term is a^4 / 4).
float depth_of(float a) {
    return a < 0.01 ? a * (1.0 + a * (0.5 + a / 3.0)) : -log(max(1.0 - a, 1e-30));
}

// A segment of `fraction` (in (0, 1]) of a step over the same density ramp: its optical depth
// is the table's times fraction (exact for the linear ramp), its colour per unit opacity the
// table's (exact for constant density).
vec4 partial_segment(float d_front, float d_back, float fraction) {
    vec4 s = segment(d_front, d_back);
    float a = one_minus_exp(fraction * depth_of(s.a));
    // Below 1e-6 the ratio a / s.a is fraction to f32 precision (and s.a may be 0).
    vec3 rgb = s.a > 1e-6 ? s.rgb * (a / s.a) : s.rgb * fraction;
    return vec4(rgb, a);
}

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
    vec3 acc = vec3(0.0);
    float alpha = 0.0;
    uint samples = 0u;
    float d_front = 0.0;
    float t_front = ray.t_enter;
    // A segment needs a visible sample at each end: false at the start and after a clipped one.
    bool have_front = false;
    if (ray.jitter > 0.0) {
        vec3 u = ray.eye_unit + ray.t_enter * ray.dir_unit;
        if (!clipped(u)) {
            d_front = density(u);
            samples++;
            have_front = true;
        }
    }
    // Whether the loop reached the box exit (not max_steps, not early termination).
    bool at_exit = false;
    for (uint k = 0u; k < p.max_steps; k++) {
        float t = sample_t(ray, k);
        if (t >= ray.t_exit) {
            at_exit = true;
            break;
        }
        vec3 u = ray.eye_unit + t * ray.dir_unit;
        if (clipped(u)) {
            have_front = false;
            continue;
        }
        float d = density(u);
        samples++;
        // The threshold applies to segments: both ends at or below it add nothing.
        if (have_front && max(d_front, d) > p.threshold) {
            // Only sample 0's segment (from the entry point) can be shorter than a step.
            vec4 s = k == 0u ? partial_segment(d_front, d, (t - t_front) / p.step)
                             : segment(d_front, d);
            acc += (1.0 - alpha) * s.rgb;
            alpha += (1.0 - alpha) * s.a;
            if (alpha >= p.early_termination) {
                break;
            }
        }
        d_front = d;
        t_front = t;
        have_front = true;
    }
    // The exit segment, from the last sample to the box exit (shorter than a step).
    if (at_exit && have_front) {
        vec3 u = ray.eye_unit + ray.t_exit * ray.dir_unit;
        float fraction = (ray.t_exit - t_front) / p.step;
        if (!clipped(u) && fraction > 0.0) {
            float d = density(u);
            samples++;
            if (max(d_front, d) > p.threshold) {
                vec4 s = partial_segment(d_front, d, min(fraction, 1.0));
                acc += (1.0 - alpha) * s.rgb;
                alpha += (1.0 - alpha) * s.a;
            }
        }
    }
    write_pixel(pix, output_color(acc, alpha), samples);
}
