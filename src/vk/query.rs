//! Timestamp queries: GPU durations of recorded work.
//!
//! Every timestamp is written twice: the one that is read, then a second one at
//! BOTTOM_OF_PIPE into a spare query that nobody reads. On GPUs the spare costs nothing. On
//! lavapipe it is what makes the first one right: llvmpipe does not stamp a query when the
//! command executes but bins "end query" into its rasterizer's current scene whenever a
//! framebuffer of non-zero size is bound (its `lp_setup_end_query`; with no framebuffer it
//! stamps at once), and the scene is rasterized, the time taken, only at the next flush. lavapipe
//! flushes before every timestamp that is not TOP_OF_PIPE, so without the spare the stamp before
//! a compute pass was taken at the flush of the stamp after it: once the viewer's overlay had
//! bound a framebuffer, a 900 ms ray march read 0.02 ms. With the spare the flush comes right
//! after each stamp; compute dispatches and transfers run synchronously in lavapipe's queue
//! thread, so the stamps then bracket them.

use std::sync::Arc;

use ash::vk;

use super::Device;
use super::census::{self, Kind};
use super::error::VkResultExt;
use crate::error::{Error, Result};

/// A pool of timestamps, used in pairs (begin, end) around a pass; each takes two queries (see
/// the module docs).
pub struct TimestampPool {
    raw: vk::QueryPool,
    /// Timestamps (half the queries).
    count: u32,
    period_ns: f64,
    valid_mask: u64,
    device: Arc<Device>,
}

impl TimestampPool {
    /// A pool of `count` timestamps.
    ///
    /// # Errors
    /// [`Error::MissingFeature`] when the compute queue has no timestamps, [`Error::Vulkan`].
    pub fn new(device: &Arc<Device>, count: u32) -> Result<TimestampPool> {
        let bits = device.info.timestamp_valid_bits;
        if bits == 0 {
            return Err(Error::MissingFeature {
                device: device.info.name.clone(),
                feature: "timestamps on the compute queue (timestampValidBits = 0)".into(),
            });
        }
        let pool_info = vk::QueryPoolCreateInfo::default()
            .query_type(vk::QueryType::TIMESTAMP)
            .query_count(2 * count);
        // SAFETY: valid create info.
        let raw =
            unsafe { device.raw.create_query_pool(&pool_info, None) }.call("vkCreateQueryPool")?;
        census::created(Kind::QueryPool);
        device.set_name(raw, "timestamps");
        Ok(TimestampPool {
            raw,
            count,
            period_ns: device.info.timestamp_period,
            valid_mask: if bits >= 64 {
                u64::MAX
            } else {
                (1u64 << bits) - 1
            },
            device: device.clone(),
        })
    }

    /// Records a reset of every query in the pool (must precede the writes, outside passes).
    pub(super) fn cmd_reset(&self, dev: &ash::Device, cmd: vk::CommandBuffer) {
        // SAFETY: `cmd` is recording; the range is the whole pool.
        unsafe { dev.cmd_reset_query_pool(cmd, self.raw, 0, 2 * self.count) };
    }

    /// Records timestamp `index` once all earlier work reached `stage`, and its spare.
    pub(super) fn cmd_write(
        &self,
        dev: &ash::Device,
        cmd: vk::CommandBuffer,
        stage: vk::PipelineStageFlags,
        index: u32,
    ) {
        // SAFETY: `cmd` is recording; `index` < count is the caller's contract, checked here.
        if index < self.count {
            unsafe {
                dev.cmd_write_timestamp(cmd, stage, self.raw, 2 * index);
                // The spare: on lavapipe its flush stamps the one above now (module docs).
                dev.cmd_write_timestamp(
                    cmd,
                    vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                    self.raw,
                    2 * index + 1,
                );
            }
        }
    }

    /// Reads the first `n` timestamps (waiting for them) and returns the `n - 1` intervals
    /// between consecutive ones, in milliseconds, honouring `timestampValidBits` wrap-around.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn read_intervals_ms(&self, n: u32) -> Result<Vec<f64>> {
        let n = n.min(self.count) as usize;
        let mut ticks = vec![0u64; 2 * n];
        // SAFETY: the queries were written by work that the caller waited on; WAIT makes the
        // call block until they are available anyway.
        unsafe {
            self.device.raw.get_query_pool_results(
                self.raw,
                0,
                &mut ticks,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .call("vkGetQueryPoolResults")?;
        let stamps: Vec<u64> = ticks.iter().step_by(2).copied().collect();
        Ok(stamps
            .windows(2)
            .map(|w| {
                let delta = w[1].wrapping_sub(w[0]) & self.valid_mask;
                delta as f64 * self.period_ns / 1e6
            })
            .collect())
    }

    /// The milliseconds from timestamp `from` to timestamp `to` (both written by work the
    /// caller waited on), honouring `timestampValidBits` wrap-around.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn read_interval_ms(&self, from: u32, to: u32) -> Result<f64> {
        let read = |index: u32| -> Result<u64> {
            let mut ticks = [0u64; 1];
            // SAFETY: the query was written by work that the caller waited on; WAIT makes the
            // call block until it is available anyway.
            unsafe {
                self.device.raw.get_query_pool_results(
                    self.raw,
                    2 * index.min(self.count - 1),
                    &mut ticks,
                    vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
                )
            }
            .call("vkGetQueryPoolResults")?;
            Ok(ticks[0])
        };
        let delta = read(to)?.wrapping_sub(read(from)?) & self.valid_mask;
        Ok(delta as f64 * self.period_ns / 1e6)
    }
}

impl Drop for TimestampPool {
    fn drop(&mut self) {
        // SAFETY: results were read after the work finished; nothing pending uses the pool.
        unsafe { self.device.raw.destroy_query_pool(self.raw, None) };
        census::destroyed(Kind::QueryPool);
    }
}
