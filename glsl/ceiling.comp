#version 450
// The sampling ceiling: the same rays and the same trilinear samples as the DVR pass, and
// nothing else (no clip, no classification, no early termination). What the device can do.
#include "common.glsl"

void main() {
    load_params();
    uvec2 pix = gl_GlobalInvocationID.xy;
    if (outside_image(pix)) {
        return;
    }
    Ray ray;
    if (!setup_ray(pix, ray)) {
        write_pixel(pix, vec4(0.0), 0u);
        return;
    }
    float sum = 0.0;
    uint samples = 0u;
    for (uint k = 0u; k < p.max_steps; k++) {
        float t = sample_t(ray, k);
        if (t >= ray.t_exit) {
            break;
        }
        sum += density(ray.eye_unit + t * ray.dir_unit);
        samples++;
    }
    // The sum is written so the compiler cannot drop the samples.
    write_pixel(pix, vec4(sum / float(max(samples, 1u))), samples);
}
