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
    float brick_end = -1.0;
    for (uint k = 0u; k < p.max_steps; k++) {
        float t = ray.t_enter + (float(k) + ray.jitter) * p.step;
        if (t >= ray.t_exit) {
            break;
        }
        uint next = skip_empty(ray, k, t, brick_end);
        if (next != k) {
            k = next - 1u;  // the loop's increment lands on `next`
            continue;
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
    if (max_d < 0.0) {
        write_pixel(pix, vec4(p.background.rgb, 0.0), samples);
        return;
    }
    vec4 c = classify(max_d);
    write_pixel(pix, output_color(c.rgb * c.a, c.a), samples);
}
