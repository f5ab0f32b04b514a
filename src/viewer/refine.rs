//! Progressive refinement: a still view keeps drawing jittered frames, frame `i` reading its
//! noise at [`FrameOffset::frame`]`(i)` (the offsets `vkvol render --accumulate` takes), and
//! shows their running mean until it stops moving.
//!
//! - [`Refinement`] is the state machine (no Vulkan): which frame comes next, when the mean
//!   has settled, and what the overlay says.
//! - [`Accumulator`] is the GPU side: each frame is marched into an RGBA32F target, then
//!   `glsl/accumulate.comp` adds it to a running sum (RGBA32F), writes the mean (RGBA8, what the
//!   window blits) and, per 8 x 8 block, the largest change of the mean from the previous frame.
//!   The host reads only those block maxima (one float per 64 pixels) once the frame finished.
//! - The mean has settled when no pixel's mean moved by more than [`SETTLED_CHANGE`] (half a
//!   level, max over pixels and channels) from one frame to the next, or after
//!   [`MAX_FRAMES`] (or a script's cap). Then nothing is drawn until the scene changes: the
//!   viewer idles at zero CPU as before.
//! - Any change of the scene (camera, transfer function, anything else), and any frame drawn
//!   while interacting, restarts it from frame 0.
//! - A scene without jitter refines with blue noise, as `--accumulate` does: its frames would
//!   all be the same image otherwise.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, channel};

use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::policy::integral::{self, Estimate};
use crate::render::shaders;
use crate::scene::Scene;
use crate::scene::jitter::Jitter;
use crate::vk::{
    Access, Buffer, BufferDesc, Cmd, CommandPool, ComputePipeline, DescriptorSet, Device, Image,
    ImageDesc, ImageKind, MemoryLocation, SetLayout, access, raw as vk,
};
use crate::volume::Volume;

/// The mean has settled once no pixel moves by more than this from one frame to the next.
pub const SETTLED_CHANGE: f64 = 0.5 / 255.0;

/// The most frames one view accumulates (beyond it the mean moves by under 1/2048 of full
/// scale per frame anyway).
pub const MAX_FRAMES: u32 = 1024;

/// The overlay's explanation of the refinement line.
pub const HOVER: &str = "Progressive refinement: while the view is still, each frame is marched \
     with its own jitter offset (the sequence `vkvol render --accumulate` takes) and the window \
     shows their running mean, accumulated on the GPU. It settles once no pixel moves by more \
     than half a level from one frame to the next, then draws nothing until the view changes";

/// Pixels per side of the block whose largest change the accumulation pass reports.
const TILE: u32 = 8;
/// `local_size` of `glsl/accumulate.comp` (blocks per workgroup, per axis).
const GROUP: u32 = 8;

/// The scene the frames of a refinement draw: `scene`, with blue-noise jitter where it has none.
pub fn frame_scene(scene: &Scene) -> Scene {
    let mut s = scene.clone();
    if !s.render.jitter.is_on() {
        s.render.jitter = Jitter::BlueNoise;
    }
    s
}

/// Why the mean stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Settled {
    /// The last frame moved no pixel by more than [`SETTLED_CHANGE`].
    Converged,
    /// The frame cap was reached first.
    Cap,
}

/// The refinement of the view, frame by frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Refinement {
    /// The scene whose frames are in the mean (`None`: nothing accumulated).
    scene: Option<Scene>,
    /// Frames submitted into the mean.
    pub frames: u32,
    /// Frames whose change was read back (the last one's is `change`).
    pub measured: u32,
    /// The largest change of the mean (of 1) at the last measured frame.
    pub change: Option<f64>,
    /// Set once the mean stopped.
    pub settled: Option<Settled>,
    /// A cap below [`MAX_FRAMES`] (scripts: `refine-cap N`).
    pub cap: Option<u32>,
}

impl Refinement {
    /// The cap in force.
    pub fn limit(&self) -> u32 {
        self.cap.unwrap_or(MAX_FRAMES).clamp(1, MAX_FRAMES)
    }

    /// Forgets the mean (a frame was drawn another way, or the scene changed).
    pub fn clear(&mut self) {
        *self = Refinement {
            cap: self.cap,
            ..Refinement::default()
        };
    }

    /// Whether the mean is of `scene`.
    pub fn is_of(&self, scene: &Scene) -> bool {
        self.scene.as_ref() == Some(scene)
    }

    /// Still drawing frames.
    pub fn refining(&self) -> bool {
        self.scene.is_some() && self.settled.is_none()
    }

    /// The index of the next frame to draw for `scene` (restarting at 0 when the mean is of
    /// another scene), or `None` once settled.
    pub fn next(&mut self, scene: &Scene) -> Option<u32> {
        if !self.is_of(scene) {
            self.clear();
            self.scene = Some(scene.clone());
        }
        if self.settled.is_some() {
            return None;
        }
        let i = self.frames;
        self.frames += 1;
        Some(i)
    }

    /// Takes the change that frame `index` made to the mean (of 1; frame 0 makes none) once it
    /// finished, and settles when it was small enough or the cap is reached.
    pub fn measured_frame(&mut self, index: u32, change: f64) {
        self.measured = index + 1;
        if index > 0 {
            self.change = Some(change);
            if change <= SETTLED_CHANGE {
                self.settled = Some(Settled::Converged);
            }
        }
        if self.settled.is_none() && self.measured >= self.limit() {
            self.settled = Some(Settled::Cap);
        }
    }

    /// The overlay's line.
    pub fn describe(&self) -> String {
        let change = self.change.map_or(String::new(), |c| {
            format!(", last change {:.2}/255", c * 255.0)
        });
        match self.settled {
            None => format!("refining: {} frames{change}", self.measured),
            Some(Settled::Converged) => format!(
                "settled: mean of {} frames (change <= {:.1}/255{change})",
                self.measured,
                SETTLED_CHANGE * 255.0
            ),
            Some(Settled::Cap) => format!(
                "settled: mean of {} frames (frame cap{change})",
                self.measured
            ),
        }
    }
}

/// The accumulation pass and its images (the GPU side of [`Refinement`]).
///
/// Field order is drop order: the set and pipeline before their layout, the images and
/// buffers before the device root.
pub struct Accumulator {
    set: DescriptorSet,
    pipeline: ComputePipeline,
    /// Kept for the set and pipeline made from it.
    _layout: SetLayout,
    commands: CommandPool,
    sum: Image,
    mean: Image,
    change: Buffer,
    mean_readback: Buffer,
    size: (u32, u32),
    device: Arc<Device>,
}

/// The accumulation pass's bindings (`glsl/accumulate.comp`).
const BINDINGS: [(u32, vk::DescriptorType); 4] = [
    (0, vk::DescriptorType::STORAGE_IMAGE),
    (1, vk::DescriptorType::STORAGE_IMAGE),
    (2, vk::DescriptorType::STORAGE_IMAGE),
    (3, vk::DescriptorType::STORAGE_BUFFER),
];

fn blocks((w, h): (u32, u32)) -> (u32, u32) {
    (w.div_ceil(TILE), h.div_ceil(TILE))
}

impl Accumulator {
    /// The pass with images of `size`.
    ///
    /// # Errors
    /// Vulkan and allocation errors; a missing module.
    pub fn new(device: &Arc<Device>, size: (u32, u32)) -> Result<Accumulator> {
        let layout = SetLayout::new(device, "accumulate set layout", &BINDINGS)?;
        let spirv = shaders::spirv_named("accumulate.spv")?;
        let pipeline = ComputePipeline::new(device, "accumulate", spirv, &layout, 0)?;
        let set = DescriptorSet::new(device, &layout)?;
        let commands = CommandPool::new(device, "accumulate readback")?;
        let (sum, mean, change, mean_readback) = Self::images(device, size)?;
        let acc = Accumulator {
            set,
            pipeline,
            _layout: layout,
            commands,
            sum,
            mean,
            change,
            mean_readback,
            size,
            device: device.clone(),
        };
        acc.bind_images();
        Ok(acc)
    }

    fn images(device: &Arc<Device>, (w, h): (u32, u32)) -> Result<(Image, Image, Buffer, Buffer)> {
        let image = |name, format, usage| {
            Image::new(
                device,
                &ImageDesc {
                    name,
                    kind: ImageKind::D2(w, h),
                    format,
                    usage,
                },
            )
        };
        let sum = image(
            "refinement sum",
            vk::Format::R32G32B32A32_SFLOAT,
            vk::ImageUsageFlags::STORAGE,
        )?;
        let mean = image(
            "refinement mean",
            vk::Format::R8G8B8A8_UNORM,
            vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC,
        )?;
        let (bx, by) = blocks((w, h));
        let change = Buffer::new(
            device,
            &BufferDesc {
                name: "refinement change per block",
                size: 4 * u64::from(bx) * u64::from(by),
                usage: vk::BufferUsageFlags::STORAGE_BUFFER,
                location: MemoryLocation::GpuToCpu,
            },
        )?;
        let mean_readback = Buffer::new(
            device,
            &BufferDesc {
                name: "refinement mean readback",
                size: 4 * u64::from(w) * u64::from(h),
                usage: vk::BufferUsageFlags::TRANSFER_DST,
                location: MemoryLocation::GpuToCpu,
            },
        )?;
        Ok((sum, mean, change, mean_readback))
    }

    fn bind_images(&self) {
        let general = vk::ImageLayout::GENERAL;
        let storage = vk::DescriptorType::STORAGE_IMAGE;
        self.set.write_image(1, storage, self.sum.view, general);
        self.set.write_image(2, storage, self.mean.view, general);
        self.set
            .write_buffer(3, vk::DescriptorType::STORAGE_BUFFER, self.change.raw);
    }

    /// Makes the images fit frames of `size` (nothing in flight may use them).
    ///
    /// # Errors
    /// As [`Accumulator::new`].
    pub fn fit(&mut self, size: (u32, u32)) -> Result<()> {
        if self.size != size {
            (self.sum, self.mean, self.change, self.mean_readback) =
                Self::images(&self.device, size)?;
            self.size = size;
            self.bind_images();
        }
        Ok(())
    }

    /// Records the accumulation of frame `index` of the view, just marched into `frame`
    /// (RGBA32F of this size, left in TRANSFER_SRC_OPTIMAL by the march), into `cmd`. Leaves
    /// the mean in TRANSFER_SRC_OPTIMAL for the blit, and the block changes visible to the
    /// host once the submission finished. Returns the mean image and its size. Nothing in
    /// flight may use this accumulator's set.
    ///
    /// # Errors
    /// [`Error::Viewer`] when `frame` is not of this size or format.
    pub fn cmd_accumulate(
        &self,
        cmd: Cmd<'_>,
        frame: &Image,
        index: u32,
    ) -> Result<(vk::Image, vk::Extent2D)> {
        let e = frame.extent();
        if (e.width, e.height) != self.size || frame.format != vk::Format::R32G32B32A32_SFLOAT {
            return Err(Error::Viewer(format!(
                "refinement: a {}x{} {:?} frame for a {}x{} RGBA32F mean",
                e.width, e.height, frame.format, self.size.0, self.size.1
            )));
        }
        let general = vk::ImageLayout::GENERAL;
        self.set
            .write_image(0, vk::DescriptorType::STORAGE_IMAGE, frame.view, general);
        let compute_rw: Access = (
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
        );
        // The march's writes (made visible to transfers) before this pass reads the frame.
        cmd.image_barrier(
            frame.raw,
            (vk::ImageLayout::TRANSFER_SRC_OPTIMAL, general),
            access::COMPUTE_WRITE,
            access::COMPUTE_READ,
        );
        if index == 0 {
            // Frame 0 writes the sum without reading it: the old contents go.
            cmd.image_barrier(
                self.sum.raw,
                (vk::ImageLayout::UNDEFINED, general),
                access::NONE,
                compute_rw,
            );
        } else {
            // The previous frame's sum before this one reads and writes it.
            cmd.image_barrier(
                self.sum.raw,
                (general, general),
                access::COMPUTE_WRITE,
                compute_rw,
            );
        }
        // The mean is written whole; earlier blits read it (TRANSFER) before it is rewritten.
        cmd.image_barrier(
            self.mean.raw,
            (vk::ImageLayout::UNDEFINED, general),
            access::TRANSFER,
            access::COMPUTE_WRITE,
        );
        cmd.bind_compute(&self.pipeline, &self.set);
        cmd.push_u32(&self.pipeline, index);
        let (bx, by) = blocks(self.size);
        cmd.dispatch([bx.div_ceil(GROUP), by.div_ceil(GROUP), 1]);
        // The mean's writes before the blit reads it; the block changes before the host does.
        cmd.image_barrier(
            self.mean.raw,
            (general, vk::ImageLayout::TRANSFER_SRC_OPTIMAL),
            access::COMPUTE_WRITE,
            access::TRANSFER_READ,
        );
        cmd.memory_barrier(access::COMPUTE_WRITE, access::HOST_READ);
        let extent = vk::Extent2D {
            width: self.size.0,
            height: self.size.1,
        };
        Ok((self.mean.raw, extent))
    }

    /// The largest change of the mean (of 1) that the last finished accumulation reported,
    /// over all blocks. Call only once that frame's submission finished.
    ///
    /// # Errors
    /// [`Error::Allocation`] when the buffer is not host visible.
    pub fn change(&self) -> Result<f64> {
        let bytes = self.change.mapped().ok_or_else(|| Error::Allocation {
            what: "refinement change".into(),
            reason: "not host visible".into(),
        })?;
        Ok(bytes
            .chunks_exact(4)
            .map(|b| f64::from(f32::from_ne_bytes([b[0], b[1], b[2], b[3]])))
            .fold(0.0, f64::max))
    }

    /// Runs `record` (which records a march and [`Accumulator::cmd_accumulate`]) in this
    /// accumulator's own command buffer and waits.
    ///
    /// # Errors
    /// Vulkan errors; `record`'s.
    pub fn submit_and_wait(&self, record: impl FnOnce(Cmd<'_>) -> Result<()>) -> Result<()> {
        self.commands.submit_and_wait(record)
    }

    /// The mean as last accumulated (RGBA8, what the window shows), read back. Submits and
    /// waits; nothing in flight may write the mean.
    ///
    /// # Errors
    /// Vulkan errors.
    pub fn read_mean(&self) -> Result<Frame> {
        let extent = vk::Extent3D {
            width: self.size.0,
            height: self.size.1,
            depth: 1,
        };
        self.commands.submit_and_wait(|cmd| {
            cmd.copy_image_to_buffer(self.mean.raw, extent, self.mean_readback.raw);
            // The copy must finish before the host maps and reads the buffer.
            cmd.memory_barrier(access::TRANSFER_WRITE, access::HOST_READ);
            Ok(())
        })?;
        let bytes = self
            .mean_readback
            .mapped()
            .ok_or_else(|| Error::Allocation {
                what: "refinement mean readback".into(),
                reason: "not host visible".into(),
            })?;
        Ok(Frame::from_rgba8(self.size.0, self.size.1, bytes))
    }
}

/// The settled view's estimated error against the integral: what `vkvol render
/// --estimate-error` prints (RMSE and p99 in 1/255, Richardson on probes at steps h, h/2,
/// h/4), computed once per settled scene by the f64 reference on a thread of its own, off the
/// frame path (a paged view's probes are drawn through the pool instead, and [`Estimator::set`]
/// takes their estimate). A result for a scene no longer shown is kept but not shown.
pub struct Estimator {
    wake: Arc<dyn Fn() + Send + Sync>,
    running: Option<(Scene, Receiver<Estimate>)>,
    /// The last estimate, its scene, and what drew its probes.
    done: Option<(Scene, Estimate, &'static str)>,
}

impl Estimator {
    /// An estimator that calls `wake` (from its thread) when an estimate is ready.
    pub fn new(wake: impl Fn() + Send + Sync + 'static) -> Estimator {
        Estimator {
            wake: Arc::new(wake),
            running: None,
            done: None,
        }
    }

    /// Starts the estimate of `scene` over `volume` unless it is done or running; while one for
    /// another scene runs, nothing (ask again once it finished).
    pub fn request(&mut self, scene: &Scene, volume: &Arc<Volume>) {
        if self.done.as_ref().is_some_and(|(s, ..)| s == scene) || self.running.is_some() {
            return;
        }
        let (tx, rx) = channel();
        let (s, v, wake) = (scene.clone(), volume.clone(), self.wake.clone());
        std::thread::spawn(move || {
            // A closed receiver: the viewer moved on or exits; nothing to report.
            let _ = tx.send(crate::reference::estimate_error(&s, &v));
            wake();
        });
        self.running = Some((scene.clone(), rx));
    }

    /// Takes a finished estimate, if one arrived; true then.
    pub fn poll(&mut self) -> bool {
        let Some((scene, rx)) = &self.running else {
            return false;
        };
        match rx.try_recv() {
            Ok(e) => {
                self.done = Some((scene.clone(), e, "f64 reference"));
                self.running = None;
                true
            }
            Err(std::sync::mpsc::TryRecvError::Empty) => false,
            Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                self.running = None;
                false
            }
        }
    }

    /// Takes the estimate of `scene` that `how` drew (the paged view's probes).
    pub fn set(&mut self, scene: &Scene, estimate: Estimate, how: &'static str) {
        self.done = Some((scene.clone(), estimate, how));
    }

    /// Whether an estimate is running.
    pub fn busy(&self) -> bool {
        self.running.is_some()
    }

    /// The estimate of `scene`, once done.
    pub fn of(&self, scene: &Scene) -> Option<Estimate> {
        self.done
            .as_ref()
            .filter(|(s, ..)| s == scene)
            .map(|(_, e, _)| *e)
    }

    /// The overlay's line for `scene` (`--estimate-error`'s figure), once done.
    pub fn describe(&self, scene: &Scene) -> Option<String> {
        let (_, e, how) = self.done.as_ref().filter(|(s, ..)| s == scene)?;
        let probe = integral::probe_size(scene.camera.width, scene.camera.height);
        Some(format!(
            "estimated error against the integral: {} ({how}, of one frame)",
            e.describe(probe)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settles_on_a_small_change_and_restarts_on_another_scene() {
        let a = Scene::builtin_default();
        let mut b = a.clone();
        b.camera.eye[0] += 0.1;
        let mut r = Refinement::default();
        assert_eq!(r.next(&a), Some(0));
        r.measured_frame(0, 1.0);
        assert!(r.refining(), "frame 0 changes nothing to measure");
        assert_eq!(r.next(&a), Some(1));
        r.measured_frame(1, 2.0 / 255.0);
        assert!(r.refining());
        assert_eq!(r.next(&a), Some(2));
        r.measured_frame(2, 0.4 / 255.0);
        assert_eq!(r.settled, Some(Settled::Converged));
        assert_eq!(r.next(&a), None, "settled: no more frames");
        assert_eq!(r.next(&b), Some(0), "another camera restarts");
        assert!(r.refining());
    }

    #[test]
    fn the_cap_settles() {
        let a = Scene::builtin_default();
        let mut r = Refinement {
            cap: Some(3),
            ..Refinement::default()
        };
        for i in 0..3 {
            assert_eq!(r.next(&a), Some(i));
            r.measured_frame(i, 0.5);
        }
        assert_eq!(r.settled, Some(Settled::Cap));
        assert_eq!(r.next(&a), None);
        r.clear();
        assert_eq!(r.cap, Some(3), "the cap outlives a restart");
    }

    #[test]
    fn frames_without_jitter_use_blue_noise() {
        let mut s = Scene::builtin_default();
        s.render.jitter = Jitter::Off;
        assert_eq!(frame_scene(&s).render.jitter, Jitter::BlueNoise);
    }
}
