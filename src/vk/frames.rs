//! Frames in flight: per frame a command pool and buffer, a fence, an "image available"
//! semaphore, timestamp queries and a deferred-drop list; and dynamic rendering.
//!
//! The contract: [`Frames::begin`] waits for the slot's previous submission (its fence), reads
//! its timestamps, drops the objects deferred to it, and starts recording; the caller records
//! the whole frame into [`FrameCmd::cmd`] and [`Frames::submit`] submits it once. An object
//! replaced while frames are in flight goes to [`Frames::defer`] and drops once the frame that
//! may use it has finished.

use std::any::Any;
use std::sync::Arc;
use std::time::Instant;

use ash::vk;

use super::census::{self, Kind};
use super::error::VkResultExt;
use super::{Cmd, Device, TimestampPool};
use crate::error::{Error, Result};

/// The timestamps a frame may write, in recording order; a frame writes [`Stamp::Start`] and
/// any subset of the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stamp {
    /// Before the frame's first command.
    Start = 0,
    /// After a compute pass recorded into the frame (the viewer's ray march).
    AfterPass = 1,
    /// After the transfer to the swapchain image (blit or copy).
    AfterTransfer = 2,
    /// After the overlay.
    AfterOverlay = 3,
}

/// Timestamps per frame: one per [`Stamp`].
pub const FRAME_TIMESTAMPS: u32 = 4;

/// What a finished frame measured.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameTimes {
    /// GPU milliseconds from [`Stamp::Start`] to each stamp, `None` for stamps the frame did
    /// not write (or all of them on a queue without timestamps); indexed by `Stamp as usize`.
    pub since_start_ms: [Option<f64>; FRAME_TIMESTAMPS as usize],
    /// CPU milliseconds from the submission to the moment a fence wait saw it finished: an
    /// upper bound of the frame's GPU time (late when the CPU came back late).
    pub submit_to_fence_ms: Option<f64>,
}

impl FrameTimes {
    /// GPU milliseconds from stamp `from` to stamp `to`, when the frame wrote both.
    pub fn between_ms(&self, from: Stamp, to: Stamp) -> Option<f64> {
        let (a, b) = (
            self.since_start_ms[from as usize]?,
            self.since_start_ms[to as usize]?,
        );
        Some(b - a)
    }
}

struct Slot {
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    image_available: vk::Semaphore,
    timestamps: Option<TimestampPool>,
    /// Bit `i`: the last submission wrote timestamp `i`.
    written: u32,
    /// When the last submission went to the queue (`None`: its results were read).
    submitted: Option<Instant>,
    deferred: Vec<Box<dyn Any>>,
}

impl Slot {
    /// After its fence was waited on: what its last submission measured, once.
    fn take_times(&mut self, finished: Instant) -> Result<Option<FrameTimes>> {
        let Some(submitted) = self.submitted.take() else {
            return Ok(None);
        };
        let mut times = FrameTimes {
            submit_to_fence_ms: Some(finished.duration_since(submitted).as_secs_f64() * 1e3),
            ..FrameTimes::default()
        };
        if let Some(ts) = &self.timestamps
            && self.written & 1 != 0
        {
            for i in 0..FRAME_TIMESTAMPS {
                if self.written & (1 << i) != 0 {
                    times.since_start_ms[i as usize] = Some(ts.read_interval_ms(0, i)?);
                }
            }
        }
        self.written = 0;
        Ok(Some(times))
    }
}

/// What the recording frame offers its recorder.
pub struct FrameCmd<'a> {
    /// The command buffer, recording.
    pub cmd: Cmd<'a>,
    /// Signalled by the swapchain when the acquired image may be written.
    pub image_available: vk::Semaphore,
    timestamps: Option<&'a TimestampPool>,
    written: &'a mut u32,
}

impl FrameCmd<'_> {
    /// Records timestamp `stamp` once earlier work reached `stage` ([`Stamp::Start`] first).
    pub fn cmd_timestamp(&mut self, stage: vk::PipelineStageFlags, stamp: Stamp) {
        if let Some(ts) = self.timestamps {
            if stamp == Stamp::Start {
                self.cmd.reset_timestamps(ts);
            }
            self.cmd.write_timestamp(ts, stage, stamp as u32);
            *self.written |= 1 << stamp as u32;
        }
    }
}

/// A ring of frames in flight.
pub struct Frames {
    slots: Vec<Slot>,
    current: usize,
    /// What the most recently read frame measured.
    last: FrameTimes,
    device: Arc<Device>,
}

impl Frames {
    /// `count` frames in flight (2 is the usual).
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn new(device: &Arc<Device>, count: usize) -> Result<Frames> {
        let mut frames = Frames {
            slots: Vec::new(),
            current: 0,
            last: FrameTimes::default(),
            device: device.clone(),
        };
        for i in 0..count.max(1) {
            let dev = &device.raw;
            let pool_info = vk::CommandPoolCreateInfo::default()
                .queue_family_index(device.queue_family)
                .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
            // SAFETY: valid create info.
            let pool =
                unsafe { dev.create_command_pool(&pool_info, None) }.call("vkCreateCommandPool")?;
            census::created(Kind::CommandPool);
            // Wrapped at once: a later failure destroys it through `Frames::drop`.
            frames.slots.push(Slot {
                pool,
                cmd: vk::CommandBuffer::null(),
                fence: vk::Fence::null(),
                image_available: vk::Semaphore::null(),
                timestamps: None,
                written: 0,
                submitted: None,
                deferred: Vec::new(),
            });
            let slot = &mut frames.slots[i];
            device.set_name(pool, &format!("frame {i} commands"));
            let alloc_info = vk::CommandBufferAllocateInfo::default()
                .command_pool(pool)
                .level(vk::CommandBufferLevel::PRIMARY)
                .command_buffer_count(1);
            // SAFETY: live pool, one buffer.
            slot.cmd = unsafe { dev.allocate_command_buffers(&alloc_info) }
                .call("vkAllocateCommandBuffers")?[0];
            census::created(Kind::CommandBuffer);
            // Created signalled: the first wait on a fresh slot returns at once.
            let fence_info = vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED);
            // SAFETY: plain creation.
            slot.fence = unsafe { dev.create_fence(&fence_info, None) }.call("vkCreateFence")?;
            census::created(Kind::Fence);
            device.set_name(slot.fence, &format!("frame {i} fence"));
            // SAFETY: plain creation.
            slot.image_available =
                unsafe { dev.create_semaphore(&vk::SemaphoreCreateInfo::default(), None) }
                    .call("vkCreateSemaphore")?;
            census::created(Kind::Semaphore);
            device.set_name(slot.image_available, &format!("frame {i} image available"));
            // Timestamps are a nicety: a queue without them just shows no frame times.
            slot.timestamps = TimestampPool::new(device, FRAME_TIMESTAMPS).ok();
        }
        Ok(frames)
    }

    /// Waits for the current slot's previous submission, drops what was deferred to it, reads
    /// its timestamps and begins recording its command buffer.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn begin(&mut self) -> Result<FrameCmd<'_>> {
        let dev = &self.device.raw;
        let slot = &mut self.slots[self.current];
        // SAFETY: the fence is live; it is signalled by its last submission (or at creation).
        unsafe { dev.wait_for_fences(&[slot.fence], true, u64::MAX) }.call("vkWaitForFences")?;
        let finished = Instant::now();
        // SAFETY (for the drops): the frame that could use these has finished.
        slot.deferred.clear();
        if let Some(times) = slot.take_times(finished)? {
            self.last = times;
        }
        slot.written = 0;
        // SAFETY: the buffer's last submission finished (fence above).
        unsafe {
            dev.reset_command_buffer(slot.cmd, vk::CommandBufferResetFlags::empty())
                .call("vkResetCommandBuffer")?;
            dev.begin_command_buffer(
                slot.cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .call("vkBeginCommandBuffer")?;
        }
        Ok(FrameCmd {
            cmd: Cmd::new(&self.device, slot.cmd),
            image_available: slot.image_available,
            timestamps: slot.timestamps.as_ref(),
            written: &mut slot.written,
        })
    }

    /// Ends recording and submits the current frame: it waits for `wait` (at `wait_stage`),
    /// signals `signal` and the slot's fence; then the ring advances.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn submit(
        &mut self,
        wait: Option<(vk::Semaphore, vk::PipelineStageFlags)>,
        signal: Option<vk::Semaphore>,
    ) -> Result<()> {
        let dev = &self.device.raw;
        let slot = &mut self.slots[self.current];
        // SAFETY: recording began in `begin`.
        unsafe { dev.end_command_buffer(slot.cmd) }.call("vkEndCommandBuffer")?;
        let (wait_sems, wait_stages): (Vec<_>, Vec<_>) = wait.into_iter().unzip();
        let signal_sems: Vec<_> = signal.into_iter().collect();
        let cmds = [slot.cmd];
        let submit = vk::SubmitInfo::default()
            .wait_semaphores(&wait_sems)
            .wait_dst_stage_mask(&wait_stages)
            .command_buffers(&cmds)
            .signal_semaphores(&signal_sems);
        {
            let _queue = self.device.lock_queue();
            // SAFETY: the fence's previous submission finished (waited in `begin`), so it may be
            // reset; the queue lock serializes queue access.
            unsafe {
                dev.reset_fences(&[slot.fence]).call("vkResetFences")?;
                dev.queue_submit(self.device.queue, &[submit], slot.fence)
                    .call("vkQueueSubmit")?;
            }
        }
        slot.submitted = Some(Instant::now());
        self.current = (self.current + 1) % self.slots.len();
        Ok(())
    }

    /// Ends recording of a frame that will not be submitted (the swapchain went out of date);
    /// the slot stays current and its fence stays signalled.
    pub fn abandon(&mut self) {
        let slot = &self.slots[self.current];
        // SAFETY: recording began in `begin`; the buffer is reset on the next `begin`.
        let _ = unsafe { self.device.raw.end_command_buffer(slot.cmd) };
        self.slots[self.current].written = 0;
    }

    /// Keeps `object` alive until the frame being recorded now has finished on the GPU.
    pub fn defer(&mut self, object: Box<dyn Any>) {
        self.slots[self.current].deferred.push(object);
    }

    /// Waits for every frame in flight (before replacing what they read) and drops everything
    /// deferred.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn wait_all(&mut self) -> Result<()> {
        let fences: Vec<_> = self.slots.iter().map(|s| s.fence).collect();
        // SAFETY: live fences, each signalled by its last submission or at creation.
        unsafe { self.device.raw.wait_for_fences(&fences, true, u64::MAX) }
            .call("vkWaitForFences")?;
        let finished = Instant::now();
        // Oldest submission first, so `last` ends with the newest.
        let n = self.slots.len();
        for k in 0..n {
            let slot = &mut self.slots[(self.current + k) % n];
            slot.deferred.clear();
            if let Some(times) = slot.take_times(finished)? {
                self.last = times;
            }
        }
        Ok(())
    }

    /// What the most recently finished (and waited for) frame measured.
    pub fn last_times(&self) -> &FrameTimes {
        &self.last
    }
}

impl Drop for Frames {
    fn drop(&mut self) {
        // Never panic in Drop: a failed wait (device lost) still destroys.
        let _ = self.wait_all();
        for slot in &mut self.slots {
            slot.deferred.clear();
            slot.timestamps = None;
            // SAFETY: every submission of this slot finished (waited above); destroying the pool
            // frees its command buffer.
            unsafe {
                let dev = &self.device.raw;
                if slot.image_available != vk::Semaphore::null() {
                    dev.destroy_semaphore(slot.image_available, None);
                    census::destroyed(Kind::Semaphore);
                }
                if slot.fence != vk::Fence::null() {
                    dev.destroy_fence(slot.fence, None);
                    census::destroyed(Kind::Fence);
                }
                dev.destroy_command_pool(slot.pool, None);
            }
            census::destroyed(Kind::CommandPool);
            if slot.cmd != vk::CommandBuffer::null() {
                census::destroyed(Kind::CommandBuffer);
            }
        }
    }
}

/// Begins dynamic rendering into `view` (one colour attachment, in COLOR_ATTACHMENT_OPTIMAL),
/// keeping its contents.
///
/// # Errors
/// [`Error::MissingFeature`] when the device was not opened for a swapchain.
pub fn cmd_begin_rendering(
    device: &Device,
    cmd: Cmd<'_>,
    view: vk::ImageView,
    extent: vk::Extent2D,
) -> Result<()> {
    let loader = dynamic_rendering(device)?;
    let attachments = [vk::RenderingAttachmentInfo::default()
        .image_view(view)
        .image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
        .load_op(vk::AttachmentLoadOp::LOAD)
        .store_op(vk::AttachmentStoreOp::STORE)];
    let rendering_info = vk::RenderingInfo::default()
        .render_area(vk::Rect2D {
            offset: vk::Offset2D::default(),
            extent,
        })
        .layer_count(1)
        .color_attachments(&attachments);
    // SAFETY: `cmd` is recording outside any rendering; the view is live and in the layout
    // named above.
    unsafe { loader.cmd_begin_rendering(cmd.raw(), &rendering_info) };
    Ok(())
}

/// Ends the dynamic rendering begun by [`cmd_begin_rendering`].
///
/// # Errors
/// [`Error::MissingFeature`] when the device was not opened for a swapchain.
pub fn cmd_end_rendering(device: &Device, cmd: Cmd<'_>) -> Result<()> {
    let loader = dynamic_rendering(device)?;
    // SAFETY: `cmd` is recording inside the rendering begun by `cmd_begin_rendering`.
    unsafe { loader.cmd_end_rendering(cmd.raw()) };
    Ok(())
}

fn dynamic_rendering(device: &Device) -> Result<&ash::khr::dynamic_rendering::Device> {
    device
        .dynamic_rendering
        .as_ref()
        .ok_or_else(|| Error::MissingFeature {
            device: device.info.name.clone(),
            feature: "VK_KHR_dynamic_rendering (open the device with `swapchain: true`)".into(),
        })
}
