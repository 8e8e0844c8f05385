//! Accuracy is measured, not claimed: the coarse model against the fine
//! one on the metrics of BENCHMARKS.md.

pub mod bench;
mod frequencies;
pub mod metrics;
pub mod plot;
mod simulation;
pub mod sweep;

pub use simulation::{Recorded, simulate_case};

pub use crate::simulate::coarse_model;
pub use frequencies::{FREQUENCY_MODES, FrequencyPair, FrequencyReport, fine_reference, frequency_report};
