#version 450
// Pre-integrated direct volume rendering (SPEC 4): the DVR loop of dvr.comp, but each segment
// between consecutive samples adds the TF integrated over it (src/transfer/preint.rs has the
// model), looked up by (front density, back density) instead of a point lookup per sample.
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
    float d_front = 0.0;
    // A segment needs a visible sample at each end: false at the start and after a clipped one.
    bool have_front = false;
    for (uint k = 0u; k < p.max_steps; k++) {
        float t = ray.t_enter + (float(k) + ray.jitter) * p.step;
        if (t >= ray.t_exit) {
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
            vec4 s = segment(d_front, d);
            acc += (1.0 - alpha) * s.rgb;
            alpha += (1.0 - alpha) * s.a;
            if (alpha >= p.early_termination) {
                break;
            }
        }
        d_front = d;
        have_front = true;
    }
    write_pixel(pix, output_color(acc, alpha), samples);
}
