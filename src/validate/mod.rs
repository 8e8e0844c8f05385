//! Accuracy is measured, not claimed: the coarse model against the fine
//! one on the metrics of BENCHMARKS.md.

mod frequencies;
pub mod metrics;

pub use frequencies::{
    FREQUENCY_MODES, FrequencyPair, FrequencyReport, coarse_model, fine_reference, frequency_report,
};
