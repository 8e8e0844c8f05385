//! Accuracy is measured, not claimed: the coarse model against the fine
//! one on the metrics of BENCHMARKS.md.

pub mod bench;
pub mod fidelity;
mod frequencies;
pub mod generalisation;
pub mod horizon;
mod linear_static;
mod locator;
pub mod metrics;
pub mod plan;
pub mod plot;
mod simulation;
pub mod sweep;
pub mod variants;

pub use locator::CoarseLocator;
pub use simulation::{Recorded, simulate_case};

pub use crate::result::coarse_model;
pub use frequencies::{
    COARSE_MODES_PER_FINE, FREQUENCY_MODES, FrequencyPair, FrequencyReport, RELIABLE_MAC, fine_reference,
    frequency_report,
};
