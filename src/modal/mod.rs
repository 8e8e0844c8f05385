//! Modal analysis and modal derivatives of the fine model (paper §4.1).
//!
//! `FineSystem` holds K0 and M on the free DOFs; `modal_basis` finds the
//! lowest elastic modes of K0 ψ = λ M ψ with one sparse Cholesky of the
//! shifted matrix, skipping rigid motions; `modal_derivatives` solves
//! K0 Φ_jk = −d²f[ψ_j, ψ_k] reusing that factorisation; `deformations` turns
//! modes and derivatives into the weighted, amplitude-scaled training set.

mod analysis;
mod band;
mod canonical;
mod deformations;
mod derivatives;
pub mod eigensolver;
mod factor_free;
mod free_body;
mod projected_cg;
mod rigid;
mod scene;
mod shared_factor;
mod static_responses;

pub use analysis::{
    DEFAULT_MODES, FineSystem, ModalBasis, ModalError, ModalOptions, ModalProfile, modal_basis,
    modal_basis_cancellable, modal_basis_with_factor, modal_basis_with_k0,
};
pub use band::{MAX_BAND_MODES, eigenvalue_of_hz, modal_basis_in_band};
pub use canonical::{DEGENERATE_RELATIVE, canonicalize_clusters, degenerate_clusters};
pub use deformations::{
    DEFAULT_DERIVATIVE_CUTOFF, Deformation, DeformationOptions, Source, cluster_ranges, deformation_set,
    derivative_pairs, eigenvalue_clusters, max_element_strain,
};
pub use derivatives::{ModalDerivative, modal_derivatives, modal_derivatives_cancellable};
pub use factor_free::{MultigridSolver, VCycle, free_body_multigrid, modal_basis_factor_free};
pub use free_body::{Bordered, FreeBody, FreeStiffness, HarmonicPreconditioner, RigidMass, Stiffness};
pub use projected_cg::{Stall, solve_projected, solve_projected_block};
pub use rigid::{expected_rigid_modes, rigid_body_modes, statically_determinate_support};
pub use scene::{
    PARTICIPATION_THRESHOLD, SceneLoad, participation, scene_response, select_by_participation, static_response,
};
pub use shared_factor::{SHARED_FACTOR_MIN_DOFS, SharedFactor, shared_factor};
pub use static_responses::{GravityResponses, gravity_responses};
