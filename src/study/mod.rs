//! Step-length studies: methods as scene settings, the sweep over steps, metrics against a
//! ground truth, and the report (CSV, charts, summary); and the benchmark protocol behind
//! `vkvol bench` ([`bench`](mod@bench): scene set, skipping off/on pairs, the sampling ceiling, CSV).
//! Renders through [`crate::render`] and [`crate::reference`]; touches no Vulkan itself.

pub mod bench;
pub mod caps;
pub mod charts;
pub mod method;
pub mod metrics;
pub mod report;
pub mod sweep;
