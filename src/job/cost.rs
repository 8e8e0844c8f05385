//! What a job will cost, estimated at submission from its sizes alone
//! (no assembly, no factorisation): fine DOFs and matrix entries, the
//! Cholesky factor's fill, modes and derivative pairs, coarse elements, the
//! result. A server refuses a job whose estimated peak memory is over
//! `--max-job-memory-mb` (`limits::check_memory`).
//!
//! The constants are calibrated against peak RSS of `homogenizer run`
//! (README, "Cost model at submission"): within 0.9-1.25x on the bar grids.

use super::format::{Job, MethodName};
use super::limits::{Limits, coarse_size, estimated_result_bytes};
use super::validate::Problem;

/// The job's sizes and its estimated peak memory.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CostEstimate {
    pub fine_dofs: u64,
    /// Stored entries of K0 (both triangles): 9 per vertex pair sharing a tet.
    pub matrix_entries: u64,
    /// Entries of K0's sparse Cholesky factor (estimated fill).
    pub factor_entries: u64,
    pub modes: u64,
    /// Modal derivatives at most (every pair for `nonlinear-modal`).
    pub derivative_pairs: u64,
    pub coarse_elements: u64,
    pub coarse_dofs: u64,
    pub result_bytes: u64,
    /// Peak resident memory of the run, bytes.
    pub memory_bytes: u64,
}

/// Fill of a sparse Cholesky factor of a tet mesh's stiffness with
/// `dofs` unknowns and `entries` stored entries, as our nested dissection
/// gives it (`fem::ordering`; the shared factorisation's bordered factor,
/// 13 % above K0's own, from 20 000 unknowns on): 9 n^1.4, fitted to the
/// bar grids' symbolic analyses (n = 59 823 / 193 125 / 532 875: 44.8 M /
/// 229.2 M / 939.2 M entries; 43.8 M / 226 M / 939 M estimated). The
/// textbook n^{4/3} of nested dissection on a 3D grid (10 n^{4/3}, used
/// before) fell to half the real fill at 1M tets, so the memory estimate
/// read 9.1 GiB where the run took 9.5. The factor also holds at least the
/// lower triangle.
pub fn factor_entries(dofs: u64, entries: u64) -> u64 {
    const FILL: f64 = 9.0;
    const GROWTH: f64 = 1.4;
    let nd = FILL * (dofs as f64).powf(GROWTH);
    (nd as u64).max(entries / 2)
}

/// Unique edges of a tet list (vertex pairs sharing a tet, a ≠ b).
fn edge_count(tets: &[[usize; 4]]) -> u64 {
    let mut edges: Vec<(usize, usize)> = Vec::with_capacity(6 * tets.len());
    for t in tets {
        for a in 0..4 {
            for b in a + 1..4 {
                edges.push((t[a].min(t[b]), t[a].max(t[b])));
            }
        }
    }
    edges.sort_unstable();
    edges.dedup();
    edges.len() as u64
}

/// Bytes per fine tet of the model, its pattern (48 slots), colouring,
/// overlap and transfer tables (700 while the model kept a 296-byte law
/// per tet; now an index into a table of the distinct laws).
const BYTES_PER_FINE_TET: u64 = 410;
/// Per stored matrix entry: K0, M, the shifted copy that is factored, the
/// row indices, the harmonic system's second set (56 while the fine M
/// kept K0's pattern; now a third of it, its zeros dropped).
const BYTES_PER_MATRIX_ENTRY: u64 = 45;
/// Per factor entry: its value (the supernodal row indices and faer's
/// workspace are small beside it: 4 MiB of workspace at 1M tets).
const BYTES_PER_FACTOR_ENTRY: u64 = 8;
/// Per fine DOF and mode or derivative: the vector, its Lanczos or
/// right-hand-side copy, the fine cache's JSON text (calibrated: 12).
const BYTES_PER_DOF_AND_FIELD: u64 = 12;
/// Per coarse element and unknown of the correction's Jacobian rows
/// (5 copies of 8 bytes), and per coarse element of the fit (the fields'
/// strains and energies, the overlaps).
const BYTES_PER_COARSE_UNKNOWN_ROW: u64 = 40;
const BYTES_PER_COARSE_ELEMENT_AND_FIELD: u64 = 40;
/// The process itself (code, runtime, allocator).
const BASE_BYTES: u64 = 16 << 20;

/// Estimates `job`'s cost (saturating: hostile sizes do not overflow).
pub fn estimate_cost(job: &Job) -> CostEstimate {
    let fine = &job.fine_mesh;
    let nv = fine.vertices.len() as u64;
    let tets = fine.tets.len() as u64;
    let dofs = 3 * nv;
    let matrix_entries = 9u64.saturating_mul(nv.saturating_add(2 * edge_count(&fine.tets)));
    let factor = factor_entries(dofs, matrix_entries);
    let modal = matches!(job.method.name, MethodName::NonlinearModal | MethodName::LinearModal);
    let modes = if modal { job.method.modes as u64 } else { 0 };
    let pairs = if job.method.name == MethodName::NonlinearModal {
        modes.saturating_mul(modes + 1) / 2
    } else {
        0
    };
    let (coarse_elements, coarse_vertices) = coarse_size(job);
    let fields = modes.saturating_add(pairs);
    let correction = job.method.correction_or_default();
    let unknowns = match correction.kind {
        super::CorrectionKind::None => 0,
        _ => match correction.basis {
            crate::fit::CorrectionBasis::Tensor => 21,
            crate::fit::CorrectionBasis::Scale => 1,
        },
    };
    // rows: frequency and shape of each trained mode, shape of each
    // shape-only mode, 12 for the gravity terms
    let shape_only = if modal {
        (job.method.fine_mode_count() as u64).saturating_sub(modes)
    } else {
        0
    };
    let jacobian_rows = 2 * correction.modes.map_or(modes, |m| m as u64) + shape_only + 12;
    let result_bytes = estimated_result_bytes(job);
    let coarse_dofs = coarse_vertices.saturating_mul(3);
    let memory = BASE_BYTES
        .saturating_add(tets.saturating_mul(BYTES_PER_FINE_TET))
        .saturating_add(matrix_entries.saturating_mul(BYTES_PER_MATRIX_ENTRY))
        .saturating_add(factor.saturating_mul(BYTES_PER_FACTOR_ENTRY))
        .saturating_add(
            dofs.saturating_mul(fields.saturating_add(2 * modes + shape_only + 16))
                .saturating_mul(BYTES_PER_DOF_AND_FIELD),
        )
        .saturating_add(
            coarse_elements
                .saturating_mul(unknowns * jacobian_rows)
                .saturating_mul(BYTES_PER_COARSE_UNKNOWN_ROW),
        )
        .saturating_add(
            coarse_elements
                .saturating_mul(fields.max(1))
                .saturating_mul(BYTES_PER_COARSE_ELEMENT_AND_FIELD),
        )
        .saturating_add(result_bytes.saturating_mul(2));
    CostEstimate {
        fine_dofs: dofs,
        matrix_entries,
        factor_entries: factor,
        modes,
        derivative_pairs: pairs,
        coarse_elements,
        coarse_dofs,
        result_bytes,
        memory_bytes: memory,
    }
}

/// The memory bound: the estimate (with the sizes it comes from) and the limit.
pub fn check_memory(job: &Job, limits: &Limits) -> Option<Problem> {
    let cost = estimate_cost(job);
    const MIB: u64 = 1 << 20;
    (cost.memory_bytes > limits.max_memory_bytes).then(|| Problem {
        field: "job".into(),
        message: format!(
            "the run would need about {} MiB of memory ({} fine DOFs, {} matrix and about {} Cholesky factor entries, \
             {} modes, {} derivative pairs, {} coarse elements, a result of about {} MiB); \
             this server runs jobs of at most {} MiB (--max-job-memory-mb): use fewer elements or modes",
            cost.memory_bytes.div_ceil(MIB),
            cost.fine_dofs,
            cost.matrix_entries,
            cost.factor_entries,
            cost.modes,
            cost.derivative_pairs,
            cost.coarse_elements,
            cost.result_bytes.div_ceil(MIB),
            limits.max_memory_bytes / MIB
        ),
    })
}
