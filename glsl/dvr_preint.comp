#version 450
// Pre-integrated direct volume rendering (SPEC 4): the DVR loop of dvr.comp, but each segment
// between consecutive samples adds the TF integrated over it (src/transfer/preint.rs has the
// model), looked up by (front density, back density) instead of a point lookup per sample.
// The two ends of the ray's visible interval (the box entry and exit, or where the clip plane
// cuts the ray) are points too where the lattice does not land on them, and the partial
// segments to them are integrated over their own length, so the whole visible interval is
// integrated (src/reference/preint.rs does the same in f64). The empty bricks at the ray's two
// ends are skipped (occupied_span, with the pass's own mask); the segments at the skipped
// samples' ends are composited (close_gap), so the image does not change.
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

// The ray's state (private to an invocation; main() sets it first).
vec3 acc;
float alpha;
Ray ray;
uint samples;

// Composites one segment's premultiplied colour and opacity; true once early termination
// ends the ray.
bool composite(vec4 s) {
    acc += (1.0 - alpha) * s.rgb;
    alpha += (1.0 - alpha) * s.a;
    return alpha >= p.early_termination;
}

// The front: the point the next segment starts from, lattice sample k_front, or the interval's
// entry point (k_front = the first sample - 1, front_is_entry) where the lattice misses it.
bool have_front;
bool front_is_entry;
int k_front;
float t_front;
float d_front;

// The segment from the front to lattice sample k (distance t, density d), which becomes the
// front; true once early termination ends the ray. The threshold applies to segments: both
// ends at or below it add nothing.
bool segment_to(uint k, float t, float d) {
    bool ends = false;
    if (have_front && max(d_front, d) > p.threshold) {
        // Only the segment from the entry point is a partial one.
        vec4 s;
        if (front_is_entry) {
            s = partial_segment(d_front, d, (t - t_front) / p.step);
        } else {
            s = segment(d_front, d);
        }
        ends = composite(s);
    }
    have_front = true;
    front_is_entry = false;
    k_front = int(k);
    t_front = t;
    d_front = d;
    return ends;
}

// Lattice sample k's distance and density (counted).
float read_sample(uint k, out float t) {
    t = sample_t(ray, k);
    samples++;
    return density(ray.eye_unit + t * ray.dir_unit);
}

// Before sample k (k > first): brings the front to sample k - 1 where empty-space skipping
// left samples out between them. The skipped samples lie in bricks where the TF is 0 over the
// whole range (the pre-integrated pass's mask, policy::skipping), and two consecutive ones in
// neighbouring bricks, whose ranges share the apron's voxels: the linear density between them
// stays where the TF is 0, so those segments add nothing. The two at the gap's ends may: the
// one from the front to the first skipped sample is composited, and sample k - 1 becomes the
// front of the one to k. True once early termination ends the ray.
bool close_gap(uint k) {
    if (have_front && k_front + 1 == int(k)) {
        return false;
    }
    if (have_front) {
        uint k1 = uint(k_front + 1);
        float t1;
        float d1 = read_sample(k1, t1);
        if (segment_to(k1, t1, d1)) {
            return true;
        }
        if (k1 + 1u == k) {
            return false;
        }
    }
    float t0;
    float d0 = read_sample(k - 1u, t0);
    have_front = false;
    return segment_to(k - 1u, t0, d0);
}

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
    float v0;
    float v1;
    if (!visible_interval(ray, v0, v1)) {
        write_pixel(pix, output_color(vec3(0.0), 0.0), 0u);
        return;
    }
    Span span = visible_span(ray);
    acc = vec3(0.0);
    alpha = 0.0;
    samples = 0u;
    have_front = false;
    front_is_entry = false;
    // The front starts at the interval's entry unless the first sample lies on it.
    float t_first = span.first < span.end ? sample_t(ray, span.first) : v1;
    if (t_first > v0) {
        d_front = density(ray.eye_unit + v0 * ray.dir_unit);
        samples++;
        t_front = v0;
        k_front = int(span.first) - 1;
        have_front = true;
        front_is_entry = true;
    }
    bool ended = false;
    // Empty-space skipping at the ray's two ends (FLAG_SKIP_ENTRY, occupied_span); close_gap
    // composites the segments at the skipped samples' ends.
    Span occupied = span;
    if ((scene_flags & FLAG_SKIP_ENTRY) != 0u) {
        occupied = occupied_span(ray, span);
    }
    uint k = occupied.first;
    if (k < occupied.end) {
        if (k > span.first) {
            ended = close_gap(k);
        } else {
            // The ray's first sample: the segment from the entry point is a partial one.
            float t;
            float d = read_sample(k, t);
            ended = segment_to(k, t, d);
            k++;
        }
    }
    // The run's segments, one table lookup each (nothing else in the loop's body: on a SIMD
    // CPU driver a loop's body costs each pass whatever its branches take).
    float front = d_front;
    for (; !ended && k < occupied.end; k++) {
        float d = density(ray.eye_unit + sample_t(ray, k) * ray.dir_unit);
        samples++;
        if (max(front, d) > p.threshold && composite(segment(front, d))) {
            ended = true;
        }
        front = d;
    }
    if (k > occupied.first) {
        d_front = front;
        k_front = int(k) - 1;
        t_front = sample_t(ray, k - 1u);
    }
    if (!ended && span.end > span.first) {
        ended = close_gap(span.end);
    }
    if (!ended && have_front && span.end < p.max_steps && v1 > t_front) {
        float d = density(ray.eye_unit + v1 * ray.dir_unit);
        samples++;
        if (max(d_front, d) > p.threshold) {
            composite(partial_segment(d_front, d, min((v1 - t_front) / p.step, 1.0)));
        }
    }
    write_pixel(pix, output_color(acc, alpha), samples);
}
