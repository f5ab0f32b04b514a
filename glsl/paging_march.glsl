// Paged volumes' segments (SPEC 8, `#define PAGED`): the march's reads in a brick with one
// page-table lookup (glsl/march.glsl's paged march). Included at the end of common.glsl, after
// paging.glsl and the lattice helpers; PAGED_TAPS (shaded DVR) adds the gradient taps.

// Segments: the march looks a brick up once where a ray enters it (paged_segment, in the
// march's outer loop) and reads the lattice samples that follow in the same brick at the same
// level with its slot's offset and nothing else (paged_seg_*, the inner loop): on a SIMD CPU
// driver every instruction of a loop's body runs each iteration whatever its branches take, so
// the page tables stay out of the per-sample loop. Each sample is checked exactly (its brick
// recomputed from its own texel coordinate as a read computes it, its distance against where
// its level ends): a sample that fails starts the next segment. A sample no segment can take
// (a missing brick, a tap out of reach) is read the general way (paged_trilinear), alone.
const uint PAGED_SEG_SLOT = 0u;     // a resident brick: a segment from the sample on
const uint PAGED_SEG_EMPTY = 1u;    // an empty brick: skip to paged_skip_to
const uint PAGED_SEG_GENERAL = 2u;  // read this sample the general way
// The segment's brick (at the current sample's level), the offset from the level's texel
// coordinate to the atlas's, and the distance its level holds to (exclusive).
uvec3 paged_seg_brick = uvec3(0u);
vec3 paged_seg_offset = vec3(0.0);
float paged_seg_t_end = 0.0;
// Past an empty brick: the lattice index its samples end at.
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

// The value at u through the segment's slot (the inner loop's read): paged_trilinear's texel
// coordinate and filter, with the offset the segment looked up.
float paged_seg_read(vec3 x, vec3 offset) {
    vec3 s = x + offset;
    return textureLod(sampler3D(volume_tex, linear_clamp), (s + 0.5) / pg.atlas_size.xyz, 0.0).r;
}

float paged_seg_trilinear(vec3 u) {
    return paged_seg_read(paged_texel(paged_uvw(u), vec3(paged_dims.xyz)), paged_seg_offset);
}

float paged_seg_density(vec3 u) {
    return window(paged_seg_trilinear(u));
}

#ifdef PAGED_TAPS
// Gradient taps (SPEC 4b's central differences at offset h = p.shade_h): a tap moves along one
// axis, into the segment's brick or a face neighbour's, whose slots the segment looks up too:
// per axis 1 where the neighbour above (below) is resident, and the offsets of their slots. A
// tap reads the slot of the brick it lies in, as paged_trilinear reads it. (Reading a tap in
// the apron through the segment's own slot instead, and looking up only the neighbours above,
// was slower on Engine: at its h of 1.28 texels the taps below leave the apron, and those
// samples are read the general way.) A sample with a tap past a neighbour is read the general
// way.
uvec3 paged_up_ok = uvec3(0u);
uvec3 paged_down_ok = uvec3(0u);
vec3 paged_up_x = vec3(0.0);
vec3 paged_up_y = vec3(0.0);
vec3 paged_up_z = vec3(0.0);
vec3 paged_down_x = vec3(0.0);
vec3 paged_down_y = vec3(0.0);
vec3 paged_down_z = vec3(0.0);

// 1 and the offset of brick nb's slot where `exists` and it is resident (stamped as read);
// else 0.
uint paged_neighbour(bool exists, uvec3 nb, out vec3 offset) {
    offset = vec3(0.0);
    if (!exists) {
        return 0u;
    }
    uint e = page_table[paged_index(paged_dims.w, paged_grid.xyz, nb)];
    if (e < PAGE_FIRST_SLOT) {
        return 0u;
    }
    slot_used[paged_slot(e)] = pg.mode.y;
    offset = paged_slot_origin(paged_slot(e)) + 1.0 - vec3(nb * BRICK);
    return 1u;
}

// The taps' texel coordinates at u, per axis: component a of tp (tm) is the tap u + h e_a's
// (u - h e_a's); its other components are the sample's.
void paged_tap_texels(vec3 u, float h, out vec3 tp, out vec3 tm) {
    vec3 n = vec3(paged_dims.xyz);
    tp = paged_texel(paged_uvw(u + vec3(h)), n);
    tm = paged_texel(paged_uvw(u - vec3(h)), n);
}

// Whether every tap of the sample at u lies in the segment's brick or a resident neighbour.
// A tap's brick is never below the sample's above, nor above it below (h > 0), so the unsigned
// differences are 0 or 1 where it holds.
bool paged_taps_covered(vec3 u) {
    vec3 tp;
    vec3 tm;
    paged_tap_texels(u, p.shade_h, tp, tm);
    uvec3 g = paged_grid.xyz;
    uvec3 b = paged_seg_brick;
    return all(lessThanEqual(paged_brick_of(tp, g) - b, paged_up_ok))
        && all(lessThanEqual(b - paged_brick_of(tm, g), paged_down_ok));
}

// gradient_unit at u (h = p.shade_h) through the segment's slots: the same taps and filter.
vec3 paged_seg_gradient(vec3 u, float h) {
    vec3 x = paged_texel(paged_uvw(u), vec3(paged_dims.xyz));
    vec3 tp;
    vec3 tm;
    paged_tap_texels(u, h, tp, tm);
    uvec3 g = paged_grid.xyz;
    bvec3 up = notEqual(paged_brick_of(tp, g), paged_seg_brick);
    bvec3 down = notEqual(paged_brick_of(tm, g), paged_seg_brick);
    vec3 o = paged_seg_offset;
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

// Whether the sample at u (distance t) lies in the segment's brick at its level.
bool paged_in_brick(vec3 u, float t) {
    vec3 x = paged_texel(paged_uvw(u), vec3(paged_dims.xyz));
    return all(equal(paged_brick_of(x, paged_grid.xyz), paged_seg_brick))
        && t < paged_seg_t_end;
}

// Whether the sample at u (distance t) belongs to the current segment: in its brick, and its
// taps in reach.
bool paged_in_segment(vec3 u, float t) {
#ifdef PAGED_TAPS
    return paged_in_brick(u, t) && paged_taps_covered(u);
#else
    return paged_in_brick(u, t);
#endif
}

// Past the empty (or skipped) segment's brick from sample k (in it): the lattice index where its samples
// end, found from the brick's faces and checked on the last one skipped (k + 1 where that
// fails twice: only the sample known in it is skipped).
uint paged_brick_exit(Ray ray, uint k, uint end) {
    vec3 n = vec3(paged_dims.xyz);
    uvec3 b = paged_seg_brick;
    uvec3 last = paged_grid.xyz - 1u;
    bvec3 up = greaterThan(ray.dir_unit, vec3(0.0));
    // Brick b holds texel coordinates [32 b, 32 b + 32) (the outer ones reach past the box,
    // which the ray's span ends at): in U, u = 2 (x + 0.5) / n - 1.
    vec3 face_x = vec3(b * BRICK) + mix(vec3(0.0), vec3(float(BRICK)), up);
    vec3 face = 2.0 * (face_x + 0.5) / n - 1.0;
    vec3 t_face = (face - ray.eye_unit) / ray.dir_unit;
    bvec3 open = bvec3(uvec3(equal(ray.dir_unit, vec3(0.0)))
                       | (uvec3(up) & uvec3(equal(b, last)))
                       | (uvec3(not(up)) & uvec3(equal(b, uvec3(0u)))));
    t_face = mix(t_face, vec3(3.0e38), open);
    float t_exit = min(min(t_face.x, t_face.y), t_face.z);
    uint past = min(lattice_index(ceil((t_exit - ray.t_enter) / p.step - ray.jitter)), end);
    for (uint i = 0u; i < 2u && past > k + 1u; i++) {
        float t = sample_t(ray, past - 1u);
        if (paged_in_brick(ray.eye_unit + t * ray.dir_unit, t)) {
            return past;
        }
        past--;
    }
    return k + 1u;
}

// The segment of the sample at u (distance t, lattice index k < end) at its level (paged_at):
// PAGED_SEG_SLOT with the segment set (the sample and its taps in it), PAGED_SEG_EMPTY with
// paged_skip_to past its brick (empty, or resident and skipped), or PAGED_SEG_GENERAL.
uint paged_segment(Ray ray, float t, vec3 u, uint k, uint end) {
    vec3 x = paged_texel(paged_uvw(u), vec3(paged_dims.xyz));
    uvec3 g = paged_grid.xyz;
    uvec3 b = paged_brick_of(x, g);
    uint e = paged_entry(paged_index(paged_dims.w, g, b));
    paged_seg_brick = b;
    paged_seg_t_end = paged_level_end();
    if (e == PAGE_EMPTY || (e & PAGE_SKIP) != 0u) {
        paged_skip_to = paged_brick_exit(ray, k, end);
        return PAGED_SEG_EMPTY;
    }
    if (e < PAGE_FIRST_SLOT) {
        return PAGED_SEG_GENERAL;
    }
    paged_seg_offset = paged_cached_origin + 1.0 - vec3(b * BRICK);
#ifdef PAGED_TAPS
    if ((scene_flags & FLAG_EXACT_GRADIENT) != 0u) {
        return PAGED_SEG_GENERAL;
    }
    paged_up_ok = uvec3(paged_neighbour(b.x < g.x - 1u, b + uvec3(1u, 0u, 0u), paged_up_x),
                        paged_neighbour(b.y < g.y - 1u, b + uvec3(0u, 1u, 0u), paged_up_y),
                        paged_neighbour(b.z < g.z - 1u, b + uvec3(0u, 0u, 1u), paged_up_z));
    paged_down_ok = uvec3(paged_neighbour(b.x > 0u, b - uvec3(1u, 0u, 0u), paged_down_x),
                          paged_neighbour(b.y > 0u, b - uvec3(0u, 1u, 0u), paged_down_y),
                          paged_neighbour(b.z > 0u, b - uvec3(0u, 0u, 1u), paged_down_z));
    if (!paged_taps_covered(u)) {
        return PAGED_SEG_GENERAL;
    }
#endif
    return PAGED_SEG_SLOT;
}
