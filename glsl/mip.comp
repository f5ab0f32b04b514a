#version 450
// Maximum intensity projection (SPEC 5): the largest visible density, classified once. With
// skipping, a brick whose maximum cannot beat the ray's running maximum is not sampled. The
// march is glsl/march.glsl's.
#include "common.glsl"

// The running maximum; -1 marks "no visible sample yet": every density is >= 0.
float max_d = -1.0;

// No density beats 1.
bool march_more() {
    return max_d < 1.0;
}

// A brick whose maximum cannot beat the running maximum adds nothing.
float march_floor() {
    return max_d;
}

float march_transmittance() {
    return 1.0;
}

bool march_visit(uint k, float t, vec3 u, float d, uint len) {
    if (d > p.threshold) {
        max_d = max(max_d, d);
    }
    return false;
}

// Short runs: a brick is judged against the running maximum where a run starts, so runs of 4
// bricks skip more than runs to the next empty brick (Engine: 7.2 M samples against 9.9 M).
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
    uint samples = march(ray, span, k);
    if (max_d < 0.0) {
        write_pixel(pix, vec4(p.background.rgb, 0.0), samples);
        return;
    }
    vec4 c = classify(max_d);
    write_pixel(pix, output_color(c.rgb * c.a, c.a), samples);
}
