// The march every ray-marching pass shares (SPEC 3): the lattice samples of a ray's visible
// span in order, the bricks that add nothing skipped (next_run), each sample's density handed
// to the pass. Included after common.glsl by a pass that defines, before the include:
//
//   bool march_more()            checked before each run: false ends the march (MIP: no
//                                density can beat the running maximum any more)
//   float march_floor()          the density a brick must beat to be sampled (-1: any)
//   float march_transmittance()  what is left of the ray's light (adaptive steps spend their
//                                error budget by it)
//   bool march_visit(uint k, float t, vec3 u, float d, uint len)
//                                takes lattice sample k at distance t, point u, density d,
//                                standing for `len` lattice steps (1 but with ADAPTIVE); true
//                                ends the march there
//
// The pass keeps its own state in globals the hooks share (private to an invocation). A pass
// may define, before the include:
//
//   MARCH_DENSITY                the function that reads a sample's density (SPEC 2's
//                                trilinear density; density() where it does not)
//   MARCH_VISIBLE                with MARCH_CLEAR, a bool: where true, lanes read on through
//                                clear samples with density() and re-read the samples some
//                                lane composites, and those after it while some lane's add
//                                something, with MARCH_DENSITY (a dearer read that gives more:
//                                shaded DVR's densities with their gradients)
//   MARCH_CLEAR_MARGIN           with MARCH_VISIBLE, how far density() can be from
//                                MARCH_DENSITY: a sample is read on through only where its
//                                density() is that far under clear_below, so every sample the
//                                dearer read would composite is composited from it, however
//                                the runs fall (the image does not depend on skipping)
//
// PAGED builds its own march (below), without ADAPTIVE and the skipping flags: segments of
// samples in one brick (glsl/paging_march.glsl), the empty bricks and 16^3 cells skipped; a read or a visit
// that misses ends the march with k at its sample (a ray stops there and resumes, paging.glsl).

#ifndef MARCH_DENSITY
#define MARCH_DENSITY density
#endif
#ifndef MARCH_VISIBLE
#define MARCH_VISIBLE false
#endif
// Lattice steps between a run's samples: its stride under ADAPTIVE (next_run), else 1.
#ifdef ADAPTIVE
#define MARCH_STRIDE stride
#else
#define MARCH_STRIDE 1u
#endif
#ifndef MARCH_CLEAR_MARGIN
#define MARCH_CLEAR_MARGIN 0.0
#endif

#ifdef PAGED
#ifndef PAGED_SEG_DENSITY
#define PAGED_SEG_DENSITY paged_seg_density
#endif
#ifndef MARCH_VISIT_GENERAL
#define MARCH_VISIT_GENERAL march_visit
#endif

// The paged march: from sample k, the segment of its brick at its level, looked up once (the
// outer loop: paged_segment), its run of samples in the brick's cells that may add something
// read in the inner loop with the slot's offset alone; the samples of an empty brick or cell
// skipped (they add nothing: the image does not change); a sample no segment takes read alone
// the general way. When a visit or a read that misses ends the march, k is left at that
// sample; else at span.end. Returns the samples taken.
uint march(Ray ray, Span span, inout uint k) {
    uint samples = 0u;
    bool ended = false;
    // Bounded: every pass of either loop advances k or ends the march. The general read sits
    // outside the loop over segments: on a SIMD CPU driver a loop's body costs each pass
    // whatever its branches take, and a march with every brick resident never needs it.
    while (!ended && k < span.end) {
        bool general = false;
        while (!ended && k < span.end && march_more()) {
            float t = sample_t(ray, k);
            vec3 u = ray.eye_unit + t * ray.dir_unit;
            // The sample's level (its gradient taps read it too).
            paged_at(t);
            paged_new_sample();
            uint kind = paged_segment(ray, u, k, span.end);
            if (kind == PAGED_SEG_GENERAL) {
                general = true;
                break;
            }
            if (kind == PAGED_SEG_EMPTY) {
                k = paged_skip_to;
                continue;
            }
            // The run, from its first sample on, each sample read with its brick's slot offset
            // alone (paged_seg_pick; the cells between that add nothing are read too).
            k = paged_run_start;
            uint run_end = paged_run_end;
#if defined(MARCH_CLEAR)
            while (k < run_end) {
                float ts;
                vec3 us;
                float d;
                // DVR's lanes read on together through samples that add nothing (the vote).
                do {
                    ts = sample_t(ray, k);
                    us = ray.eye_unit + ts * ray.dir_unit;
                    paged_seg_pick(k);
                    d = PAGED_SEG_DENSITY(us);
                    samples++;
                    k++;
                } while (k < run_end && (scene_flags & FLAG_CLEAR) != 0u
                         && subgroup_all(d <= p.clear_below));
                if (march_visit(k - 1u, ts, us, d, 1u)) {
                    k--;
                    ended = true;
                    break;
                }
            }
#else
            for (; k < run_end; k++) {
                float ts = sample_t(ray, k);
                vec3 us = ray.eye_unit + ts * ray.dir_unit;
                paged_seg_pick(k);
                float d = PAGED_SEG_DENSITY(us);
                samples++;
                if (march_visit(k, ts, us, d, 1u)) {
                    ended = true;
                    break;
                }
            }
#endif
            // Past the brick's cells after the run, which add nothing.
            k = ended ? k : paged_skip_to;
        }
        if (!general) {
            break;
        }
        // Sample k the general way (its level and notes are set): a miss stops the ray at k
        // with PAGED_EXACT (nothing visited: the next pass reads the sample again).
        float t = sample_t(ray, k);
        vec3 u = ray.eye_unit + t * ray.dir_unit;
        float d = MARCH_DENSITY(u);
        if (paged_stop()) {
            break;
        }
        samples++;
        if (MARCH_VISIT_GENERAL(k, t, u, d, 1u)) {
            break;
        }
        k++;
    }
    return samples;
}
#else
// Marches `ray` over `span` from lattice index k; returns the samples taken. When a visit ends
// the march, k is left at that sample; else at span.end.
uint march(Ray ray, Span span, inout uint k) {
    if ((scene_flags & FLAG_SKIP_ENTRY) != 0u) {
        span = occupied_span(ray, span);
        k = max(k, span.first);
    }
    uint samples = 0u;
    // The error budget adaptive steps have spent so far (SPEC 3b).
    float spent = 0.0;
    bool ended = false;
#ifdef ADAPTIVE
    // A run is one brick, its stride chosen for it; per-region steps run on through the bricks
    // of the same stride (next_run), which saves the walk's setup per brick (lavapipe: Engine's
    // preset at integral_error 1/255, ...).
    uint run_bricks = (scene_flags & FLAG_REGIONS) != 0u ? RUN_BRICKS : 1u;
#elif defined(PASS_RUN_BRICKS)
    const uint run_bricks = PASS_RUN_BRICKS;
#else
    const uint run_bricks = RUN_BRICKS;
#endif
    // Bounded: every pass advances k (next_run's contract), and k stops at span.end.
    while (!ended && k < span.end && march_more()) {
        uint stride;
        uint run_end = next_run(ray, k, span, march_floor(), march_transmittance(), run_bricks,
                                spent, stride);
#if defined(MARCH_CLEAR)
        // S: the lattice steps between samples (the brick's stride under ADAPTIVE; the last
        // sample of a run stands for what is left of it).
        while (k < run_end) {
            float t;
            vec3 u;
            float d;
            do {
                t = sample_t(ray, k);
                u = ray.eye_unit + t * ray.dir_unit;
                d = MARCH_VISIBLE ? density(u) : MARCH_DENSITY(u);
                samples++;
                k += MARCH_STRIDE;
            } while (k < run_end && (scene_flags & FLAG_CLEAR) != 0u && subgroup_all(d <= p.clear_below
                                     - (MARCH_VISIBLE ? MARCH_CLEAR_MARGIN : 0.0)));
            if (MARCH_VISIBLE) {
                // From the sample the lanes stopped at (read again: not counted again), the
                // dearer read, for as long as some lane's sample adds something.
                k -= MARCH_STRIDE;
                bool again = true;
                do {
                    t = sample_t(ray, k);
                    u = ray.eye_unit + t * ray.dir_unit;
                    d = MARCH_DENSITY(u);
                    samples += again ? 0u : 1u;
                    again = false;
                    if (march_visit(k, t, u, d, min(MARCH_STRIDE, run_end - k))) {
                        ended = true;
                        break;
                    }
                    k += MARCH_STRIDE;
                } while (k < run_end && ((scene_flags & FLAG_CLEAR) == 0u
                                         || !subgroup_all(d <= p.clear_below)));
                if (ended) {
                    break;
                }
                continue;
            }
            uint last = k - MARCH_STRIDE;
            if (march_visit(last, t, u, d, min(MARCH_STRIDE, run_end - last))) {
                k = last;
                ended = true;
                break;
            }
        }
#else
#ifdef ADAPTIVE
        for (; k < run_end; k += stride) {
#else
        for (; k < run_end; k++) {
#endif
            float t = sample_t(ray, k);
            vec3 u = ray.eye_unit + t * ray.dir_unit;
            float d = MARCH_DENSITY(u);
            samples++;
            // The last sample of a run may stand for fewer steps than the stride.
            if (march_visit(k, t, u, d, min(stride, run_end - k))) {
                ended = true;
                break;
            }
        }
#endif
#ifdef ADAPTIVE
        // The next run starts where this one ends, not where the stride overshot it: the
        // last sample stood for the lattice steps up to run_end only.
        k = ended ? k : min(k, run_end);
#endif
    }
    return samples;
}
#endif
