#version 450
// The occupancy grid: per brick of brick_grid.w^3 voxels, the min and max normalized value
// over the brick and a one-voxel apron on every side, so that every trilinear sample whose
// position lies in the brick reads only voxels the range covers (its 8 texels are floor(x) and
// floor(x) + 1), and the largest difference between two neighbouring voxels there (the trilinear
// field's slope bound in texel units, for adaptive steps). One invocation per brick.
#include "common.glsl"

void main() {
    load_params();
    uvec3 b = gl_GlobalInvocationID;
    if (any(greaterThanEqual(b, p.brick_grid.xyz))) {
        return;
    }
    int side = int(p.brick_grid.w);
    ivec3 hi = ivec3(p.volume_size.xyz) - 1;
    ivec3 first = clamp(ivec3(b) * side - 1, ivec3(0), hi);
    ivec3 last = clamp(ivec3(b + 1u) * side + 1, ivec3(0), hi);
    float lo_v = 1.0;
    float hi_v = 0.0;
    float slope = 0.0;
    // Bounded: at most (side + 2)^3 voxels.
    for (int z = first.z; z <= last.z; z++) {
        for (int y = first.y; y <= last.y; y++) {
            for (int x = first.x; x <= last.x; x++) {
                float v = voxel(ivec3(x, y, z));
                lo_v = min(lo_v, v);
                hi_v = max(hi_v, v);
                // Neighbours inside the region: +x, +y, +z (clamped to it: a zero difference).
                ivec3 q = min(ivec3(x, y, z) + 1, last);
                float vx = voxel(ivec3(q.x, y, z));
                float vy = voxel(ivec3(x, q.y, z));
                float vz = voxel(ivec3(x, y, q.z));
                slope = max(slope, max(abs(vx - v), max(abs(vy - v), abs(vz - v))));
            }
        }
    }
    brick_range[b.x + p.brick_grid.x * (b.y + p.brick_grid.y * b.z)] = vec4(lo_v, hi_v, slope, 0.0);
}
