#version 450
// Maximum intensity projection (SPEC 5): the largest visible density, classified once.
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
    bool done = false;
    uint k = 0u;
    // Bounded: every pass advances k (next_run's contract), and k stops at max_steps.
    while (!done && k < p.max_steps) {
        uint run_end = next_run(ray, k);
        for (; k < run_end; k++) {
            float t = sample_t(ray, k);
            if (t >= ray.t_exit) {
                done = true;
                break;
            }
            vec3 u = ray.eye_unit + t * ray.dir_unit;
            if (clipped(u)) {
                continue;
            }
            float d = density(u);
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
