//! The benchmark scenes, as complete jobs (each with a `validation` load
//! case). `bars`: the three scenes of BENCHMARKS.md. The others are the
//! held-out scenes of issue 12 the method is never tuned on: tilted layers,
//! random inclusions, stiffness and density contrast families, and Vega's
//! real meshes with embedded coarse grids. `catalog` names them all.

mod bars;
pub mod catalog;
pub mod inclusions;
pub mod layered;
pub mod probes;
pub mod slotted;
pub mod spec;
pub mod vega;

pub use bars::*;
pub use catalog::SCENE_NAMES;
pub use spec::{SceneError, parse_cells, scene_job};
