//! Command recording and submission: [`Cmd`], the typed recorder every command goes through
//! (bind and dispatch, barriers through synchronization2 where the device has it, else the
//! classic call, clears, copies, blits, timestamps), and a pool with one reusable
//! command buffer and its fence for work that is submitted and waited on.

use std::sync::Arc;

use ash::vk;

use super::census::{self, Kind};
use super::error::VkResultExt;
use super::image::color_range;
use super::{Buffer, ComputePipeline, DescriptorSet, Device, Image, TimestampPool};
use crate::error::Result;

/// A command pool with one primary command buffer and a fence, for work that is submitted and
/// waited on (uploads, headless frames, readbacks).
///
/// `submit_and_wait` takes `&self` so that a recorder may borrow its owner's other resources;
/// the pool is not `Sync`, so one thread at a time records and submits.
pub struct CommandPool {
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    device: Arc<Device>,
    /// Not `Sync`: the command buffer is externally synchronized.
    _not_sync: std::marker::PhantomData<std::cell::Cell<()>>,
}

impl CommandPool {
    /// Creates the pool, its command buffer and fence.
    ///
    /// # Errors
    /// [`crate::Error::Vulkan`].
    pub fn new(device: &Arc<Device>, name: &str) -> Result<CommandPool> {
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(device.queue_family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid create info.
        let pool = unsafe { device.raw.create_command_pool(&pool_info, None) }
            .call("vkCreateCommandPool")?;
        census::created(Kind::CommandPool);
        let mut this = CommandPool {
            pool,
            cmd: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
            device: device.clone(),
            _not_sync: std::marker::PhantomData,
        };
        device.set_name(pool, name);
        let alloc_info = vk::CommandBufferAllocateInfo::default()
            .command_pool(pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool is live; one buffer is requested.
        this.cmd = unsafe { device.raw.allocate_command_buffers(&alloc_info) }
            .call("vkAllocateCommandBuffers")?[0];
        census::created(Kind::CommandBuffer);
        // SAFETY: plain fence creation.
        this.fence = unsafe {
            device
                .raw
                .create_fence(&vk::FenceCreateInfo::default(), None)
        }
        .call("vkCreateFence")?;
        census::created(Kind::Fence);
        Ok(this)
    }

    /// The pool's handle, for libraries that record their own one-time uploads from it (the
    /// overlay's texture uploads). Using it requires the same external synchronization as this
    /// wrapper: one thread at a time.
    pub fn raw_pool(&self) -> vk::CommandPool {
        self.pool
    }

    /// Records `record` into the command buffer, submits it and waits for it to finish.
    ///
    /// # Errors
    /// [`crate::Error::Vulkan`] from recording, submission or the wait; an error from
    /// `record` is returned after the buffer is reset.
    pub fn submit_and_wait(&self, record: impl FnOnce(Cmd<'_>) -> Result<()>) -> Result<()> {
        let dev = &self.device.raw;
        let cmd = self.cmd;
        // SAFETY: the previous submission (if any) was waited on, so the buffer is not in use.
        unsafe {
            dev.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())
                .call("vkResetCommandBuffer")?;
            dev.begin_command_buffer(
                cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
            .call("vkBeginCommandBuffer")?;
        }
        let recorded = record(Cmd::new(&self.device, cmd));
        // SAFETY: recording began above.
        let ended = unsafe { dev.end_command_buffer(cmd) }.call("vkEndCommandBuffer");
        recorded?;
        ended?;
        let cmds = [cmd];
        let submit = vk::SubmitInfo::default().command_buffers(&cmds);
        {
            let _queue = self.device.lock_queue();
            // SAFETY: the fence is unsignalled (reset after every wait) and the buffer is
            // fully recorded; the queue lock serializes queue access.
            unsafe { dev.queue_submit(self.device.queue, &[submit], self.fence) }
                .call("vkQueueSubmit")?;
        }
        // SAFETY: the fence was submitted above.
        unsafe {
            dev.wait_for_fences(&[self.fence], true, u64::MAX)
                .call("vkWaitForFences")?;
            dev.reset_fences(&[self.fence]).call("vkResetFences")?;
        }
        Ok(())
    }
}

impl Drop for CommandPool {
    fn drop(&mut self) {
        // SAFETY: every submission was waited on in `submit_and_wait`; destroying the pool
        // frees its command buffer.
        unsafe {
            if self.fence != vk::Fence::null() {
                self.device.raw.destroy_fence(self.fence, None);
                census::destroyed(Kind::Fence);
            }
            self.device.raw.destroy_command_pool(self.pool, None);
        }
        census::destroyed(Kind::CommandPool);
        if self.cmd != vk::CommandBuffer::null() {
            census::destroyed(Kind::CommandBuffer);
        }
    }
}

/// One side of a dependency: a pipeline stage and the memory accesses made there.
pub type Access = (vk::PipelineStageFlags, vk::AccessFlags);

/// The sides of the dependencies this crate records, by name.
pub mod access {
    use super::Access;
    use ash::vk::{AccessFlags as A, PipelineStageFlags as S};

    /// Nothing before: the start of the queue's work (contents are discarded).
    pub const NONE: Access = (S::TOP_OF_PIPE, A::empty());
    /// Nothing after: the end of the queue's work (e.g. before presentation).
    pub const END: Access = (S::BOTTOM_OF_PIPE, A::empty());
    /// Transfer commands, ordering only.
    pub const TRANSFER: Access = (S::TRANSFER, A::empty());
    /// Copies, blits and clears writing.
    pub const TRANSFER_WRITE: Access = (S::TRANSFER, A::TRANSFER_WRITE);
    /// Copies and blits reading.
    pub const TRANSFER_READ: Access = (S::TRANSFER, A::TRANSFER_READ);
    /// Compute shaders writing storage images and buffers.
    pub const COMPUTE_WRITE: Access = (S::COMPUTE_SHADER, A::SHADER_WRITE);
    /// Compute shaders reading textures and buffers.
    pub const COMPUTE_READ: Access = (S::COMPUTE_SHADER, A::SHADER_READ);
    /// The host reading mapped memory after a fence.
    pub const HOST_READ: Access = (S::HOST, A::HOST_READ);
    /// Colour attachment writes (the overlay).
    pub const COLOR_WRITE: Access = (S::COLOR_ATTACHMENT_OUTPUT, A::COLOR_ATTACHMENT_WRITE);
}

/// The synchronization2 stage with the same bits (the classic bits keep their values there).
fn stage2(stage: vk::PipelineStageFlags) -> vk::PipelineStageFlags2 {
    vk::PipelineStageFlags2::from_raw(u64::from(stage.as_raw()))
}

/// The synchronization2 access with the same bits.
fn access2(access: vk::AccessFlags) -> vk::AccessFlags2 {
    vk::AccessFlags2::from_raw(u64::from(access.as_raw()))
}

fn color_layers() -> vk::ImageSubresourceLayers {
    vk::ImageSubresourceLayers {
        aspect_mask: vk::ImageAspectFlags::COLOR,
        mip_level: 0,
        base_array_layer: 0,
        layer_count: 1,
    }
}

/// A command buffer in the recording state, and the device that records into it: the one way
/// to record commands. Obtained from [`CommandPool::submit_and_wait`] or a frame in flight
/// ([`super::Frames::begin`]); valid until that submission ends recording.
#[derive(Clone, Copy)]
pub struct Cmd<'a> {
    device: &'a Device,
    dev: &'a ash::Device,
    raw: vk::CommandBuffer,
}

impl<'a> Cmd<'a> {
    /// Wraps `raw`, which must be recording on `device`.
    pub(super) fn new(device: &'a Device, raw: vk::CommandBuffer) -> Cmd<'a> {
        Cmd {
            device,
            dev: &device.raw,
            raw,
        }
    }

    /// The handle, for libraries that record into it themselves (the overlay's egui renderer).
    pub fn raw(self) -> vk::CommandBuffer {
        self.raw
    }

    /// Binds `pipeline` and the descriptor set `set` (made from the pipeline's layout) at set 0,
    /// and pushes the parameter block's index (0).
    pub fn bind_compute(self, pipeline: &ComputePipeline, set: &DescriptorSet) {
        // SAFETY: recording; both objects are live (borrowed) and the set matches the layout.
        unsafe {
            self.dev
                .cmd_bind_pipeline(self.raw, vk::PipelineBindPoint::COMPUTE, pipeline.raw);
            self.dev.cmd_bind_descriptor_sets(
                self.raw,
                vk::PipelineBindPoint::COMPUTE,
                pipeline.layout,
                0,
                &[set.raw],
                &[],
            );
            self.dev.cmd_push_constants(
                self.raw,
                pipeline.layout,
                vk::ShaderStageFlags::COMPUTE,
                0,
                &0u32.to_ne_bytes(),
            );
        }
    }

    /// Pushes `value` as the bound pipeline's push constant (after [`Cmd::bind_compute`], which
    /// pushes 0): a pass that takes a frame index there.
    pub fn push_u32(self, pipeline: &ComputePipeline, value: u32) {
        // SAFETY: recording; the layout has PUSH_CONSTANT_BYTES of compute push constants.
        unsafe {
            self.dev.cmd_push_constants(
                self.raw,
                pipeline.layout,
                vk::ShaderStageFlags::COMPUTE,
                0,
                &value.to_ne_bytes(),
            );
        }
    }

    /// Dispatches `groups` workgroups of the compute pipeline bound by [`Cmd::bind_compute`].
    pub fn dispatch(self, groups: [u32; 3]) {
        // SAFETY: recording; a compute pipeline and its set were bound.
        unsafe {
            self.dev
                .cmd_dispatch(self.raw, groups[0], groups[1], groups[2])
        };
    }

    /// Records a layout transition / memory dependency on the whole colour range of `image`.
    pub fn image_barrier(
        self,
        image: vk::Image,
        (old_layout, new_layout): (vk::ImageLayout, vk::ImageLayout),
        (src_stage, src_access): Access,
        (dst_stage, dst_access): Access,
    ) {
        if let Some(sync2) = &self.device.synchronization2 {
            let barrier = [vk::ImageMemoryBarrier2::default()
                .src_stage_mask(stage2(src_stage))
                .src_access_mask(access2(src_access))
                .dst_stage_mask(stage2(dst_stage))
                .dst_access_mask(access2(dst_access))
                .old_layout(old_layout)
                .new_layout(new_layout)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(color_range())];
            let info = vk::DependencyInfo::default().image_memory_barriers(&barrier);
            // SAFETY: recording; `image` is live; the device enabled synchronization2.
            unsafe { sync2.cmd_pipeline_barrier2(self.raw, &info) };
            return;
        }
        let barrier = vk::ImageMemoryBarrier::default()
            .old_layout(old_layout)
            .new_layout(new_layout)
            .src_access_mask(src_access)
            .dst_access_mask(dst_access)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image)
            .subresource_range(color_range());
        // SAFETY: recording; `image` is live.
        unsafe {
            self.dev.cmd_pipeline_barrier(
                self.raw,
                src_stage,
                dst_stage,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &[barrier],
            )
        };
    }

    /// Records a global memory dependency between two stages.
    pub fn memory_barrier(self, (src_stage, src_access): Access, (dst_stage, dst_access): Access) {
        if let Some(sync2) = &self.device.synchronization2 {
            let barrier = [vk::MemoryBarrier2::default()
                .src_stage_mask(stage2(src_stage))
                .src_access_mask(access2(src_access))
                .dst_stage_mask(stage2(dst_stage))
                .dst_access_mask(access2(dst_access))];
            let info = vk::DependencyInfo::default().memory_barriers(&barrier);
            // SAFETY: recording; the device enabled synchronization2.
            unsafe { sync2.cmd_pipeline_barrier2(self.raw, &info) };
            return;
        }
        let barrier = vk::MemoryBarrier::default()
            .src_access_mask(src_access)
            .dst_access_mask(dst_access);
        // SAFETY: recording.
        unsafe {
            self.dev.cmd_pipeline_barrier(
                self.raw,
                src_stage,
                dst_stage,
                vk::DependencyFlags::empty(),
                &[barrier],
                &[],
                &[],
            )
        };
    }

    /// Records a clear of the whole colour range of `image` (TRANSFER_DST_OPTIMAL).
    pub fn clear_image(self, image: vk::Image, rgba: [f32; 4]) {
        let clear = vk::ClearColorValue { float32: rgba };
        // SAFETY: recording; the image is live in TRANSFER_DST_OPTIMAL.
        unsafe {
            self.dev.cmd_clear_color_image(
                self.raw,
                image,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &clear,
                &[color_range()],
            )
        };
    }

    /// Records filling the whole of `buffer` with the 32-bit `value`.
    pub fn fill_buffer(self, buffer: &Buffer, value: u32) {
        self.fill_buffer_start(buffer, vk::WHOLE_SIZE, value);
    }

    /// Records filling the first `bytes` of `buffer` (a multiple of 4, or `vk::WHOLE_SIZE`;
    /// clamped to the buffer) with the 32-bit `value`.
    pub fn fill_buffer_start(self, buffer: &Buffer, bytes: vk::DeviceSize, value: u32) {
        let size = if bytes >= buffer.size {
            vk::WHOLE_SIZE
        } else {
            bytes & !3
        };
        if size == 0 {
            return;
        }
        // SAFETY: recording; the buffer is live (borrowed) and the range lies inside it.
        unsafe {
            self.dev
                .cmd_fill_buffer(self.raw, buffer.raw, 0, size, value)
        };
    }

    /// Records a copy of the whole of `src` into the start of `dst` (at least as large).
    pub fn copy_buffer(self, src: &Buffer, dst: &Buffer) {
        let whole = vk::BufferCopy::default().size(src.size.min(dst.size));
        // SAFETY: recording; both buffers are live and the region lies inside both.
        unsafe {
            self.dev
                .cmd_copy_buffer(self.raw, src.raw, dst.raw, &[whole])
        };
    }

    /// Records a copy of the whole of `image` (TRANSFER_SRC_OPTIMAL, `extent` large) into
    /// `buffer`, tightly packed; the caller sized the buffer for the image's format.
    pub fn copy_image_to_buffer(self, image: vk::Image, extent: vk::Extent3D, buffer: vk::Buffer) {
        let region = vk::BufferImageCopy::default()
            .image_subresource(color_layers())
            .image_extent(extent);
        // SAFETY: recording; the buffer holds the whole image (the caller sized it).
        unsafe {
            self.dev.cmd_copy_image_to_buffer(
                self.raw,
                image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                buffer,
                &[region],
            )
        };
    }

    /// Records a copy of `buffer` (the image's texels, tightly packed, layer after layer) into
    /// the whole of `image` (TRANSFER_DST_OPTIMAL).
    pub fn copy_buffer_to_image(self, buffer: &Buffer, image: &Image) {
        let region = vk::BufferImageCopy::default()
            .image_subresource(vk::ImageSubresourceLayers {
                layer_count: image.kind.layers(),
                ..color_layers()
            })
            .image_extent(image.extent());
        // SAFETY: recording; the buffer holds exactly the image's texels (the caller's contract).
        unsafe {
            self.dev.cmd_copy_buffer_to_image(
                self.raw,
                buffer.raw,
                image.raw,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &[region],
            )
        };
    }

    /// Records copies of boxes of `buffer` into `image` (TRANSFER_DST_OPTIMAL): each
    /// `(offset, origin, size)` copies the texels tightly packed at byte `offset` of the buffer
    /// into the box of `size` texels from `origin`, whose z is the layer in a 2D array. The
    /// caller keeps every box inside both.
    pub fn copy_buffer_to_image_boxes(
        self,
        buffer: &Buffer,
        image: &Image,
        boxes: &[(u64, [u32; 3], [u32; 3])],
    ) {
        let array = matches!(image.kind, super::ImageKind::D2Array(..));
        let regions: Vec<vk::BufferImageCopy> = boxes
            .iter()
            .map(|&(offset, [x, y, z], [w, h, d])| {
                let (layers, z, d) = if array {
                    (
                        vk::ImageSubresourceLayers {
                            base_array_layer: z,
                            layer_count: d,
                            ..color_layers()
                        },
                        0,
                        1,
                    )
                } else {
                    (color_layers(), z, d)
                };
                vk::BufferImageCopy::default()
                    .buffer_offset(offset)
                    .image_subresource(layers)
                    .image_offset(vk::Offset3D {
                        x: x as i32,
                        y: y as i32,
                        z: z as i32,
                    })
                    .image_extent(vk::Extent3D {
                        width: w,
                        height: h,
                        depth: d,
                    })
            })
            .collect();
        if regions.is_empty() {
            return;
        }
        // SAFETY: recording; both objects are live and every box lies inside both (the
        // caller's contract).
        unsafe {
            self.dev.cmd_copy_buffer_to_image(
                self.raw,
                buffer.raw,
                image.raw,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &regions,
            )
        };
    }

    /// Records a blit of the whole of `src` (in TRANSFER_SRC_OPTIMAL) onto the rectangle of
    /// `dst` (in TRANSFER_DST_OPTIMAL) from `dst_offset` to its `dst_extent` corner, scaling
    /// with `filter` and converting formats (e.g. RGBA to BGRA).
    pub fn blit_image(
        self,
        (src, src_extent): (vk::Image, vk::Extent2D),
        (dst, dst_offset, dst_extent): (vk::Image, vk::Offset2D, vk::Extent2D),
        filter: vk::Filter,
    ) {
        let corner = |e: vk::Extent2D| vk::Offset3D {
            x: e.width as i32,
            y: e.height as i32,
            z: 1,
        };
        let origin = vk::Offset3D {
            x: dst_offset.x,
            y: dst_offset.y,
            z: 0,
        };
        let region = vk::ImageBlit::default()
            .src_subresource(color_layers())
            .src_offsets([vk::Offset3D::default(), corner(src_extent)])
            .dst_subresource(color_layers())
            .dst_offsets([origin, corner(dst_extent)]);
        // SAFETY: recording; both images are live, in the layouts named above, and the regions
        // lie inside them.
        unsafe {
            self.dev.cmd_blit_image(
                self.raw,
                src,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                dst,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &[region],
                filter,
            )
        };
    }

    /// Records a copy of the top-left `extent` of `src` (TRANSFER_SRC_OPTIMAL) to `dst`
    /// (TRANSFER_DST_OPTIMAL) at `dst_offset`: the fallback when blits are not supported and
    /// the formats match.
    pub fn copy_image(
        self,
        src: vk::Image,
        (dst, dst_offset): (vk::Image, vk::Offset2D),
        extent: vk::Extent2D,
    ) {
        let region = vk::ImageCopy::default()
            .src_subresource(color_layers())
            .dst_subresource(color_layers())
            .dst_offset(vk::Offset3D {
                x: dst_offset.x,
                y: dst_offset.y,
                z: 0,
            })
            .extent(vk::Extent3D {
                width: extent.width,
                height: extent.height,
                depth: 1,
            });
        // SAFETY: recording; both images are live, in the layouts named above, of the same
        // format, `src` at least `extent` large and `dst` at least `dst_offset + extent`.
        unsafe {
            self.dev.cmd_copy_image(
                self.raw,
                src,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                dst,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                &[region],
            )
        };
    }

    /// Records a reset of every query of `pool` (before its writes, outside any rendering).
    pub fn reset_timestamps(self, pool: &TimestampPool) {
        pool.cmd_reset(self.dev, self.raw);
    }

    /// Records timestamp `index` of `pool` once all earlier work reached `stage`.
    pub fn write_timestamp(self, pool: &TimestampPool, stage: vk::PipelineStageFlags, index: u32) {
        pool.cmd_write(self.dev, self.raw, stage, index);
    }
}
