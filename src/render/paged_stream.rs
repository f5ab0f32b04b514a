//! Streaming a paged volume without blocking a frame (the viewer's path, SPEC §8). A
//! [`Streamer`] reads bricks on worker threads from the [`BrickSource`]; a frame
//! ([`Renderer::render_stream`]) never waits on a read:
//! 1. it copies into the pool at most [`StreamOptions::upload_per_frame`] of the bricks the
//!    workers have finished (the rest wait for the next frame);
//! 2. it runs one streaming pass ([`PagedMode::Streaming`], loading nothing itself), where a
//!    missing brick is read from the finest coarser resident level; the coarsest is pinned when
//!    the volume is uploaded, so there are no holes;
//! 3. after that pass's fence it reads the bricks the rays asked for, and hands them to the
//!    workers as the new queue (coarse levels first; what an older frame asked and no one
//!    started is dropped).
//!
//! The readers run at a lower priority than the frame (nice 10 on Linux). Reads and the bricks
//! waiting for upload stay within [`StreamOptions::host_bytes`]. A read
//! running past [`StreamOptions::stall_after`] counts as stalled, one that failed is retried
//! after [`StreamOptions::retry_after`]: their samples keep reading coarser levels meanwhile.
//!
//! When the frame's working set (the bricks it read and asked for) is larger than the pool,
//! the streamer coarsens the view by one level ([`StreamStats::coarsen`], added to `"auto"`'s
//! bias or to a fixed level) instead of evicting what the frame needs; it refines again once
//! the image is complete and the set one level finer would fit, except to a level this view
//! was already too large at (so a still view never loops).

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use super::paged_load::read_brick;
use super::pool::PageLayout;
use super::{OutputFormat, PagedMode, Rendered, Renderer};
use crate::error::{Error, Result};
use crate::policy::integral::Probe;
use crate::policy::lod::Lod;
use crate::scene::{LodSetting, Scene};
use crate::volume::Voxels;
use crate::volume::bricks::BrickSource;

/// How a [`Streamer`] reads and uploads.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamOptions {
    /// Bricks copied into the pool per frame at most.
    pub upload_per_frame: usize,
    /// Host bytes the bricks being read and waiting for upload may take.
    pub host_bytes: u64,
    /// Reader threads.
    pub workers: usize,
    /// A read running longer than this counts as stalled.
    pub stall_after: Duration,
    /// A brick whose read failed is asked for again after this long.
    pub retry_after: Duration,
}

impl Default for StreamOptions {
    fn default() -> Self {
        StreamOptions {
            upload_per_frame: 256,
            host_bytes: 128 << 20,
            workers: std::thread::available_parallelism().map_or(2, |n| n.get().clamp(2, 8)),
            stall_after: Duration::from_secs(2),
            retry_after: Duration::from_secs(5),
        }
    }
}

impl StreamOptions {
    /// The default options with the bricks' host bytes derived from a host budget of
    /// `host_budget` for `source`. What the bricks need is bounded by what frames can use: the
    /// workers' reads in flight plus two frames' uploads ([`StreamOptions::upload_per_frame`]:
    /// the batch being uploaded and the next, which the workers read meanwhile); a brick that
    /// the next frame does not ask for is dropped, so more would only hold memory. While the
    /// view streams, nothing else in the budget is held at the same time: the level build and a
    /// file's min/max scan finish when the pyramid opens, and the pinned coarsest level's read
    /// when the pool is made; the source's chunk cache ([`BrickSource::cache_bytes`]) is held
    /// throughout. A budget under that share gives the bricks what it leaves beside the
    /// coarsest level and the chunk cache, one brick at least.
    pub fn for_host_budget(host_budget: u64, source: &dyn BrickSource) -> StreamOptions {
        let options = StreamOptions::default();
        let brick = super::paged::slot_bytes(source.precision());
        let useful = (options.workers as u64 + 2 * options.upload_per_frame as u64) * brick;
        let coarsest = source.levels().last().map_or(0, |d| {
            d.iter().map(|&n| u64::from(n)).product::<u64>() * source.precision().bytes() as u64
        });
        StreamOptions {
            host_bytes: useful
                .min(
                    host_budget
                        .saturating_sub(coarsest)
                        .saturating_sub(source.cache_bytes()),
                )
                .max(brick),
            ..options
        }
    }
}

/// What the last streamed frame saw, for the viewer's overlay.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamStats {
    /// Slots in the pool, those holding a brick, and those pinned (the coarsest level).
    pub slots: u32,
    /// Slots holding a brick.
    pub resident: usize,
    /// Slots pinned.
    pub pinned: usize,
    /// Distinct bricks the frame asked for (0: it read every brick at the levels it wanted).
    pub requested: usize,
    /// Bricks queued for the readers, being read, and read but not uploaded yet.
    pub queued: usize,
    /// Bricks being read now.
    pub in_flight: usize,
    /// Of those, reads running longer than [`StreamOptions::stall_after`].
    pub stalled: usize,
    /// Bricks whose read failed, waiting to be asked for again (the last error in `error`).
    pub failed: usize,
    /// The last read error.
    pub error: Option<String>,
    /// Bricks uploaded over the last second.
    pub loaded_per_second: f64,
    /// Bricks uploaded since the volume was.
    pub loaded_total: u64,
    /// The levels the frame read (bit l: level l).
    pub levels_read: u32,
    /// The levels of the bricks it asked for.
    pub levels_asked: u32,
    /// Levels the view is coarsened by because its working set is larger than the pool.
    pub coarsen: u32,
    /// The frame's working set: the bricks it read and those it asked for.
    pub working_set: usize,
    /// The pool and its tables on the device (the largest so far), and the budget.
    pub gpu_bytes: u64,
    /// Host bytes of bricks being read or waiting for upload now, the most so far, the budget.
    pub host_bytes: u64,
    /// The most host bytes of bricks so far.
    pub host_peak: u64,
    /// The budget for them.
    pub host_budget: u64,
    /// What the frame drew other than the scene asks ([`super::paged_form`]).
    pub drawn_as: Vec<&'static str>,
}

/// A streamed frame.
#[derive(Clone, Debug)]
pub struct StreamFrame {
    /// The image (at the coarsened level choice, if coarsened).
    pub rendered: Rendered,
    /// The counts after it.
    pub stats: StreamStats,
    /// The frame read every brick at the levels it wanted and nothing is left to upload.
    pub complete: bool,
    /// Draw again now without waiting for a read: bricks are ready beyond this frame's upload
    /// budget, or the view was coarsened or refined.
    pub again: bool,
}

/// A brick read by a worker: its index, voxels and range, or why the read failed.
type Read = (u32, Result<(Voxels, [f32; 2])>);

/// What the workers and the frame share.
#[derive(Default)]
struct Work {
    /// Bricks to read, in order.
    queue: VecDeque<u32>,
    /// Bricks being read, since when.
    in_flight: HashMap<u32, Instant>,
    /// Reads finished and not taken yet.
    done: Vec<Read>,
    /// Bytes of bricks in flight and done.
    bytes: u64,
    peak: u64,
    closed: bool,
}

struct Shared {
    work: Mutex<Work>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Work> {
        // A worker that panicked left the queue consistent (it holds the lock only to edit it).
        self.work.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Reads a paged volume's bricks on worker threads for [`Renderer::render_stream`], and keeps
/// the view's coarsening. One per paged volume; dropping it stops the workers (a read under way
/// finishes first, on its own thread).
pub struct Streamer {
    shared: Arc<Shared>,
    options: StreamOptions,
    brick_bytes: u64,
    /// Bricks in flight and done at most (the host budget).
    capacity: usize,
    levels: u32,
    pages: Arc<PageLayout>,
    /// Bricks read and not uploaded yet (taken from the workers).
    ready: Vec<(u32, Voxels, [f32; 2])>,
    /// Bricks whose read failed, and when they may be asked for again.
    failed: HashMap<u32, Instant>,
    error: Option<String>,
    coarsen: u32,
    /// The view (scene) the coarsening was decided for, and the finest coarsening it was too
    /// large at.
    view: Option<Scene>,
    too_large_at: Option<u32>,
    uploads: VecDeque<Instant>,
    loaded_total: u64,
    /// What the last frame asked for: the bricks worth uploading.
    asked: HashSet<u32>,
}

impl Streamer {
    /// A streamer of `source` (the volume [`Renderer::upload_paged`] holds) with `options`;
    /// `wake` is called from a worker after each read.
    ///
    /// # Errors
    /// [`Error::Volume`] when the source cannot be paged (too many levels).
    pub fn new(
        source: Arc<dyn BrickSource>,
        options: StreamOptions,
        wake: Arc<dyn Fn() + Send + Sync>,
    ) -> Result<Streamer> {
        let pages = Arc::new(
            PageLayout::new(source.levels())
                .ok_or_else(|| Error::volume(source.name(), "too many levels to page"))?,
        );
        let brick_bytes = super::paged::slot_bytes(source.precision());
        let workers = options.workers.max(1);
        let capacity = ((options.host_bytes / brick_bytes) as usize).max(1);
        let shared = Arc::new(Shared {
            work: Mutex::new(Work::default()),
            changed: Condvar::new(),
        });
        for _ in 0..workers {
            let (shared, source, pages, wake) =
                (shared.clone(), source.clone(), pages.clone(), wake.clone());
            // Detached: a read that hangs (a stalled server) must not hang the viewer's exit.
            std::thread::spawn(move || {
                worker(
                    &shared,
                    source.as_ref(),
                    &pages,
                    capacity,
                    brick_bytes,
                    &*wake,
                )
            });
        }
        Ok(Streamer {
            shared,
            levels: source.levels().len() as u32,
            options,
            brick_bytes,
            capacity,
            pages,
            ready: Vec::new(),
            failed: HashMap::new(),
            error: None,
            coarsen: 0,
            view: None,
            too_large_at: None,
            uploads: VecDeque::new(),
            loaded_total: 0,
            asked: HashSet::new(),
        })
    }

    /// Whether reads are queued, under way or waiting for upload: the viewer draws again when
    /// one finishes (the `wake` callback).
    pub fn busy(&self) -> bool {
        let w = self.shared.lock();
        !w.queue.is_empty()
            || !w.in_flight.is_empty()
            || !w.done.is_empty()
            || !self.ready.is_empty()
    }

    /// When the counts change without a read finishing: a read becomes stalled, or a failed
    /// brick may be asked for again.
    pub fn next_change(&self) -> Option<Instant> {
        let w = self.shared.lock();
        let stalls = w
            .in_flight
            .values()
            .map(|&t| t + self.options.stall_after)
            .filter(|&t| t > Instant::now());
        stalls.chain(self.failed.values().copied()).min()
    }

    /// `scene` coarsened by [`StreamStats::coarsen`] levels: added to `"auto"`'s bias, or to a
    /// fixed level (up to the coarsest).
    pub fn coarsened(&self, scene: &Scene) -> Scene {
        let mut s = scene.clone();
        let c = self.coarsen;
        match scene.render.lod_policy() {
            Lod::Auto { bias } => s.render.lod_bias = bias.saturating_add(c as i32).min(64),
            Lod::Fixed(l) => {
                s.render.lod = LodSetting::Level(l.saturating_add(c).min(self.levels - 1))
            }
        }
        s
    }

    /// Takes finished reads from the workers: failures are noted (asked for again later).
    fn take_done(&mut self) {
        let done = std::mem::take(&mut self.shared.lock().done);
        let now = Instant::now();
        for (index, read) in done {
            match read {
                Ok((voxels, range)) => self.ready.push((index, voxels, range)),
                Err(e) => {
                    self.release(1);
                    self.failed.insert(index, now + self.options.retry_after);
                    self.error = Some(e.to_string());
                }
            }
        }
        self.failed.retain(|_, at| *at > now);
    }

    /// Frees the host budget of `n` bricks (uploaded or failed).
    fn release(&mut self, n: usize) {
        let mut w = self.shared.lock();
        w.bytes = w.bytes.saturating_sub(n as u64 * self.brick_bytes);
        drop(w);
        self.shared.changed.notify_all();
    }

    /// The next frame's queue: the bricks `asked`, coarse levels first, less those being read,
    /// read already or failed lately.
    fn queue(&mut self, asked: &[u32]) {
        let ready: HashSet<u32> = self.ready.iter().map(|r| r.0).collect();
        let mut w = self.shared.lock();
        let mut queue: Vec<u32> = asked
            .iter()
            .copied()
            .filter(|b| {
                !w.in_flight.contains_key(b)
                    && !ready.contains(b)
                    && !w.done.iter().any(|d| d.0 == *b)
                    && !self.failed.contains_key(b)
            })
            .collect();
        let level = |b: &u32| self.pages.brick(*b).map_or(0, |(l, _)| l);
        queue.sort_by_key(|b| (std::cmp::Reverse(level(b)), *b));
        w.queue = queue.into();
        drop(w);
        self.shared.changed.notify_all();
    }

    /// Decides the coarsening after a frame of `view` that read `read` slots (of `slots`,
    /// `pinned` of them pinned) and asked for `asked` bricks; returns whether it changed.
    fn adapt(
        &mut self,
        view: &Scene,
        read: usize,
        asked: usize,
        slots: u32,
        pinned: usize,
    ) -> bool {
        if self.view.as_ref() != Some(view) {
            self.view = Some(view.clone());
            self.too_large_at = None;
        }
        // A pool that holds every brick (`pool_slots` gives no more) never runs out.
        if slots >= self.pages.entries {
            let changed = self.coarsen != 0;
            self.coarsen = 0;
            self.too_large_at = None;
            return changed;
        }
        let need = read + asked;
        // The pinned slots can hold none of the set's finer bricks.
        let room = (slots as usize).saturating_sub(pinned);
        let coarsest = self.levels.saturating_sub(1);
        if need > room && self.coarsen < coarsest {
            self.too_large_at = Some(
                self.too_large_at
                    .map_or(self.coarsen, |c| c.max(self.coarsen)),
            );
            self.coarsen += 1;
            return true;
        }
        // One level finer takes up to about four times the bricks a view reads.
        let finer = self.coarsen.checked_sub(1);
        if let Some(finer) = finer
            && asked == 0
            && 4 * need <= room
            && self.too_large_at.is_none_or(|c| finer > c)
        {
            self.coarsen = finer;
            return true;
        }
        false
    }

    fn stats(&self) -> StreamStats {
        let w = self.shared.lock();
        let now = Instant::now();
        StreamStats {
            queued: w.queue.len() + w.in_flight.len() + w.done.len() + self.ready.len(),
            in_flight: w.in_flight.len(),
            stalled: w
                .in_flight
                .values()
                .filter(|&&t| now.duration_since(t) >= self.options.stall_after)
                .count(),
            failed: self.failed.len(),
            error: self.error.clone(),
            loaded_per_second: self.uploads.len() as f64,
            loaded_total: self.loaded_total,
            coarsen: self.coarsen,
            host_bytes: w.bytes,
            host_peak: w.peak,
            host_budget: self.capacity as u64 * self.brick_bytes,
            ..StreamStats::default()
        }
    }
}

impl Drop for Streamer {
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.changed.notify_all();
    }
}

/// A reader thread: takes the queue's first brick while the host budget has room, reads it,
/// hands it back and calls `wake`, until the streamer is dropped.
fn worker(
    shared: &Shared,
    source: &dyn BrickSource,
    pages: &PageLayout,
    capacity: usize,
    brick_bytes: u64,
    wake: &(dyn Fn() + Send + Sync),
) {
    lower_priority();
    loop {
        let index = {
            let mut w = shared.lock();
            loop {
                if w.closed {
                    return;
                }
                let held = (w.bytes / brick_bytes) as usize;
                if held < capacity
                    && let Some(b) = w.queue.pop_front()
                {
                    w.in_flight.insert(b, Instant::now());
                    w.bytes += brick_bytes;
                    w.peak = w.peak.max(w.bytes);
                    break b;
                }
                w = shared.changed.wait(w).unwrap_or_else(|e| e.into_inner());
            }
        };
        let read = read_brick(source, pages, index).map(|(_, voxels, range)| (voxels, range));
        let mut w = shared.lock();
        w.in_flight.remove(&index);
        if w.closed {
            return;
        }
        w.done.push((index, read));
        drop(w);
        wake();
    }
}

/// Lowers the calling reader thread's scheduling priority (nice 10), so that reads never
/// starve the frame: on a CPU device (lavapipe) the ray march runs on the same cores, and the
/// viewer's first image must not wait behind the bricks its first frame asked for.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority only reads its arguments; on Linux, PRIO_PROCESS with 0 names the
    // calling thread (a nice value is per thread there). A failure leaves the priority as is.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, 10);
    }
}

impl Renderer {
    /// One streamed frame of `scene` over the paged volume ([`Renderer::upload_paged`], with
    /// `streamer` made for its source), in `format`: uploads what the workers read (within the
    /// frame's budget), runs one streaming pass and queues what it asked for. Never waits on a
    /// read.
    ///
    /// # Errors
    /// As [`Renderer::render_paged`]; Vulkan errors.
    pub fn render_stream(
        &mut self,
        scene: &Scene,
        format: OutputFormat,
        streamer: &mut Streamer,
    ) -> Result<StreamFrame> {
        self.stream_frame(scene, format, streamer, true)
    }

    /// One streamed probe (of `integral_error`'s choice or of the error estimate) of a view
    /// `frame_height` pixels high
    /// (`scene`: the view at a probe's step and size, `steps::probe`), in the probe target:
    /// [`Renderer::render_stream`] at the view's levels and coarsening, which the probe leaves
    /// as they are. Returns the probe once it read every brick it wanted.
    ///
    /// # Errors
    /// As [`Renderer::render_stream`].
    pub fn stream_probe(
        &mut self,
        scene: &Scene,
        frame_height: u32,
        streamer: &mut Streamer,
    ) -> Result<Option<Probe>> {
        let out = self.as_paged_probe(frame_height, |r| {
            r.stream_frame(scene, OutputFormat::Rgba32f, streamer, false)
        })?;
        Ok(out.complete.then_some(Probe {
            frame: out.rendered.frame,
            samples: out.rendered.samples,
        }))
    }

    /// [`Renderer::render_stream`]; `adapt`: the frame decides the coarsening of the views
    /// after it (a probe does not).
    fn stream_frame(
        &mut self,
        scene: &Scene,
        format: OutputFormat,
        streamer: &mut Streamer,
        adapt: bool,
    ) -> Result<StreamFrame> {
        streamer.take_done();
        let paged = self.paged.as_mut().ok_or_else(|| {
            Error::scene("volume", "no paged volume was uploaded to the renderer")
        })?;
        // Bricks placed meanwhile (or empty) need no upload; those the last frame did not ask
        // for (the view moved, or was coarsened) would evict what it reads.
        let before = streamer.ready.len();
        let asked = &streamer.asked;
        streamer.ready.retain(|r| {
            asked.contains(&r.0) && paged.slots.slot_of(r.0).is_none() && !paged.is_empty(r.0)
        });
        let dropped = before - streamer.ready.len();
        streamer.release(dropped);
        let room = (paged.stats.slots as usize).saturating_sub(paged.slots.pinned());
        let take = streamer
            .ready
            .len()
            .min(streamer.options.upload_per_frame)
            .min(room);
        let batch: Vec<_> = streamer.ready.drain(..take).collect();
        let uploaded = batch.len();
        if !batch.is_empty() {
            paged.place_read(
                &self.device,
                &mut self.commands,
                batch,
                false,
                &HashSet::new(),
            )?;
            streamer.release(uploaded);
        }
        let now = Instant::now();
        streamer.uploads.extend(std::iter::repeat_n(now, uploaded));
        streamer.loaded_total += uploaded as u64;
        while streamer
            .uploads
            .front()
            .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(1))
        {
            streamer.uploads.pop_front();
        }
        let (drawable, drawn_as) = super::paged_form(scene, true);
        let shown = streamer.coarsened(&drawable);
        let out = self.render_paged(&shown, format, PagedMode::Streaming { upload_bricks: 0 })?;
        streamer.queue(&out.asked);
        streamer.asked = out.asked.iter().copied().collect();
        let paged_stats = self.paged_stats().cloned().unwrap_or_default();
        let changed = adapt
            && streamer.adapt(
                scene,
                paged_stats.slots_read,
                out.asked.len(),
                paged_stats.slots,
                paged_stats.pinned,
            );
        let levels_asked = out
            .asked
            .iter()
            .filter_map(|&b| streamer.pages.brick(b))
            .fold(0u32, |bits, (l, _)| bits | 1 << l);
        let mut stats = streamer.stats();
        stats.slots = paged_stats.slots;
        stats.resident = paged_stats.resident;
        stats.pinned = paged_stats.pinned;
        stats.requested = out.asked.len();
        stats.levels_read = paged_stats.levels_used;
        stats.levels_asked = levels_asked;
        stats.working_set = paged_stats.slots_read + out.asked.len();
        stats.gpu_bytes = paged_stats.gpu_bytes;
        stats.drawn_as = drawn_as;
        let complete = out.asked.is_empty() && streamer.ready.is_empty();
        Ok(StreamFrame {
            rendered: out.rendered,
            again: changed || !streamer.ready.is_empty(),
            complete: complete && !changed,
            stats,
        })
    }

    /// The target image of the last frame rendered into it, if any (left ready for a transfer).
    pub fn target_image(&self) -> Option<&crate::vk::Image> {
        self.target.as_ref().map(|t| &t.image)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::bricks::MemoryPyramid;

    fn streamer() -> Streamer {
        let volume =
            crate::volume::synthetic::generate(crate::voxel::FieldKind::Sphere, [128; 3], [1.0; 3])
                .expect("sphere");
        let source = Arc::new(MemoryPyramid::new("sphere", Arc::new(volume)));
        assert!(source.levels().len() >= 3);
        Streamer::new(source, StreamOptions::default(), Arc::new(|| {})).expect("streamer")
    }

    #[test]
    fn the_bricks_host_share_is_what_frames_use_within_the_budget() {
        let source = MemoryPyramid::new(
            "sphere",
            Arc::new(
                crate::volume::synthetic::generate(
                    crate::voxel::FieldKind::Sphere,
                    [64; 3],
                    [1.0; 3],
                )
                .expect("sphere"),
            ),
        );
        let brick = super::super::paged::slot_bytes(source.precision());
        let workers = StreamOptions::default().workers as u64;
        let big = StreamOptions::for_host_budget(1 << 30, &source);
        assert_eq!(big.host_bytes, (workers + 2 * 256) * brick);
        // A small budget gives what it leaves beside the coarsest level, one brick at least.
        let coarsest = source
            .levels()
            .last()
            .map_or(0, |d| d.iter().product::<u32>()) as u64
            * source.precision().bytes() as u64;
        let small = StreamOptions::for_host_budget(coarsest + 5 * brick, &source);
        assert_eq!(small.host_bytes, 5 * brick);
        assert_eq!(StreamOptions::for_host_budget(1, &source).host_bytes, brick);
    }

    #[test]
    fn a_still_view_coarsens_once_and_a_new_view_that_fits_refines() {
        let mut s = streamer();
        let a = Scene::default();
        let mut b = a.clone();
        b.camera.eye[2] += 1.0;
        // 40 bricks wanted of 19 free slots, then 25: two levels coarser.
        assert!(s.adapt(&a, 10, 30, 20, 1));
        assert!(s.adapt(&a, 5, 20, 20, 1));
        assert_eq!(s.coarsen, 2);
        // Complete with 4 bricks: one level finer would fit by the estimate, but this view was
        // too large there: it stays (no loop).
        for _ in 0..3 {
            assert!(!s.adapt(&a, 4, 0, 20, 1));
        }
        assert_eq!(s.coarsen, 2);
        assert_eq!(s.coarsened(&a).render.lod, LodSetting::Level(2));
        // Another view that fits refines, level by level, while it is complete.
        assert!(s.adapt(&b, 4, 0, 20, 1));
        assert!(!s.adapt(&b, 4, 3, 20, 1), "not complete: no change");
        assert!(s.adapt(&b, 4, 0, 20, 1));
        assert_eq!(s.coarsen, 0);
        assert!(!s.adapt(&b, 4, 0, 20, 1));
        // A pool of every brick is never coarsened, however much a frame reads and asks.
        let all = s.pages.entries;
        assert!(!s.adapt(&a, all as usize, 30, all, 1));
        assert_eq!(s.coarsen, 0);
    }
}
