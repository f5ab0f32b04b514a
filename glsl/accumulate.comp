// Progressive refinement (the viewer's running mean of jittered frames, `src/viewer/refine.rs`).
//
// Frame `push.index` (0-based) of the view was just drawn into `frame_image` (RGBA32F, after
// the output rule). Each invocation takes one TILE x TILE block of pixels: it adds the frame to
// the running sum (frame 0 starts it), writes the mean sum / (index + 1) to `mean_image` (what
// the window shows), and writes the block's largest change of the mean from the previous frame
// (over pixels and channels) to `change`, one float per block, for the host to read: the mean
// has settled when no block moved by more than half a level.
//
// Its own descriptor set (not the passes' binding table: build.rs's STANDALONE list).
#version 450

layout(local_size_x = 8, local_size_y = 8, local_size_z = 1) in;

layout(set = 0, binding = 0, rgba32f) uniform readonly image2D frame_image;
layout(set = 0, binding = 1, rgba32f) uniform image2D sum_image;
layout(set = 0, binding = 2, rgba8) uniform writeonly image2D mean_image;
layout(set = 0, binding = 3, std430) buffer Change { float change[]; };

layout(push_constant) uniform Push { uint index; } push;

const int TILE = 8;

void main() {
    ivec2 size = imageSize(sum_image);
    ivec2 tiles = (size + ivec2(TILE - 1)) / TILE;
    ivec2 t = ivec2(gl_GlobalInvocationID.xy);
    if (t.x >= tiles.x || t.y >= tiles.y) {
        return;
    }
    bool first = push.index == 0u;
    float n = float(push.index) + 1.0;
    float most = 0.0;
    for (int dy = 0; dy < TILE; dy++) {
        for (int dx = 0; dx < TILE; dx++) {
            ivec2 p = t * TILE + ivec2(dx, dy);
            if (p.x >= size.x || p.y >= size.y) {
                continue;
            }
            vec4 x = imageLoad(frame_image, p);
            vec4 sum = x;
            if (!first) {
                sum = imageLoad(sum_image, p) + x;
                // The mean moved by (x - previous mean) / n.
                vec4 d = abs(x - (sum - x) / (n - 1.0)) / n;
                most = max(most, max(max(d.x, d.y), max(d.z, d.w)));
            }
            imageStore(sum_image, p, sum);
            imageStore(mean_image, p, sum / n);
        }
    }
    change[t.y * tiles.x + t.x] = most;
}
