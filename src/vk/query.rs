//! Timestamp queries: GPU durations of recorded work.

use std::sync::Arc;

use ash::vk;

use super::Device;
use super::census::{self, Kind};
use crate::error::{Error, Result, VkResultExt};

/// A pool of timestamp queries, used in pairs (begin, end) around a pass.
pub struct TimestampPool {
    raw: vk::QueryPool,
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
            .query_count(count);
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
    pub fn cmd_reset(&self, dev: &ash::Device, cmd: vk::CommandBuffer) {
        // SAFETY: `cmd` is recording; the range is the whole pool.
        unsafe { dev.cmd_reset_query_pool(cmd, self.raw, 0, self.count) };
    }

    /// Records a timestamp into query `index` once all earlier work reached `stage`.
    pub fn cmd_write(
        &self,
        dev: &ash::Device,
        cmd: vk::CommandBuffer,
        stage: vk::PipelineStageFlags,
        index: u32,
    ) {
        // SAFETY: `cmd` is recording; `index` < count is the caller's contract, checked here.
        if index < self.count {
            unsafe { dev.cmd_write_timestamp(cmd, stage, self.raw, index) };
        }
    }

    /// Reads the first `n` timestamps (waiting for them) and returns the `n - 1` intervals
    /// between consecutive ones, in milliseconds, honouring `timestampValidBits` wrap-around.
    ///
    /// # Errors
    /// [`Error::Vulkan`].
    pub fn read_intervals_ms(&self, n: u32) -> Result<Vec<f64>> {
        let n = n.min(self.count) as usize;
        let mut ticks = vec![0u64; n];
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
        Ok(ticks
            .windows(2)
            .map(|w| {
                let delta = w[1].wrapping_sub(w[0]) & self.valid_mask;
                delta as f64 * self.period_ns / 1e6
            })
            .collect())
    }
}

impl Drop for TimestampPool {
    fn drop(&mut self) {
        // SAFETY: results were read after the work finished; nothing pending uses the pool.
        unsafe { self.device.raw.destroy_query_pool(self.raw, None) };
        census::destroyed(Kind::QueryPool);
    }
}
