//! # homogenizer
//!
//! Turns a fine, heterogeneous tetrahedral StVK model into a coarse one with
//! one anisotropic StVK elasticity tensor per coarse element (the method of
//! `../shared/paper/nonlinear-homogenization.txt`, with the extensions of
//! DESIGN.md).
//!
//! # Layout
//!
//! Numerics (never import from `cli`):
//! - [`mesh`]: the tet mesh type, the benchmark grid, geometry helpers.
//! - [`material`]: isotropic and anisotropic StVK, Voigt conventions.
//! - [`fem`]: element kernels, sparse assembly over free DOFs, the FE model.
//! - [`modal`]: modal analysis (sparse shift-invert Lanczos), modal
//!   derivatives, the weighted training deformations.
//! - [`transfer`]: point location, interpolation/extrapolation of fine
//!   displacements to coarse nodes, exact fine/coarse overlap volumes.
//! - [`fit`]: per-element constrained fits of C, the baselines, densities.
//! - [`simulate`]: static equilibrium (load stepping, held vertices) and
//!   backward-Euler dynamics of fine and coarse models, for validation.
//! - [`validate`]: coarse against fine: frequency errors (MAC-paired),
//!   static and trajectory errors.
//! - [`fd`]: finite-difference checks used by tests (library code so every
//!   test shares one implementation).
//!
//! Files:
//! - [`formats`]: mesh import (Vega `.veg`/`.bou`, Gmsh `.msh`, TetGen) and
//!   export (`.vtu` for ParaView), errors with file and line.
//!
//! Jobs and scenes:
//! - [`job`]: the JSON job format (version 1), its validation, and the
//!   conversion of a valid job into FE models.
//! - [`scenes`]: the built-in benchmark scenes of BENCHMARKS.md.
//!
//! - [`pipeline`]: the stages in order; the one entry point of every front end.
//!
//! Front ends:
//! - [`cli`]: the `homogenizer` command line (thin; calls the library).
//! - [`service`]: the HTTP job service (`homogenizer serve`); its own module
//!   tree, which the numerics never import.

pub mod cli;
pub mod fd;
pub mod fem;
pub mod fit;
pub mod formats;
pub mod job;
pub mod material;
pub mod mesh;
pub mod modal;
pub mod pipeline;
pub mod scenes;
pub mod service;
pub mod simulate;
pub mod transfer;
pub mod validate;
