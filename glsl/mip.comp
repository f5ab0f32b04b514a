#version 450
// Maximum intensity projection (SPEC 5): the largest visible density over the threshold,
// classified once. With skipping, a brick whose maximum cannot beat the ray's running maximum is
// not sampled. The march is glsl/march.glsl's.
#include "common.glsl"

// The window is monotone, so the largest density is the window of the largest trilinear
// value, and some density beats the threshold exactly when that one does: the march keeps the
// running maximum of the values before the window, and the window and the threshold are applied
// once, to it (a sample costs its read and a max). -1 marks "no sample yet": every value is >= 0.
float max_v = -1.0;

// The running maximum's density, or -1 before the first sample.
float max_density() {
    return max_v < 0.0 ? -1.0 : window(max_v);
}

// No density beats 1.
bool march_more() {
    return max_density() < 1.0;
}

// A brick whose maximum cannot beat the running maximum adds nothing.
float march_floor() {
    return max_density();
}

float march_transmittance() {
    return 1.0;
}

bool march_visit(uint k, float t, vec3 u, float v, uint len) {
    max_v = max(max_v, v);
    return false;
}

// The march hands march_visit the values before the window.
#define MARCH_DENSITY trilinear
// And the paged march's segments, theirs.
#define PAGED_SEG_DENSITY paged_seg_trilinear

// Short runs where MIP walks (volumes with cavities): a brick is judged against the running
// maximum where a run starts, so runs of 4 bricks skip more than runs to the next empty brick
// (Engine: 7.2 M samples against 9.9 M).
#define PASS_RUN_BRICKS 4u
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
        max_v = state.acc.x;
        before = state.samples;
    }
    uint samples = before + march(ray, span, k);
    if (paged_stop()) {
        paged_suspend(pix, k, vec4(max_v, 0.0, 0.0, 0.0), samples);
        return;
    }
    paged_complete(pix);
#else
    uint samples = march(ray, span, k);
#endif
    float d = max_density();
    if (d <= p.threshold) {
        write_pixel(pix, vec4(p.background.rgb, 0.0), samples);
        return;
    }
    vec4 c = classify(d);
    write_pixel(pix, output_color(c.rgb * c.a, c.a), samples);
}
