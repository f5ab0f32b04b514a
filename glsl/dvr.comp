#version 450
// Direct volume rendering (SPEC 4): post-classified, premultiplied front-to-back compositing
// with early ray termination.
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
    vec3 acc = vec3(0.0);
    float alpha = 0.0;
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
            if (d <= p.threshold) {
                continue;
            }
            vec4 c = classify(d);
            // Opacity correction (exponent 1 when off): alpha' = 1 - (1 - alpha)^(step / ref).
            float a = (p.flags & FLAG_OPACITY_CORRECTION) != 0u
                ? 1.0 - pow(max(1.0 - c.a, 0.0), p.opacity_exponent)
                : c.a;
            acc += (1.0 - alpha) * c.rgb * a;
            alpha += (1.0 - alpha) * a;
            if (alpha >= p.early_termination) {
                done = true;
                break;
            }
        }
    }
    write_pixel(pix, output_color(acc, alpha), samples);
}
