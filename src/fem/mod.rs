//! Finite elements on linear tets for StVK materials.
//!
//! `element` holds the per-tet kernels (energy, forces, 12x12 tangent, the
//! second directional derivative of the forces); `FemModel` owns the rest
//! geometry and the laws of a mesh and evaluates global quantities;
//! `assembly` builds a sparse pattern once (over the free DOFs of a
//! `DofMap`) and refills its values in parallel.
//!
//! Sign convention: internal force f = +dW/du, so M a + f(u) = f_ext.

mod assembly;
mod cholesky;
mod compact;
mod dofs;
pub mod element;
mod leading;
mod model;
mod multigrid;
mod narrow;
pub mod ordering;
mod pcg;
mod supernodal;
mod supernodal_llt;

pub use assembly::{
    PatternMismatch, SparsePattern, SymmetricSparse, subtract_scaled_subset, sym_matvec, without_zeros,
};
pub use cholesky::{
    BlockSolve, CholeskyError, CholeskySymbolic, PermutedLower, SolveStats, SparseCholesky, SymbolicProfile,
    memory_note, release_free_memory,
};
pub use dofs::DofMap;
pub use model::{FemError, FemModel, deformed_positions};
pub use multigrid::{Multigrid, MultigridError, gather};
pub use narrow::{NarrowSparse, narrow, narrow_matvec, widen};
pub use ordering::FillOrdering;
pub use pcg::{BlockPcgReport, block_pcg};
