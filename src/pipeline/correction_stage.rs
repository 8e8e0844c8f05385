//! The correction as a pipeline stage: from the job and the local fits to
//! the corrected elements (and its report).

use nalgebra::Matrix6;
use rayon::prelude::*;

use super::cache::ShapeModes;
use crate::fem::FemModel;
use crate::fit::{
    CorrectionError, CorrectionOptions, CorrectionProblem, CorrectionReport, Homogenized, ModeProjections,
    SampledGravity, correct, spectrum,
};
use crate::job::{self, CorrectionKind, Job};
use crate::material::ElasticityTensor;
use crate::mesh::{ShapeGradients, TetMesh, shape_gradients};
use crate::modal::{GravityResponses, ModalBasis};
use crate::transfer::{SplitMesh, TransferMap, coarse_vertex_transfer};

/// What the correction needs of the fine model.
pub struct FineReference<'a> {
    pub model: &'a FemModel,
    pub basis: &'a ModalBasis,
    /// The fine modes above `basis`'s for the shape rows alone.
    pub shape_modes: &'a ShapeModes,
    pub gravity: Option<&'a GravityResponses>,
}

/// Runs `job`'s correction (if any) on `homogenized` in place.
pub fn run_correction(
    job: &Job,
    reference: &FineReference,
    coarse: &TetMesh,
    split: Option<&SplitMesh>,
    homogenized: &mut Homogenized,
    progress: &(dyn Fn(&str, f64) + Sync),
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<Option<CorrectionReport>, CorrectionError> {
    let FineReference {
        model: fine,
        basis,
        shape_modes,
        gravity,
    } = *reference;
    let spec = job.method.correction_or_default();
    if spec.kind == CorrectionKind::None {
        return Ok(None);
    }
    let modes = spec.modes.unwrap_or(basis.modes.len()).min(basis.modes.len());
    if modes == 0 {
        return Err(CorrectionError::Invalid("no fine modes to match".into()));
    }
    let shape: Vec<ShapeGradients> = (0..coarse.num_tets())
        .map(|p| shape_gradients(&coarse.tet_points(p)))
        .collect::<Option<_>>()
        .ok_or_else(|| CorrectionError::Invalid("degenerate coarse tet".into()))?;
    let transfer = coarse_vertex_transfer(&fine.mesh, coarse, split);
    let (eigenvalues, sampled) = sampled_fine_modes(basis, shape_modes, &transfer, modes, spec.shape_modes);
    let sampled_gravity = gravity.filter(|_| spec.static_weight > 0.0).map(|g| SampledGravity {
        sampled: g.displacements.iter().map(|u| transfer.apply(u)).collect(),
        compliance: nalgebra::Matrix3::from_fn(|a, b| g.compliance[a][b]),
        projections: mode_projections(fine, coarse, split, &basis.modes[..modes], g, spec.response_weight),
    });
    let densities: Vec<f64> = homogenized.elements.iter().map(|e| e.density).collect();
    let fixed = job::coarse_fixed_vertices(job, coarse);
    let mut tensors: Vec<Matrix6<f64>> = homogenized
        .elements
        .iter()
        .map(|e| ElasticityTensor::from_rows(&e.elasticity).to_mandel())
        .collect();
    let problem = CorrectionProblem {
        mesh: coarse,
        shape: &shape,
        densities: &densities,
        fixed: &fixed,
        fine_eigenvalues: &eigenvalues,
        sampled_modes: &sampled,
        frequency_modes: modes,
        gravity: sampled_gravity.as_ref(),
    };
    let options = CorrectionOptions {
        modes,
        basis: spec.basis,
        regularization: spec.regularization,
        shape_weight: spec.shape_weight,
        static_weight: spec.static_weight,
        response_weight: spec.response_weight,
        max_iterations: spec.max_iterations,
    };
    progress("correction", 0.0);
    let report = match correct(
        &problem,
        &mut tensors,
        &options,
        &|f| progress("correction", f),
        cancelled,
    ) {
        Ok(r) => r,
        Err(e @ CorrectionError::NotApplicable(_)) => {
            homogenized.warnings.push(e.to_string());
            return Ok(None);
        }
        Err(e) => return Err(e),
    };
    homogenized
        .warnings
        .extend(correction_warnings(&report, modes, options.max_iterations));
    progress("correction", 1.0);
    for (e, m) in homogenized.elements.iter_mut().zip(&tensors) {
        let c = ElasticityTensor::from_mandel(m);
        let (min_eigenvalue, condition_number) = spectrum(&c);
        e.elasticity = c.to_rows();
        e.fit.min_eigenvalue = min_eigenvalue;
        e.fit.condition_number = condition_number;
    }
    Ok(Some(report))
}

/// What the correction's report warns of: too few coarse DOFs for every
/// trained mode, the iteration cap, a trained mode still far off.
fn correction_warnings(report: &CorrectionReport, modes: usize, max_iterations: usize) -> Vec<String> {
    let mut warnings = Vec::new();
    if report.trained_modes < modes {
        warnings.push(format!(
            "correction: the coarse model matched {} of the {modes} fine modes (it has too few DOFs for more)",
            report.trained_modes
        ));
    }
    if report.stop.starts_with("iteration cap") {
        warnings.push(format!(
            "correction: stopped at method.correction.max_iterations ({max_iterations}) before it converged \
             (objective {:.3e} from {:.3e}); a larger cap may fit the spectrum closer at more t_h",
            report.objective_final, report.objective_initial
        ));
    } else if let Some(w) = mismatch_warning(report) {
        // (at the cap the cap's warning says what to do)
        warnings.push(w);
    }
    warnings
}

/// A trained mode this far off after the correction (|f_c/f_f − 1|) is
/// worth a warning: issue 12's bound on the bars' worst mode.
const MISMATCH_WARN: f64 = 0.05;

/// The warning for a corrected spectrum still off by more than
/// [`MISMATCH_WARN`] somewhere: what no tensor on this coarse mesh could
/// fix (the correction converged there; the scenes measured so were
/// coarse grids over percolating stiff phases or embedded grids with a
/// few dozen vertices), so the remedy is a finer coarse mesh.
fn mismatch_warning(report: &CorrectionReport) -> Option<String> {
    let (worst, error) = report
        .frequency_error_after
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    (error > MISMATCH_WARN).then(|| {
        format!(
            "correction: trained mode {worst} is still {:.1} % off (mean {:.1} % over {} modes, MAC {:.2}): \
             this coarse mesh cannot follow the fine spectrum closer; a finer coarse grid or method.target would",
            100.0 * error,
            100.0 * report.frequency_error_after.iter().sum::<f64>() / report.frequency_error_after.len() as f64,
            report.frequency_error_after.len(),
            report.mac_after.get(worst).copied().unwrap_or(f64::NAN),
        )
    })
}

/// The fine eigenvalues and modes sampled at the coarse vertices that the
/// correction's rows use: the `modes` with eigenvalue rows, then every fine
/// mode above them up to `shape_modes` for the Rayleigh-quotient rows (the
/// rest of the basis when `modes` is below it, then the shape-only modes;
/// default `modes` alone, as before the shape-only modes existed).
fn sampled_fine_modes(
    basis: &ModalBasis,
    shape_modes: &ShapeModes,
    transfer: &TransferMap,
    modes: usize,
    wanted: Option<usize>,
) -> (Vec<f64>, Vec<Vec<f64>>) {
    let all: Vec<(&f64, &Vec<f64>)> = basis
        .eigenvalues
        .iter()
        .zip(&basis.modes)
        .chain(shape_modes.eigenvalues.iter().zip(&shape_modes.modes))
        .collect();
    let shaped = wanted.unwrap_or(modes).clamp(modes, all.len());
    all[..shaped]
        .par_iter()
        .map(|&(&lambda, m)| (lambda, transfer.apply(m)))
        .unzip()
}

/// The response rows' fine-side data ([`ModeProjections`]): q_k = Pᵀ M_f φ_k
/// with P the coarse mesh's interpolation at the fine vertices, φ_kᵀ M_f u_a
/// and u_aᵀ M_f u_b. Empty when the rows are off (weight 0), so a job
/// without them pays nothing.
fn mode_projections(
    fine: &FemModel,
    coarse: &TetMesh,
    split: Option<&SplitMesh>,
    modes: &[Vec<f64>],
    gravity: &GravityResponses,
    response_weight: f64,
) -> ModeProjections {
    use crate::linalg::dot;
    if response_weight <= 0.0 {
        return ModeProjections {
            mode_loads: Vec::new(),
            fine: Vec::new(),
            gram: nalgebra::Matrix3::zeros(),
        };
    }
    let mass_u: Vec<Vec<f64>> = gravity.displacements.iter().map(|u| fine.mass_times(u)).collect();
    let gram = nalgebra::Matrix3::from_fn(|a, b| dot(&gravity.displacements[a], &mass_u[b]));
    let to_fine = match split {
        Some(s) => s.at_fine_vertices(&fine.mesh),
        None => TransferMap::new(coarse, &fine.mesh.vertices),
    };
    let (mode_loads, projected) = modes
        .iter()
        .map(|phi| {
            let mass_phi = fine.mass_times(phi);
            let fine_k: [f64; 3] = std::array::from_fn(|a| dot(&mass_phi, &gravity.displacements[a]));
            (to_fine.apply_transposed(&mass_phi), fine_k)
        })
        .unzip();
    ModeProjections {
        mode_loads,
        fine: projected,
        gram,
    }
}
