//! # homogenizer
//!
//! Turns a fine, heterogeneous tetrahedral StVK model into a coarse one with
//! one anisotropic StVK elasticity tensor per coarse element (the method of
//! `../shared/paper/nonlinear-homogenization.txt`, with the extensions of
//! DESIGN.md).
//!
//! # Layout
//!
//! Layers from the bottom up; a module uses only modules below it
//! (`tests/layers.rs` checks it, and that no modules use each other at any
//! depth).
//!
//! Numerics (never see the job format, the CLI or the service):
//! - [`linalg`]: the dot/norm the iterative solvers share; [`rng`]: the
//!   one seeded random-number generator (scenes and tests).
//! - [`mesh`]: the tet mesh type, the benchmark grid, geometry helpers.
//! - [`material`]: isotropic and anisotropic StVK, Voigt conventions.
//! - [`fd`]: finite-difference checks used by tests (library code so every
//!   test shares one implementation).
//! - [`fem`]: element kernels, sparse assembly over free DOFs, the FE model.
//! - [`modal`]: modal analysis (sparse shift-invert Lanczos), modal
//!   derivatives, the weighted training deformations; owns its defaults.
//! - [`transfer`]: point location, interpolation/extrapolation of fine
//!   displacements to coarse nodes, exact fine/coarse overlap volumes.
//! - [`simulate`]: static equilibrium (load stepping, held vertices) and
//!   backward-Euler dynamics of fine and coarse models, for validation.
//! - [`fit`]: per-element constrained fits of C under its own
//!   [`fit::FitOptions`], the baselines, densities, the global correction.
//!
//! Files, jobs, results:
//! - [`formats`]: mesh import (Vega `.veg`/`.bou`, Gmsh `.msh`, TetGen) and
//!   export (`.vtu` for ParaView), errors with file and line.
//! - [`job`]: the JSON job format (version 1), the one intake
//!   ([`job::load_job`] -> [`job::ValidJob`]), validation, and the
//!   conversion of a valid job into FE models and fit options.
//! - [`result`]: the result schema and the coarse FE model of a result.
//! - [`scenes`]: the built-in benchmark scenes of BENCHMARKS.md.
//!
//! - [`pipeline`]: the stages in order; [`pipeline::run`] is the one
//!   compute entry of every front end.
//! - [`accuracy`]: coarse against fine: frequency errors (MAC-paired),
//!   static and trajectory errors, the bench, sweep and fidelity tables.
//!
//! Front ends:
//! - [`cli`]: the `homogenizer` command line (thin; calls the library).
//! - `service`: the HTTP job service (`homogenizer serve`), behind the
//!   default cargo feature `service`; the numerics never import it.
//! - [`fuzz_targets`]: every parser's entry point for the fuzzer (`fuzz/`)
//!   and for the corpus replay in `cargo test` (the list query's only with
//!   the `service` feature).

pub mod accuracy;
pub mod cli;
pub mod fd;
pub mod fem;
pub mod fit;
pub mod formats;
pub mod fuzz_targets;
pub mod job;
pub mod linalg;
pub mod material;
pub mod mesh;
pub mod modal;
pub mod pipeline;
pub mod result;
pub mod rng;
pub mod scenes;
#[cfg(feature = "service")]
pub mod service;
pub mod simulate;
pub mod transfer;
