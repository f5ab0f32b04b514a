//! Command recording and submission: a pool with one reusable command buffer and its fence,
//! and barrier helpers.

use std::sync::Arc;

use ash::vk;

use super::Device;
use super::census::{self, Kind};
use super::image::color_range;
use crate::error::{Result, VkResultExt};

/// A command pool with one primary command buffer and a fence, for work that is submitted and
/// waited on (uploads, headless frames, readbacks).
pub struct CommandPool {
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
    device: Arc<Device>,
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
    pub fn submit_and_wait(
        &mut self,
        record: impl FnOnce(&ash::Device, vk::CommandBuffer) -> Result<()>,
    ) -> Result<()> {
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
        let recorded = record(dev, cmd);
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

/// Binds the compute pipeline `pipeline` (with its `layout`) and descriptor set `set` at set 0.
/// The handles must be live: every caller passes those of objects it owns.
pub fn cmd_bind_compute(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
    pipeline: vk::Pipeline,
    layout: vk::PipelineLayout,
    set: vk::DescriptorSet,
) {
    // SAFETY: recording; the caller's handles are live and the set matches the layout.
    unsafe {
        dev.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipeline);
        dev.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, layout, 0, &[set], &[]);
    }
}

/// Dispatches `groups` workgroups of the bound compute pipeline.
pub fn cmd_dispatch(dev: &ash::Device, cmd: vk::CommandBuffer, groups: [u32; 3]) {
    // SAFETY: recording; a compute pipeline and its set were bound by `cmd_bind_compute`.
    unsafe { dev.cmd_dispatch(cmd, groups[0], groups[1], groups[2]) };
}

/// Records a layout transition / memory dependency on the whole colour range of `image`.
#[allow(clippy::too_many_arguments)]
pub fn cmd_image_barrier(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
    image: vk::Image,
    (old_layout, new_layout): (vk::ImageLayout, vk::ImageLayout),
    (src_stage, src_access): Access,
    (dst_stage, dst_access): Access,
) {
    let barrier = vk::ImageMemoryBarrier::default()
        .old_layout(old_layout)
        .new_layout(new_layout)
        .src_access_mask(src_access)
        .dst_access_mask(dst_access)
        .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .image(image)
        .subresource_range(color_range());
    // SAFETY: `cmd` is recording and `image` is live.
    unsafe {
        dev.cmd_pipeline_barrier(
            cmd,
            src_stage,
            dst_stage,
            vk::DependencyFlags::empty(),
            &[],
            &[],
            &[barrier],
        )
    };
}

/// Records a blit of the whole of `src` (in TRANSFER_SRC_OPTIMAL) onto the rectangle of `dst`
/// (in TRANSFER_DST_OPTIMAL) from `dst_offset` to its `dst_extent` corner, scaling with
/// `filter` and converting formats (e.g. RGBA to BGRA).
pub fn cmd_blit_image(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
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
    // SAFETY: `cmd` is recording; both images are live, in the layouts named above, and the
    // regions lie inside them.
    unsafe {
        dev.cmd_blit_image(
            cmd,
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
/// (TRANSFER_DST_OPTIMAL) at `dst_offset`: the fallback when blits are not supported and the
/// formats match.
pub fn cmd_copy_image(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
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
    // SAFETY: `cmd` is recording; both images are live, in the layouts named above, of the same
    // format, `src` at least `extent` large and `dst` at least `dst_offset + extent`.
    unsafe {
        dev.cmd_copy_image(
            cmd,
            src,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            dst,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            &[region],
        )
    };
}

/// Records a copy of the whole of `image` (TRANSFER_SRC_OPTIMAL, 4 bytes per texel) into
/// `buffer`, tightly packed.
pub fn cmd_copy_image_to_buffer(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
    image: vk::Image,
    extent: vk::Extent2D,
    buffer: vk::Buffer,
) {
    let region = vk::BufferImageCopy::default()
        .image_subresource(color_layers())
        .image_extent(vk::Extent3D {
            width: extent.width,
            height: extent.height,
            depth: 1,
        });
    // SAFETY: `cmd` is recording; the buffer holds the whole image (the caller sized it).
    unsafe {
        dev.cmd_copy_image_to_buffer(
            cmd,
            image,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            buffer,
            &[region],
        )
    };
}

/// Records a clear of the whole colour range of `image` (TRANSFER_DST_OPTIMAL).
pub fn cmd_clear_image(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
    image: vk::Image,
    rgba: [f32; 4],
) {
    let clear = vk::ClearColorValue { float32: rgba };
    // SAFETY: `cmd` is recording and the image is live in TRANSFER_DST_OPTIMAL.
    unsafe {
        dev.cmd_clear_color_image(
            cmd,
            image,
            vk::ImageLayout::TRANSFER_DST_OPTIMAL,
            &clear,
            &[color_range()],
        )
    };
}

fn color_layers() -> vk::ImageSubresourceLayers {
    vk::ImageSubresourceLayers {
        aspect_mask: vk::ImageAspectFlags::COLOR,
        mip_level: 0,
        base_array_layer: 0,
        layer_count: 1,
    }
}

/// Records a global memory dependency between two stages.
pub fn cmd_memory_barrier(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
    (src_stage, src_access): Access,
    (dst_stage, dst_access): Access,
) {
    let barrier = vk::MemoryBarrier::default()
        .src_access_mask(src_access)
        .dst_access_mask(dst_access);
    // SAFETY: `cmd` is recording.
    unsafe {
        dev.cmd_pipeline_barrier(
            cmd,
            src_stage,
            dst_stage,
            vk::DependencyFlags::empty(),
            &[barrier],
            &[],
            &[],
        )
    };
}
