#version 450
// Pre-integrated direct volume rendering (SPEC 4): the DVR loop of dvr.comp, but each segment
// between consecutive samples adds the TF integrated over it (src/transfer/preint.rs has the
// model), looked up by (front density, back density) instead of a point lookup per sample.
// The two ends of the ray's visible interval (the box entry and exit, or where the clip plane
// cuts the ray) are points too where the lattice does not land on them, and the partial
// segments to them are integrated over their own length, so the whole visible interval is
// integrated (src/reference/preint.rs does the same in f64).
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

// src/transfer/preint.rs's PARTIAL_MAX_SUBSTEPS and MIN_SUBSTEPS.
const uint PARTIAL_MAX_SUBSTEPS = 32u;
const uint PARTIAL_MIN_SUBSTEPS = 4u;

// A partial segment from d_front to d_back, `fraction` (in (0, 1]) of a step long: the table's
// formula for its own length (transfer::preint::partial_segment), midpoint sub-segments, two per
// LUT texel crossed, each composited exactly for its constant density.
vec4 partial_segment(float d_front, float d_back, float fraction) {
    uint crossed = uint(ceil(abs(d_back - d_front) * 256.0));
    uint m = clamp(2u * crossed, PARTIAL_MIN_SUBSTEPS, PARTIAL_MAX_SUBSTEPS);
    // Optical depth per unit -ln(1 - alpha) of one sub-segment: its length in reference steps.
    float sub = fraction * p.opacity_exponent / float(m);
    vec3 rgb = vec3(0.0);
    float transmit = 1.0;
    for (uint i = 0u; i < m; i++) {
        float w = (float(i) + 0.5) / float(m);
        vec4 c = classify(mix(d_front, d_back, w));
        float a = one_minus_exp(sub * depth_of(c.a));
        rgb += transmit * a * c.rgb;
        transmit *= 1.0 - a;
    }
    return vec4(rgb, 1.0 - transmit);
}

// The ray's visible interval [v0, v1]: [t_enter, t_exit] cut by the clip plane's half-space
// (reference::Reference::visible_interval); false where nothing is visible.
bool visible_interval(Ray ray, out float v0, out float v1) {
    v0 = ray.t_enter;
    v1 = ray.t_exit;
    if ((scene_flags & FLAG_CLIP) != 0u) {
        float s0 = dot(p.clip_plane.xyz, ray.eye_unit) + p.clip_plane.w;
        float s1 = dot(p.clip_plane.xyz, ray.dir_unit);
        if (s1 == 0.0) {
            return s0 <= 0.0;
        }
        if (s1 > 0.0) {
            v1 = min(v1, -s0 / s1);
        } else {
            v0 = max(v0, -s0 / s1);
        }
    }
    return v0 < v1;
}

vec3 acc = vec3(0.0);
float alpha = 0.0;

// Composites one segment's premultiplied colour and opacity; true once early termination
// ends the ray.
bool composite(vec4 s) {
    acc += (1.0 - alpha) * s.rgb;
    alpha += (1.0 - alpha) * s.a;
    return alpha >= p.early_termination;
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
    float v0;
    float v1;
    if (!visible_interval(ray, v0, v1)) {
        write_pixel(pix, output_color(vec3(0.0), 0.0), 0u);
        return;
    }
    Span span = visible_span(ray);
    uint samples = 0u;
    // The point before the next sample: the interval's entry unless the first sample lies on it.
    float t_front = v0;
    float d_front = 0.0;
    bool have_front = false;
    float t_first = span.first < span.end ? sample_t(ray, span.first) : v1;
    if (t_first > v0) {
        d_front = density(ray.eye_unit + v0 * ray.dir_unit);
        samples++;
        have_front = true;
    }
    bool ended = false;
    for (uint k = span.first; k < span.end; k++) {
        float t = sample_t(ray, k);
        float d = density(ray.eye_unit + t * ray.dir_unit);
        samples++;
        // The threshold applies to segments: both ends at or below it add nothing.
        if (have_front && max(d_front, d) > p.threshold) {
            // Only the first sample's segment (from the entry point) is a partial one.
            vec4 s = k == span.first ? partial_segment(d_front, d, (t - t_front) / p.step)
                                     : segment(d_front, d);
            if (composite(s)) {
                ended = true;
                break;
            }
        }
        d_front = d;
        t_front = t;
        have_front = true;
    }
    // The exit segment, from the last point to the interval's exit, when the lattice ran past
    // it (not when max_steps ended the ray).
    if (!ended && have_front && span.end < p.max_steps && v1 > t_front) {
        float d = density(ray.eye_unit + v1 * ray.dir_unit);
        samples++;
        if (max(d_front, d) > p.threshold) {
            composite(partial_segment(d_front, d, min((v1 - t_front) / p.step, 1.0)));
        }
    }
    write_pixel(pix, output_color(acc, alpha), samples);
}
