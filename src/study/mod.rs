//! Step-length studies: metrics against ground truth (sweeps, CSV and charts follow in issue 5).

pub mod metrics;
