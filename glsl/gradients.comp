#version 450
// The precomputed gradient volume for shaded DVR (`render.shading.gradients = precomputed`):
// per voxel, central differences of the normalized values with a one-voxel offset (one-sided at
// the faces), in value units per unit of U, and the normalized value itself (the fourth
// channel: with FLAG_GRADIENT_DENSITY the reader samples densities there, so one filtered read
// gives a sample's density and its gradient); the window is applied by the reader. One
// invocation per voxel.
#include "common.glsl"

// Binding 10: the gradient volume (RGBA16F), read back through binding 9 by dvr.comp.
layout(set = 0, binding = 10, rgba16f) uniform writeonly image3D gradient_out;

void main() {
    load_params();
    ivec3 i = ivec3(gl_GlobalInvocationID);
    ivec3 n = ivec3(p.volume_size.xyz);
    if (any(greaterThanEqual(i, n))) {
        return;
    }
    vec3 g = vec3(0.0);
    for (int a = 0; a < 3; a++) {
        ivec3 lo = i;
        ivec3 hi = i;
        lo[a] = max(i[a] - 1, 0);
        hi[a] = min(i[a] + 1, n[a] - 1);
        // Neighbours (hi - lo) texels apart, a texel 2 / n wide in U; none on a 1-voxel axis.
        float span = float(hi[a] - lo[a]) * 2.0 / float(n[a]);
        g[a] = span > 0.0 ? (voxel(hi) - voxel(lo)) / span : 0.0;
    }
    imageStore(gradient_out, i, vec4(g, voxel(i)));
}
