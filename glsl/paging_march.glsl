// Paged volumes' segments (SPEC 8, `#define PAGED`): the march's reads in a brick with one
// page-table lookup (glsl/march.glsl's paged march). Included at the end of common.glsl, after
// paging.glsl and the lattice helpers; PAGED_TAPS (shaded DVR) adds the gradient taps.

// Segments: the march looks a brick up once where a ray enters it (paged_segment, in the
// march's outer loop), walks the brick's eight 16^3 cells along the ray (paged_walk: those that
// add nothing are skipped, as the unpaged march skips its 16^3 bricks), and reads the run of
// lattice samples that follows in the brick's cells that may add something, up to where the
// level ends, with the slot's offset and nothing else (the inner loop: on a SIMD CPU driver
// every instruction of a loop's body runs each iteration whatever its branches take, so neither
// the page tables nor a check stays in the per-sample loop). One lookup skips the bricks after
// it that add nothing (up to PAGED_SKIP_BRICKS), and one segment's run goes on through the
// resident bricks after its own (up to PAGED_SEG_BRICKS, paged_seg_extend), the inner loop
// choosing each sample's offset by its lattice index: lanes of a SIMD group pay a segment's
// setup together, so fewer, longer segments keep them together (Engine shaded on lavapipe:
// 0.27 M segment setups and 0.44 M shading passes per 512^2 frame before, 0.33 M after, against
// the unpaged march's 0.30 M).
//
// Samples are given to bricks and cells by the ray's distances to their faces, not by each
// sample's own texel coordinate, so a sample a rounding away from a face may fall on either
// side. Both sides are exact: a segment's faces lie half a texel below the bricks' (cell c of a
// level spans texel coordinates [16 c - 0.5, 16 c + 15.5)), so a sample given to a brick is at
// least half a texel (less a rounding) inside its slot's two-voxel apron, its eight taps are in
// the slot, and they are in its cell's one-voxel apron, over which the host judged the cell
// (src/render/paged_load.rs). A sample no segment can take (a missing brick, gradient taps out
// of reach) is read the general way (paged_trilinear), alone.
const uint PAGED_SEG_SLOT = 0u;     // a resident brick: a run of samples, then paged_skip_to
const uint PAGED_SEG_EMPTY = 1u;    // nothing to read: skip to paged_skip_to
const uint PAGED_SEG_GENERAL = 2u;  // read this sample the general way
// The segment's brick (at the current sample's level), the offset from the level's texel
// coordinate to the atlas's, and its run of lattice samples [paged_run_start, paged_run_end)
// (those after it up to paged_skip_to add nothing).
uvec3 paged_seg_brick = uvec3(0u);
vec3 paged_seg_offset = vec3(0.0);
uint paged_run_start = 0u;
uint paged_run_end = 0u;
// A segment's run goes on through the bricks after its own (paged_seg_extend, up to
// PAGED_SEG_BRICKS in all): from lattice index paged_seg_switch<i> on, its samples are read with
// the offset of its brick i, paged_seg_offset<i> (brick 0's is paged_seg_offset); a switch past
// the run's end (0xffffffff where there is no brick i) is not reached. The inner loop picks the
// current sample's offset (paged_seg_pick) into paged_sample_offset.
const uint PAGED_SEG_BRICKS = 4u;
uint paged_seg_switch1 = 0u;
uint paged_seg_switch2 = 0u;
uint paged_seg_switch3 = 0u;
vec3 paged_seg_offset1 = vec3(0.0);
vec3 paged_seg_offset2 = vec3(0.0);
vec3 paged_seg_offset3 = vec3(0.0);
vec3 paged_sample_offset = vec3(0.0);
// Past the brick (or where its level ends): the lattice index its samples end at.
uint paged_skip_to = 0u;

// Where the current sample's level ends along the ray: the distance from which SPEC 8's rule
// (paged_at) gives a coarser level, a little early (log2 in f32 rounds: a sample past it takes
// its level again in the outer loop), or +inf for a fixed or the coarsest level.
float paged_level_end() {
    uint last = pg.slots.w - 1u;
    if (pg.lod.w >= 0.0 || paged_level >= last) {
        return 3.0e38;
    }
    // floor(log2(t x / v0)) + bias >= L + 1 from t = v0 / x 2^ceil(L + 1 - bias) on.
    float next = ceil(float(paged_level + 1u) - pg.lod.z);
    return pg.lod.y / pg.lod.x * exp2(next) * (1.0 - 1.0 / 1024.0);
}

// The first lattice index at or past distance t, at most `end`.
uint paged_index_past(Ray ray, float t, uint end) {
    return min(lattice_index(ceil((t - ray.t_enter) / p.step - ray.jitter)), end);
}

// The segment's brick of texel coordinate x in a level with grid g (its faces half a texel
// below the bricks').
uvec3 paged_seg_brick_of(vec3 x, uvec3 g) {
    return min(uvec3((x + 0.5) * (1.0 / float(BRICK))), g - 1u);
}

// The value at u through the segment's slot (the inner loop's read): paged_trilinear's texel
// coordinate and filter, with the offset the segment looked up.
float paged_seg_read(vec3 x, vec3 offset) {
    return paged_atlas_read(x, offset);
}

// Sample k's offset (k in the segment's run): its brick's.
void paged_seg_pick(uint k) {
    paged_sample_offset = k < paged_seg_switch1 ? paged_seg_offset
        : k < paged_seg_switch2 ? paged_seg_offset1
        : k < paged_seg_switch3 ? paged_seg_offset2 : paged_seg_offset3;
}

float paged_seg_trilinear(vec3 u) {
    return paged_seg_read(paged_texel(paged_uvw(u), vec3(paged_dims.xyz)), paged_sample_offset);
}

float paged_seg_density(vec3 u) {
    return window(paged_seg_trilinear(u));
}

// The walk through brick paged_seg_brick's cells from sample k (texel coordinate x), whose
// bits `cells` say which may add something: the run of samples [paged_run_start,
// paged_run_end) from the first such cell on the ray's way to the last (the cells between are
// read: one segment a brick, or several with paged_seg_extend), and paged_skip_to past the brick's exit or at `end`, whichever
// comes first; false where no cell on the way may add anything. Sample k is in its own cell
// however its distance rounds; the other ends are found from the cells' faces (a 3D DDA of at
// most four cells).
bool paged_walk(Ray ray, vec3 x, uint k, uint end, uint cells) {
    vec3 n = vec3(paged_dims.xyz);
    uvec3 last = 2u * paged_grid.xyz - 1u;
    uvec3 c = min(uvec3((x + 0.5) * (1.0 / float(CELL))), last);
    bvec3 up = greaterThan(ray.dir_unit, vec3(0.0));
    uvec3 upi = uvec3(up);
    // Cell c's faces in U: texel coordinate 16 c - 0.5 is u = 32 c / n - 1. The outer cells
    // reach past the box, which the ray's span ends at.
    vec3 face = 2.0 * float(CELL) * vec3(c + upi) / n - 1.0;
    vec3 t_next = (face - ray.eye_unit) / ray.dir_unit;
    bvec3 open = bvec3(uvec3(equal(ray.dir_unit, vec3(0.0)))
                       | (upi & uvec3(equal(c, last)))
                       | ((1u - upi) & uvec3(equal(c, uvec3(0u)))));
    t_next = mix(t_next, vec3(3.0e38), open);
    // From one face to the next: 32 / n in U.
    vec3 dt = 2.0 * float(CELL) / (n * abs(ray.dir_unit));
    uvec3 local = c & 1u;
    // Samples before `seen` are given to the cells walked so far.
    uint seen = k;
    paged_run_start = k;
    paged_run_end = k;
    bool run = false;
    for (uint i = 0u; i < 4u; i++) {
        float cell_end = min(min(t_next.x, t_next.y), t_next.z);
        uint past = max(paged_index_past(ray, cell_end, end), k + 1u);
        // A cell the ray only grazes between two samples holds none of them.
        if (past > seen) {
            if (((cells >> (local.x + 2u * local.y + 4u * local.z)) & 1u) != 0u) {
                paged_run_start = run ? paged_run_start : seen;
                paged_run_end = past;
                run = true;
            }
            seen = past;
        }
        // Into the next cell through the face(s) the ray meets first; out of the brick where
        // that face is the brick's.
        bvec3 cross = equal(t_next, vec3(cell_end));
        uvec3 crossed = uvec3(cross);
        if (any(bvec3(crossed & uvec3(equal(local, upi))))) {
            break;
        }
        local ^= crossed;
        t_next += mix(vec3(0.0), dt, cross);
    }
    paged_skip_to = seen;
    return run;
}

#ifdef PAGED_TAPS
// Gradient taps (SPEC 4b's central differences at offset h = p.shade_h): a tap moves along one
// axis. Where h is under 1.5 texels of the level (less a margin), every tap of a sample given
// to the segment lies in its slot (the sample is half a texel inside the two-voxel apron).
// Further, up to a brick, a tap reads the slot of the brick it lies in (by the segment's faces),
// the segment's or a face neighbour's, whose slots the segment then looks up too: the offsets
// of their slots per axis above (below). A segment whose taps reach further, or a neighbour
// that is not resident, is read the general way.
const float PAGED_TAP_MARGIN = 0.125;
// Whether the segment's taps may leave its slot (then its run is one brick's).
bool paged_seg_far = false;
vec3 paged_up_x = vec3(0.0);
vec3 paged_up_y = vec3(0.0);
vec3 paged_up_z = vec3(0.0);
vec3 paged_down_x = vec3(0.0);
vec3 paged_down_y = vec3(0.0);
vec3 paged_down_z = vec3(0.0);

// Looks up the neighbours' slots the segment's taps may read (every offset the segment's own
// where they stay in its slot); false where one is not resident.
bool paged_tap_neighbours() {
    uvec3 b = paged_seg_brick;
    uvec3 g = paged_grid.xyz;
    vec3 reach = 0.5 * p.shade_h * vec3(paged_dims.xyz);
    vec3 o = paged_seg_offset;
    paged_up_x = o;
    paged_up_y = o;
    paged_up_z = o;
    paged_down_x = o;
    paged_down_y = o;
    paged_down_z = o;
    if (any(greaterThanEqual(reach, vec3(float(BRICK) - PAGED_TAP_MARGIN)))) {
        return false;
    }
    // A loop whose count is 0 where the taps stay in the slot: on a SIMD CPU driver it costs one
    // masked pass, where the six lookups written out would cost six.
    bool far = any(greaterThanEqual(reach, vec3(1.5 - PAGED_TAP_MARGIN)));
    paged_seg_far = far;
    bool ok = true;
    for (uint i = 0u; i < (far ? 6u : 0u); i++) {
        // i < 3: the neighbour above along axis i; else the one below along axis i - 3.
        uint a = i < 3u ? i : i - 3u;
        uvec3 axis = uvec3(equal(uvec3(a), uvec3(0u, 1u, 2u)));
        bool above = i < 3u;
        uint ba = b.x * axis.x + b.y * axis.y + b.z * axis.z;
        uint ga = g.x * axis.x + g.y * axis.y + g.z * axis.z;
        // At the level's edge the taps clamp into the brick: no neighbour is read.
        bool exists = above ? ba + 1u < ga : ba > 0u;
        uvec3 nb = above ? b + axis : b - axis;
        uint e = exists ? page_table[paged_index(paged_dims.w, g, nb)] : 0u;
        vec3 offset = o;
        if (exists && e >= PAGE_FIRST_SLOT) {
            slot_used[paged_slot(e)] = pg.mode.y;
            offset = paged_slot_origin(paged_slot(e)) + float(APRON) - vec3(nb * BRICK);
        }
        ok = ok && (!exists || e >= PAGE_FIRST_SLOT);
        paged_up_x = i == 0u ? offset : paged_up_x;
        paged_up_y = i == 1u ? offset : paged_up_y;
        paged_up_z = i == 2u ? offset : paged_up_z;
        paged_down_x = i == 3u ? offset : paged_down_x;
        paged_down_y = i == 4u ? offset : paged_down_y;
        paged_down_z = i == 5u ? offset : paged_down_z;
    }
    return ok;
}

// The taps' texel coordinates at u, per axis: component a of tp (tm) is the tap u + h e_a's
// (u - h e_a's); its other components are the sample's.
void paged_tap_texels(vec3 u, float h, out vec3 tp, out vec3 tm) {
    vec3 n = vec3(paged_dims.xyz);
    tp = paged_texel(paged_uvw(u + vec3(h)), n);
    tm = paged_texel(paged_uvw(u - vec3(h)), n);
}

// gradient_unit at u (h = p.shade_h) through the segment's slots: the same taps and filter.
vec3 paged_seg_gradient(vec3 u, float h) {
    vec3 x = paged_texel(paged_uvw(u), vec3(paged_dims.xyz));
    vec3 tp;
    vec3 tm;
    paged_tap_texels(u, h, tp, tm);
    // Near taps lie in the sample's slot (of either brick of the run); far ones (a run of one
    // brick) in the slot of the brick each lies in.
    bvec3 up = bvec3(false);
    bvec3 down = bvec3(false);
    if (paged_seg_far) {
        uvec3 g = paged_grid.xyz;
        up = notEqual(paged_seg_brick_of(tp, g), paged_seg_brick);
        down = notEqual(paged_seg_brick_of(tm, g), paged_seg_brick);
    }
    vec3 o = paged_sample_offset;
    float px = paged_seg_read(vec3(tp.x, x.y, x.z), up.x ? paged_up_x : o);
    float mx = paged_seg_read(vec3(tm.x, x.y, x.z), down.x ? paged_down_x : o);
    float py = paged_seg_read(vec3(x.x, tp.y, x.z), up.y ? paged_up_y : o);
    float my = paged_seg_read(vec3(x.x, tm.y, x.z), down.y ? paged_down_y : o);
    float pz = paged_seg_read(vec3(x.x, x.y, tp.z), up.z ? paged_up_z : o);
    float mz = paged_seg_read(vec3(x.x, x.y, tm.z), down.z ? paged_down_z : o);
    return vec3(window(px) - window(mx), window(py) - window(my), window(pz) - window(mz))
        / (2.0 * h);
}
#endif

// Samples a segment's run may read past its bricks' last cells that may add something (they add
// nothing) rather than end there.
const uint PAGED_SEG_GAP = 8u;

// Runs the segment's run on through the resident bricks after its own while the samples that
// add nothing between its runs stay within PAGED_SEG_GAP: every sample keeps the brick and
// offset a segment of its own would give it (the next brick's samples start at the first past
// this one's exit, where its own segment would start), and those read between the runs lie in
// cells that add nothing (a brick with no such cell on the ray's way is read through whole).
// The march sets up one segment for several bricks: on a SIMD CPU driver, fewer setups and
// longer runs that the lanes share. The segment ends after the last run; its bricks' cells
// after that are skipped.
void paged_seg_extend(Ray ray, uint level_end) {
    uvec3 g = paged_grid.xyz;
    uint run_start = paged_run_start;
    uint run_end = paged_run_end;
    for (uint i = 1u; i < PAGED_SEG_BRICKS; i++) {
        uint k = paged_skip_to;
        if (k >= level_end || k - run_end > PAGED_SEG_GAP) {
            break;
        }
        vec3 x = paged_texel(paged_uvw(ray.eye_unit + sample_t(ray, k) * ray.dir_unit),
                             vec3(paged_dims.xyz));
        uvec3 b = paged_seg_brick_of(x, g);
        uint e = paged_entry(paged_index(paged_dims.w, g, b));
        if (e < PAGE_FIRST_SLOT || (e & PAGE_SKIP) != 0u) {
            break;
        }
        bool run = paged_walk(ray, x, k, level_end, (e >> PAGE_CELL_SHIFT) & 0xffu);
        if (run && paged_run_start - run_end > PAGED_SEG_GAP) {
            // The next segment starts there (its lookup is cached).
            paged_skip_to = k;
            break;
        }
        run_end = run ? paged_run_end : run_end;
        vec3 offset = paged_cached_origin + float(APRON) - vec3(b * BRICK);
        paged_seg_switch1 = i == 1u ? k : paged_seg_switch1;
        paged_seg_switch2 = i == 2u ? k : paged_seg_switch2;
        paged_seg_switch3 = i == 3u ? k : paged_seg_switch3;
        paged_seg_offset1 = i == 1u ? offset : paged_seg_offset1;
        paged_seg_offset2 = i == 2u ? offset : paged_seg_offset2;
        paged_seg_offset3 = i == 3u ? offset : paged_seg_offset3;
    }
    paged_run_start = run_start;
    paged_run_end = run_end;
}

// Bricks a segment's lookup skips at most before it gives up (PAGED_SEG_EMPTY): those the ray
// crosses that add nothing are skipped in one loop, without a pass of the march's for each.
const uint PAGED_SKIP_BRICKS = 8u;

// The segment of sample k < end (point u) at its level (paged_at), or of the first sample past
// the bricks after it that add nothing (k is moved there; within its level and
// PAGED_SKIP_BRICKS bricks): PAGED_SEG_SLOT with the segment and its run set (paged_walk),
// PAGED_SEG_EMPTY with paged_skip_to past what adds nothing (empty bricks, resident ones
// skipped, or their cells on the ray's way to a brick's exit or its level's end), or
// PAGED_SEG_GENERAL (sample k read the general way).
uint paged_segment(Ray ray, vec3 u, inout uint k, uint end) {
    vec3 x = paged_texel(paged_uvw(u), vec3(paged_dims.xyz));
    uvec3 g = paged_grid.xyz;
    // Samples before the level's end (sample k is at its level by paged_at).
    uint level_end = max(paged_index_past(ray, paged_level_end(), end), k + 1u);
    uvec3 b = uvec3(0u);
    uint e = PAGE_EMPTY;
    for (uint i = 0u; i < PAGED_SKIP_BRICKS; i++) {
        b = paged_seg_brick_of(x, g);
        e = paged_entry(paged_index(paged_dims.w, g, b));
        bool resident = e >= PAGE_FIRST_SLOT;
        uint cells = resident && (e & PAGE_SKIP) == 0u ? (e >> PAGE_CELL_SHIFT) & 0xffu : 0u;
        bool run = paged_walk(ray, x, k, level_end, cells);
        if (!resident && e != PAGE_EMPTY) {
            return PAGED_SEG_GENERAL;
        }
        if (run) {
            break;
        }
        if (i + 1u >= PAGED_SKIP_BRICKS || paged_skip_to >= level_end) {
            return PAGED_SEG_EMPTY;
        }
        // The next brick's first sample, as a pass of the march would take it.
        k = paged_skip_to;
        paged_new_sample();
        x = paged_texel(paged_uvw(ray.eye_unit + sample_t(ray, k) * ray.dir_unit),
                        vec3(paged_dims.xyz));
    }
    paged_seg_brick = b;
    paged_seg_offset = paged_cached_origin + float(APRON) - vec3(b * BRICK);
    paged_seg_switch1 = 0xffffffffu;
    paged_seg_switch2 = 0xffffffffu;
    paged_seg_switch3 = 0xffffffffu;
#ifdef PAGED_TAPS
    if ((scene_flags & FLAG_EXACT_GRADIENT) != 0u || !paged_tap_neighbours()) {
        return PAGED_SEG_GENERAL;
    }
    if (!paged_seg_far) {
        paged_seg_extend(ray, level_end);
    }
#else
    paged_seg_extend(ray, level_end);
#endif
    return PAGED_SEG_SLOT;
}
