#version 450
// Maximum intensity projection (SPEC 5): the largest visible density, classified once. With
// skipping, a brick whose maximum cannot beat the ray's running maximum is not sampled.
#include "common.glsl"

void main() {
    uvec2 pix = gl_GlobalInvocationID.xy;
    if (outside_image(pix)) {
        return;
    }
    Ray ray;
    if (!setup_ray(pix, ray)) {
        write_pixel(pix, vec4(p.background.rgb, 0.0), 0u);
        return;
    }
    // -1 marks "no visible sample yet": every density is >= 0.
    float max_d = -1.0;
    uint samples = 0u;
    Span span = visible_span(ray);
    // Adaptive steps' error budget (SPEC 3b): DVR's; unused here.
    float spent = 0.0;
    uint k = span.first;
    // Bounded: every pass advances k (next_run's contract), and k stops at span.end; no density
    // beats 1.
    while (k < span.end && max_d < 1.0) {
        uint stride;
        uint run_end = next_run(ray, k, span, max_d, 1.0, RUN_BRICKS, spent, stride);
        for (; k < run_end; k++) {
            float d = density(ray.eye_unit + sample_t(ray, k) * ray.dir_unit);
            samples++;
            if (d > p.threshold) {
                max_d = max(max_d, d);
            }
        }
    }
    if (max_d < 0.0) {
        write_pixel(pix, vec4(p.background.rgb, 0.0), samples);
        return;
    }
    vec4 c = classify(max_d);
    write_pixel(pix, output_color(c.rgb * c.a, c.a), samples);
}
