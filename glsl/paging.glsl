// Paged volumes (SPEC 8): level choice and address translation, shared by every paged pass
// (the `-paged` modules, `#define PAGED`). Included by common.glsl; src/render/paged.rs and
// src/render/pool.rs hold the host side of every table read here.
//
// The volume is a pyramid of levels cut into bricks of BRICK^3 voxels. A resident brick sits in
// a slot of the pool, binding 0's 3D texture (the atlas, in the data's precision; with PAIRS
// binding 11's slice pairs, twice the bytes, as the unpaged PAIRS layout): SLOT^3 texels
// holding the brick's voxels from 32 b - 2 to 32 b + 33 per axis (a two-voxel apron, clamped at
// the level's edge). A sample's eight taps lie inside its brick's slot, so the sampler's trilinear
// filter in the slot is the unpaged filter; the second apron voxel keeps the march's segments
// (paging_march.glsl) and their gradient taps inside one slot. A page-table entry per brick
// (binding 15, all levels one after another) says: not resident, empty (no sample in it can add
// anything: nothing to fetch) or the slot it is in, with which of its eight 16^3 cells can add
// something.
//
// A sample whose brick is not resident asks for it (up to PAGED_WORDS per ray a pass, binding
// 16: naga's GLSL front end has no atomics, so each ray writes its own words and the host
// deduplicates them) and reads the finest coarser level that is resident (the coarsest always
// is): no holes. With PAGED_EXACT (vkvol render) the ray stops there instead and keeps its state
// (binding 18), and the next pass resumes it once the host has uploaded what was asked; its
// words then also name the resident bricks its stopped sample read (PAGED_RESIDENT), which the
// host keeps while it loads the others, so a sample that needs several bricks at once (gradient
// taps across a border) gets them all.

const uint BRICK = 32u;
const uint APRON = 2u;
const uint SLOT = 36u;  // BRICK + 2 APRON
const uint MAX_LEVELS = 16u;
// Page-table entries: 0 not resident, 1 empty, else the slot + PAGE_FIRST_SLOT (the low
// PAGE_CELL_SHIFT bits), with PAGE_SKIP where no sample in the brick adds anything but gradient
// taps beside it read its voxels (the march skips its samples), and in bits PAGE_CELL_SHIFT to
// PAGE_CELL_SHIFT + 7 bit x + 2 y + 4 z set where cell (x, y, z) of the brick (16^3 voxels, the
// unpaged skipping's bricks) may add something (the march skips the others).
const uint PAGE_MISSING = 0u;
const uint PAGE_EMPTY = 1u;
const uint PAGE_FIRST_SLOT = 2u;
const uint PAGE_SKIP = 0x80000000u;
const uint PAGE_CELL_SHIFT = 23u;
const uint PAGE_SLOT_BITS = (1u << PAGE_CELL_SHIFT) - 1u;
const uint CELL = 16u;

// The slot of a resident entry.
uint paged_slot(uint e) {
    return (e & PAGE_SLOT_BITS) - PAGE_FIRST_SLOT;
}
// Paging.mode.x bits.
const uint PAGED_EXACT = 1u;
// Words a ray records a pass at most: page-table index + 1, with PAGED_RESIDENT for a brick it
// read (PAGED_EXACT), without for one it asked for. A sample and its gradient taps read 7
// bricks at most; iso's refinement adds a few.
const uint PAGED_WORDS = 12u;
const uint PAGED_RESIDENT = 0x80000000u;
// RayState.status.
const uint RAY_FRESH = 0u;
const uint RAY_RUNNING = 1u;
const uint RAY_DONE = 2u;

struct Paging {
    uvec4 slots;       // xyz slots per axis of the atlas, w the number of levels
    vec4 atlas_size;   // xyz texels per axis
    vec4 lod;          // x = 2 tan(fov_y / 2) / height, y = v0, z = lod_bias, w = fixed level or -1 (auto)
    uvec4 mode;        // x PAGED_* bits, y the pass number (slot use stamps), zw unused
    uvec4 level_dims[MAX_LEVELS];  // xyz voxels of level l, w its first page-table entry
    uvec4 level_grid[MAX_LEVELS];  // xyz bricks per axis of level l
};

// Binding 14: the paging parameters, read through the pushed index as binding 5 is.
layout(set = 0, binding = 14, std140) uniform PagingBlock { Paging pagings[1]; };
// Binding 15: the page tables.
layout(set = 0, binding = 15, std430) buffer PageTable { uint page_table[]; };
// Binding 16: per pixel, PAGED_WORDS words: the bricks its ray asked for (and read) this pass;
// 0: none.
layout(set = 0, binding = 16, std430) buffer RayRequests { uint ray_words[]; };
// Binding 17: per slot, the last pass that read it (the host's LRU).
layout(set = 0, binding = 17, std430) buffer SlotUse { uint slot_used[]; };

// A ray's progress between passes (PAGED_EXACT): the lattice index it resumes at and what it
// has gathered (DVR: premultiplied colour and opacity; MIP: the running maximum in x).
struct RayState {
    vec4 acc;
    uint k;
    uint samples;
    uint status;
    uint pad;
};
// Binding 18: per pixel, its ray's state.
layout(set = 0, binding = 18, std430) buffer RayStates { RayState ray_state[]; };

// The parameters without the per-level arrays, private to the invocation (load_paging), and
// the current sample's level's entries: a private copy of the arrays, indexed by level, would
// sit in scratch memory on a CPU driver (lavapipe: several times slower a sample).
struct PagingHead {
    uvec4 slots;
    vec4 atlas_size;
    vec4 lod;
    uvec4 mode;
};
PagingHead pg;
uvec4 paged_dims;  // level paged_level's level_dims
uvec4 paged_grid;  // and level_grid

// Level l's voxels (xyz) and first page-table entry (w), and its bricks per axis.
uvec4 level_dims(uint l) {
    return pagings[pc.params_index].level_dims[l];
}

uvec4 level_grid(uint l) {
    return pagings[pc.params_index].level_grid[l];
}
// The level the current sample reads (paged_at, paged_set_level), and whether any read missed
// this pass.
uint paged_level = 0u;
bool paged_missed = false;
// The ray's pixel, the words it wrote this sample (straight to binding 16: a private array of
// them would stay live through the march, in registers or worse on a CPU driver), the last one,
// and the resident brick the sample started in.
uint paged_ray = 0u;
uint paged_word_count = 0u;
uint paged_last_word = 0u;
uint paged_sample_brick = 0xffffffffu;
// The last page-table entry looked up: a ray looks up each brick it enters once. For a
// resident one, its slot's first texel in the atlas (the slot number divided by the atlas's
// shape once a lookup: on a CPU driver a vector integer division is scalarised).
uint paged_cached_index = 0xffffffffu;
uint paged_cached_entry = 0u;
vec3 paged_cached_origin = vec3(0.0);

void load_paging() {
    uint i = pc.params_index;
    pg = PagingHead(pagings[i].slots, pagings[i].atlas_size, pagings[i].lod, pagings[i].mode);
    paged_level = 0u;
    paged_dims = level_dims(0u);
    paged_grid = level_grid(0u);
}

// Makes level l the current sample's.
void paged_set_level(uint l) {
    if (l != paged_level) {
        paged_level = l;
        paged_dims = level_dims(l);
        paged_grid = level_grid(l);
    }
}

// SPEC 8's level for a sample at world distance t: fixed, or the distance rule in f32
// (policy::lod::LodFrame::level in f64).
void paged_at(float t) {
    uint last = pg.slots.w - 1u;
    if (pg.lod.w >= 0.0) {
        paged_set_level(min(uint(pg.lod.w), last));
        return;
    }
    float l = floor(log2(t * pg.lod.x / pg.lod.y)) + pg.lod.z;
    // A sample at the eye: log2(0) = -inf, level 0 (NaN fails the comparison too).
    paged_set_level(l > 0.0 ? min(uint(l), last) : 0u);
}

// Whether the ray must stop here: a read missed and the render completes exactly.
bool paged_stop() {
    return paged_missed && (pg.mode.x & PAGED_EXACT) != 0u;
}

// Writes a word for the host (which deduplicates; a word just written is not written again).
void paged_note(uint word) {
    if (word == paged_last_word || paged_word_count >= PAGED_WORDS) {
        return;
    }
    ray_words[paged_ray * PAGED_WORDS + paged_word_count] = word;
    paged_word_count++;
    paged_last_word = word;
}

void paged_request(uint index) {
    paged_note(index + 1u);
}

// A new lattice sample (PAGED_EXACT): what the ray notes from here is what its next stop needs:
// the brick it last looked up (a resident brick is noted once, when it is looked up) and those
// it looks up from here.
void paged_new_sample() {
    if ((pg.mode.x & PAGED_EXACT) != 0u) {
        paged_word_count = 0u;
        paged_last_word = 0u;
        paged_sample_brick = paged_cached_entry >= PAGE_FIRST_SLOT ? paged_cached_index
                                                                   : 0xffffffffu;
    }
}

// The first texel of slot s in the atlas.
vec3 paged_slot_origin(uint s) {
    uvec3 n = pg.slots.xyz;
    // s / n.x and q / n.y in f32, exact for s < 2^23 (pool_slots' MAX_SLOTS): (s + 0.5) / n lies
    // at least 0.5 / n from an integer, and one rounding errs by at most s / n 2^-24. A vector
    // integer division is scalarised on a CPU driver.
    uint q = uint((float(s) + 0.5) / float(n.x));
    uint z = uint((float(q) + 0.5) / float(n.y));
    return vec3(uvec3(s - q * n.x, q - z * n.y, z) * SLOT);
}

// The page-table entry at `index`, looked up once per brick a ray enters; a resident brick's
// slot is stamped with the pass that read it.
uint paged_entry(uint index) {
    if (index != paged_cached_index) {
        paged_cached_index = index;
        paged_cached_entry = page_table[index];
        if (paged_cached_entry >= PAGE_FIRST_SLOT) {
            uint slot = paged_slot(paged_cached_entry);
            paged_cached_origin = paged_slot_origin(slot);
            slot_used[slot] = pg.mode.y;
            if ((pg.mode.x & PAGED_EXACT) != 0u) {
                paged_note((index + 1u) | PAGED_RESIDENT);
            }
        }
    }
    return paged_cached_entry;
}

// The trilinear value at texel coordinate x of a level (paged_texel) through a slot whose
// atlas texel is x + offset (an integer offset). In slice pairs (PAIRS: layer z of an RG 2D
// array holds atlas slice z and slice z + 1, the slot's last slice twice) the lerp along z
// takes its weight and layer from x itself, so its weight is the unpaged layout's exactly,
// whatever the atlas's size; the sampler's bilinear read takes x and y as the 3D pool does.
float paged_atlas_read(vec3 x, vec3 offset) {
#ifdef PAIRS
    float layer = floor(x.z);
    vec3 at = vec3((x.xy + offset.xy + 0.5) / pg.atlas_size.xy, layer + offset.z);
    vec2 v = textureLod(sampler2DArray(volume_pairs, linear_clamp), at, 0.0).rg;
    return mix(v.x, v.y, x.z - layer);
#else
    vec3 s = x + offset;
    return textureLod(sampler3D(volume_tex, linear_clamp), (s + 0.5) / pg.atlas_size.xyz, 0.0).r;
#endif
}

// The voxel at atlas texel s.
float paged_atlas_fetch(ivec3 s) {
#ifdef PAIRS
    return texelFetch(sampler2DArray(volume_pairs, linear_clamp), s, 0).r;
#else
    return texelFetch(sampler3D(volume_tex, linear_clamp), s, 0).r;
#endif
}

// SPEC 2's uvw of a point u in U.
vec3 paged_uvw(vec3 u) {
    return u * 0.5 + 0.5;
}

// The sampler's texel coordinate of uvw in a level of n voxels a side, clamped as clamp to edge
// reads: then the eight taps are those of the unpaged filter and lie in one brick's slot.
vec3 paged_texel(vec3 uvw, vec3 n) {
    return clamp(uvw * n - 0.5, vec3(0.0), n - 1.0);
}

// The brick of a level with grid g holding texel coordinate x (paged_texel).
uvec3 paged_brick_of(vec3 x, uvec3 g) {
    return min(uvec3(x) / BRICK, g - 1u);
}

// The page-table index of brick b of a level whose first entry is `first` and grid `g`.
uint paged_index(uint first, uvec3 g, uvec3 b) {
    return first + b.x + g.x * (b.y + g.y * b.z);
}

// SPEC 2's trilinear value at u (before the window) at the current sample's level, or the
// finest coarser resident one where its brick is missing (asking for it). -1 in an empty brick:
// below every value, it adds nothing in any pass (DVR: density 0 there adds nothing either).
float paged_trilinear(vec3 u) {
    vec3 uvw = paged_uvw(u);
    uint levels = pg.slots.w;
    uvec4 dims = paged_dims;
    uvec3 grid = paged_grid.xyz;
    for (uint l = paged_level; l < levels; l++) {
        if (l != paged_level) {
            dims = level_dims(l);
            grid = level_grid(l).xyz;
        }
        vec3 x = paged_texel(uvw, vec3(dims.xyz));
        uvec3 b = paged_brick_of(x, grid);
        uint index = paged_index(dims.w, grid, b);
        uint e = paged_entry(index);
        if (e >= PAGE_FIRST_SLOT) {
            // Texel x of the level is texel x - 32 b + 2 of the slot (an integer offset).
            return paged_atlas_read(x, paged_cached_origin + float(APRON) - vec3(b * BRICK));
        }
        if (e == PAGE_EMPTY) {
            return -1.0;
        }
        paged_missed = true;
        paged_request(index);
        // An exact pass stops the ray here: no coarser level is read (or asked for) in its place.
        if ((pg.mode.x & PAGED_EXACT) != 0u) {
            return -1.0;
        }
    }
    return -1.0;  // unreachable: the coarsest level is pinned
}

// The normalized voxel at texel i of the current sample's level (SPEC 2's texel), or of the
// finest coarser resident level's texel under it where its brick is missing.
float paged_voxel(ivec3 i) {
    uint levels = pg.slots.w;
    uvec3 t = uvec3(max(i, ivec3(0)));
    for (uint l = paged_level; l < levels; l++) {
        uvec4 dims = level_dims(l);
        uvec3 grid = level_grid(l).xyz;
        uvec3 x = min(t, dims.xyz - 1u);
        uvec3 b = min(x / BRICK, grid - 1u);
        uint index = paged_index(dims.w, grid, b);
        uint e = paged_entry(index);
        if (e >= PAGE_FIRST_SLOT) {
            ivec3 s = ivec3(paged_cached_origin) + int(APRON) + ivec3(x - b * BRICK);
            return paged_atlas_fetch(s);
        }
        if (e == PAGE_EMPTY) {
            return 0.0;
        }
        paged_missed = true;
        paged_request(index);
        if ((pg.mode.x & PAGED_EXACT) != 0u) {
            return 0.0;
        }
        t = t / 2u;
    }
    return 0.0;
}

// What a paged pass does first with its pixel: true when its ray is still to be (or being)
// marched; false when an earlier pass completed it (nothing to write).
bool paged_begin(uvec2 pix, out RayState s) {
    load_paging();
    paged_ray = pix.y * p.width + pix.x;
    s = ray_state[paged_ray];
    if ((pg.mode.x & PAGED_EXACT) == 0u) {
        s.status = RAY_FRESH;
    }
    return s.status != RAY_DONE;
}

// Keeps a stopped ray's state for the next pass, and notes the brick its sample started in.
void paged_suspend(uvec2 pix, uint k, vec4 acc, uint samples) {
    uint i = pix.y * p.width + pix.x;
    ray_state[i] = RayState(acc, k, samples, RAY_RUNNING, 0u);
    if (paged_sample_brick != 0xffffffffu) {
        paged_note((paged_sample_brick + 1u) | PAGED_RESIDENT);
    }
}

// Marks a ray complete (its pixel is written by the pass; the bricks it asked for, where it read
// coarser levels in their place without PAGED_EXACT, are written already).
void paged_complete(uvec2 pix) {
    uint i = pix.y * p.width + pix.x;
    if ((pg.mode.x & PAGED_EXACT) != 0u) {
        ray_state[i].status = RAY_DONE;
    }
}

