//! The per-element fit of paper §4.3 and the baselines: for every coarse
//! element an anisotropic StVK tensor C and a density.
//!
//! `samples` builds each element's weighted normal equations from the
//! training deformations; `element_fit` solves one element under the job's
//! constraint (`solve`); `average` and `kharevych` are the baselines;
//! `homogenize` runs the whole stage in parallel over elements.

mod average;
mod bounds;
mod coarse_spectrum;
mod correction;
mod design;
mod element_fit;
mod homogenize;
mod kharevych;
mod options;
mod prior;
mod samples;
pub mod solve;

pub use average::{ElementAverage, SPD_FLOOR_RELATIVE, VOID_FRACTION, element_averages};
pub use bounds::{STIFFNESS_WARNING_FACTOR, TensorBounds, tensor_bounds};
pub use coarse_spectrum::pair_by_mac;
pub use correction::{
    CorrectionBasis, CorrectionError, CorrectionOptions, CorrectionProblem, CorrectionReport,
    DEFAULT_CORRECTION_ITERATIONS, DEFAULT_REGULARIZATION, DEFAULT_RESPONSE_WEIGHT, ModeProjections, SampledGravity,
    correct,
};
pub use design::energy_row;
pub use element_fit::{FitReport, TIKHONOV_RELATIVE, fit_element, spectrum};
pub use homogenize::{
    CoarseElement, FineFields, HomogenizeError, HomogenizeTimings, Homogenized, VOID_SCALE, homogenize,
    homogenize_with_fields,
};
pub use kharevych::{harmonic_displacements, harmonic_displacements_with, kharevych_tensors};
pub use options::{Constraint, FitOptions, MethodName, Prior, Weighting};
pub use samples::{NormalEquations, TrainingField, normal_equations};
