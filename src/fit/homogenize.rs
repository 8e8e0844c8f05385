//! Every coarse element's tensor and density, for each `method.name`.

use std::time::Instant;

use nalgebra::Matrix6;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::average::{ElementAverage, element_averages};
use super::element_fit::{FitReport, fit_element, spectrum};
use super::kharevych::{harmonic_displacements, harmonic_energies, kharevych_tensors, matched_tensors};
use super::options::{Constraint, FitOptions, MethodName, Prior, Weighting};
use super::prior::{clipped_to_voigt, within_voigt};
use super::samples::{TrainingField, add_harmonic_rows, normal_equations};
use super::solve::FitError;
use crate::fem::FemModel;
use crate::material::ElasticityTensor;
use crate::mesh::{ShapeGradients, TetMesh, shape_gradients};
use crate::modal::{DeformationOptions, ModalBasis, ModalDerivative, ModalError, Source, deformation_set};
use crate::transfer::{OverlapTable, SplitMesh, TransferMap, coarse_vertex_transfer, overlap_volumes_cancellable};

/// Void elements get this fraction of the mean stiffness and density, so
/// the coarse model stays well posed (no zero-mass node) but carries nothing.
pub const VOID_SCALE: f64 = 1e-6;

#[derive(Debug, thiserror::Error)]
pub enum HomogenizeError {
    #[error("coarse mesh: tet {element} is degenerate")]
    DegenerateCoarse { element: usize },
    #[error("fit of coarse element {element}: {source}")]
    Fit { element: usize, source: FitError },
    #[error(transparent)]
    Modal(#[from] ModalError),
    #[error("{0} needs the modal basis, which was not computed")]
    MissingBasis(&'static str),
    #[error("cancelled during {stage}")]
    Cancelled { stage: &'static str },
}

/// One coarse element of a result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoarseElement {
    /// Full symmetric 6x6, Voigt [xx, yy, zz, yz, xz, xy], engineering shear.
    pub elasticity: [[f64; 6]; 6],
    pub density: f64,
    pub fit: FitReport,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct HomogenizeTimings {
    pub transfer: f64,
    pub overlaps: f64,
    pub fit: f64,
}

pub struct Homogenized {
    pub elements: Vec<CoarseElement>,
    pub warnings: Vec<String>,
    pub timings: HomogenizeTimings,
    /// Training deformations used (0 for `average` / `kharevych`).
    pub deformations: usize,
    /// Fine/coarse overlap volumes and the coarse volumes (for the bounds
    /// report after any correction).
    pub overlaps: OverlapTable,
    pub coarse_volumes: Vec<f64>,
}

/// Homogenizes `fine` onto `coarse`. `modal` is needed by the modal methods;
/// `harmonic` is KMOD09's six harmonic displacements of `fine` when the
/// caller already has them ([`harmonic_displacements`]; the pipeline
/// computes them beside the modal analysis), else they are computed here
/// when `method` needs them.
pub fn homogenize(
    fine: &FemModel,
    coarse: &TetMesh,
    method: &FitOptions,
    modal: Option<(&ModalBasis, &[ModalDerivative])>,
    harmonic: Option<&[Vec<f64>]>,
    progress: &(dyn Fn(&str, f64) + Sync),
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<Homogenized, HomogenizeError> {
    let fields = FineFields {
        modal,
        harmonic,
        extra: &[],
    };
    homogenize_with_fields(fine, coarse, None, method, &fields, progress, cancelled)
}

/// What the fine stages give the fits: the modal basis and derivatives
/// (the modal methods), KMOD09's harmonic displacements when already
/// solved (else solved by the fit when needed), and further training
/// fields (full-DOF displacements, e.g. a scene's static response), each
/// used like a mode: at every strain level, at +α and −α, weight 1.
#[derive(Clone, Copy, Default)]
pub struct FineFields<'a> {
    pub modal: Option<(&'a ModalBasis, &'a [ModalDerivative])>,
    pub harmonic: Option<&'a [Vec<f64>]>,
    pub extra: &'a [&'a [f64]],
}

/// [`homogenize`] with every field the fine stages produced, on `coarse`
/// or, given its virtual nodes (`split`, whose mesh `coarse` must be), on
/// their overlaps and transfer.
pub fn homogenize_with_fields(
    fine: &FemModel,
    coarse: &TetMesh,
    split: Option<&SplitMesh>,
    method: &FitOptions,
    fields: &FineFields,
    progress: &(dyn Fn(&str, f64) + Sync),
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<Homogenized, HomogenizeError> {
    let check = |stage: &'static str| {
        if cancelled() {
            Err(HomogenizeError::Cancelled { stage })
        } else {
            Ok(())
        }
    };
    let coarse_shape: Vec<ShapeGradients> = (0..coarse.num_tets())
        .map(|p| shape_gradients(&coarse.tet_points(p)).ok_or(HomogenizeError::DegenerateCoarse { element: p }))
        .collect::<Result<_, _>>()?;
    let mut timings = HomogenizeTimings::default();
    let mut warnings = Vec::new();

    progress("overlaps", 0.0);
    let t = Instant::now();
    let overlaps = match split {
        Some(s) => s.overlaps.clone(),
        None => overlap_volumes_cancellable(&fine.mesh, coarse, cancelled)
            .ok_or(HomogenizeError::Cancelled { stage: "overlaps" })?,
    };
    timings.overlaps = t.elapsed().as_secs_f64();
    progress("transfer", 0.0);
    let t = Instant::now();
    let transfer = coarse_vertex_transfer(&fine.mesh, coarse, split);
    timings.transfer = t.elapsed().as_secs_f64();
    if transfer.outside_count() > 0 {
        warnings.push(format!(
            "{} coarse vertices lie outside the fine mesh: their displacements are extrapolated from the nearest fine element",
            transfer.outside_count()
        ));
    }

    let volumes: Vec<f64> = coarse_shape.iter().map(|s| s.volume).collect();
    let averages = element_averages(fine, &volumes, &overlaps);
    let t = Instant::now();
    check("transfer")?;
    progress("fit", 0.0);
    let stage = FitStage {
        fine,
        coarse,
        coarse_shape: &coarse_shape,
        overlaps: &overlaps,
        transfer: &transfer,
        averages: &averages,
        cancelled,
        harmonic: fields.harmonic,
    };
    let (tensors, reports, deformations) = match method.name {
        MethodName::Average => average_fits(&averages)?,
        MethodName::Kharevych => kharevych_fits(&stage, &mut warnings)?,
        MethodName::NonlinearModal | MethodName::LinearModal => modal_fits(
            &stage,
            method,
            fields.modal,
            fields.extra,
            &mut warnings,
            progress,
            &check,
        )?,
    };
    progress("fit", 1.0);
    timings.fit = t.elapsed().as_secs_f64();

    let elements = finish_elements(&averages, tensors, reports, &mut warnings);
    Ok(Homogenized {
        elements,
        warnings,
        timings,
        deformations,
        overlaps,
        coarse_volumes: volumes,
    })
}

/// What every method's fits read: the models, the coarse geometry, the
/// overlaps, the transfer and the volume averages.
struct FitStage<'a> {
    fine: &'a FemModel,
    coarse: &'a TetMesh,
    coarse_shape: &'a [ShapeGradients],
    overlaps: &'a OverlapTable,
    transfer: &'a TransferMap,
    averages: &'a [ElementAverage],
    /// The caller's cancel flag, polled inside the harmonic solves and the
    /// normal equations.
    cancelled: &'a (dyn Fn() -> bool + Sync),
    /// Precomputed harmonic displacements, if any.
    harmonic: Option<&'a [Vec<f64>]>,
}

impl FitStage<'_> {
    /// The six harmonic displacements: the precomputed ones, else solved
    /// (polling the cancel flag).
    fn harmonic_displacements(&self) -> Result<std::borrow::Cow<'_, [Vec<f64>]>, ModalError> {
        match self.harmonic {
            Some(u) => Ok(std::borrow::Cow::Borrowed(u)),
            None => harmonic_displacements(self.fine, self.cancelled).map(std::borrow::Cow::Owned),
        }
    }
}

/// Every element's tensor and report, and the training deformations used.
type Fits = (Vec<ElasticityTensor>, Vec<FitReport>, usize);

/// `average`: the volume-weighted fine tensors.
fn average_fits(averages: &[ElementAverage]) -> Result<Fits, HomogenizeError> {
    let reports = averages.iter().map(|a| average_report(a, "average")).collect();
    Ok((averages.iter().map(|a| a.tensor).collect(), reports, 0))
}

/// `kharevych`: KMOD09's exactly matched tensors, the average where they
/// fail or the element is void.
fn kharevych_fits(s: &FitStage, warnings: &mut Vec<String>) -> Result<Fits, HomogenizeError> {
    let harmonic = s.harmonic_displacements().map_err(in_fit)?;
    let matched = kharevych_tensors(
        s.fine,
        s.coarse_shape,
        &s.coarse.tets,
        s.overlaps,
        s.transfer,
        &harmonic,
    );
    let mut tensors = Vec::with_capacity(matched.len());
    let mut reports = Vec::with_capacity(matched.len());
    for (p, (m, avg)) in matched.into_iter().zip(s.averages).enumerate() {
        match m {
            Ok(c) if !avg.is_void() => {
                reports.push(average_report_of(&c, "kharevych"));
                tensors.push(c);
            }
            Ok(_) => {
                reports.push(average_report(avg, "average"));
                tensors.push(avg.tensor);
            }
            Err(reason) => {
                warnings.push(format!(
                    "coarse element {p}: kharevych fell back to the average: {reason}"
                ));
                reports.push(average_report(avg, "average"));
                tensors.push(avg.tensor);
            }
        }
    }
    Ok((tensors, reports, 0))
}

/// The modal methods: every element's constrained fit to the training
/// deformations (and the harmonic equations), in parallel.
fn modal_fits(
    s: &FitStage,
    method: &FitOptions,
    modal: Option<(&ModalBasis, &[ModalDerivative])>,
    extra_fields: &[&[f64]],
    warnings: &mut Vec<String>,
    progress: &(dyn Fn(&str, f64) + Sync),
    check: &(dyn Fn(&'static str) -> Result<(), HomogenizeError> + Sync),
) -> Result<Fits, HomogenizeError> {
    let (basis, derivatives) = modal.ok_or(HomogenizeError::MissingBasis("a modal method"))?;
    let derivatives: &[ModalDerivative] = if method.name == MethodName::LinearModal {
        &[]
    } else {
        derivatives
    };
    let harmonic = harmonic_equations(s, method, warnings)?;
    let priors = priors(s, harmonic.as_deref(), method.prior, warnings);
    let mut fields = training_fields(s.fine, basis, derivatives, method);
    fields.extend(extra_training_fields(s.fine, extra_fields, method));
    let count = fields.iter().map(|f| f.samples.len()).sum();
    let mut ne = normal_equations(
        s.fine,
        s.coarse_shape,
        &s.coarse.tets,
        s.overlaps,
        s.transfer,
        &fields,
        s.cancelled,
    )
    .ok_or(HomogenizeError::Cancelled { stage: "fit" })?;
    if let (Some(energies), true) = (&harmonic, method.harmonic_weight > 0.0) {
        for (n, (ec, b)) in ne.iter_mut().zip(energies) {
            add_harmonic_rows(n, ec, b, method.harmonic_weight);
        }
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let paper_fallbacks = std::sync::Mutex::new(Vec::new());
    let n = ne.len();
    // once a cancel is seen, the elements left return at once without
    // asking again (the collect below does not stop early)
    let stopped = std::sync::atomic::AtomicBool::new(false);
    let fitted: Vec<Result<(ElasticityTensor, FitReport), HomogenizeError>> = ne
        .par_iter()
        .zip(s.averages.par_iter().zip(&priors))
        .enumerate()
        .map(|(p, (ne, (avg, prior)))| {
            if stopped.load(std::sync::atomic::Ordering::Relaxed) {
                return Err(HomogenizeError::Cancelled { stage: "fit" });
            }
            if let Err(e) = check("fit") {
                stopped.store(true, std::sync::atomic::Ordering::Relaxed);
                return Err(e);
            }
            let out = if avg.is_void() {
                Ok((avg.tensor, average_report(avg, "void")))
            } else {
                match fit_element(ne, prior, avg.spd_floor(), method.constraint, method.tikhonov) {
                    // SLSQP on the paper's constraints does not always
                    // converge (one strain level, eq. 3 weights): such
                    // an element is fitted under `spd` and counted
                    Err(_) if method.constraint == Constraint::Paper => {
                        paper_fallbacks.lock().expect("no panics while held").push(p);
                        fit_element(ne, prior, avg.spd_floor(), Constraint::Spd, method.tikhonov)
                    }
                    r => r,
                }
                .map_err(|source| HomogenizeError::Fit { element: p, source })
            };
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if k.is_multiple_of(64) {
                progress("fit", k as f64 / n as f64);
            }
            out
        })
        .collect();
    let mut fallbacks = paper_fallbacks.into_inner().expect("no panics while held");
    if !fallbacks.is_empty() {
        fallbacks.sort_unstable();
        warnings.push(format!(
            "{} coarse elements: SLSQP on the paper's constraints did not converge; fitted under spd instead (first: {:?})",
            fallbacks.len(),
            &fallbacks[..fallbacks.len().min(10)]
        ));
    }
    let mut tensors = Vec::with_capacity(n);
    let mut reports = Vec::with_capacity(n);
    for r in fitted {
        let (c, rep) = r?;
        tensors.push(c);
        reports.push(rep);
    }
    Ok((tensors, reports, count))
}

/// One element's harmonic energy equations as (A, B) blocks.
type HarmonicEquations = (Matrix6<f64>, Matrix6<f64>);

/// Each element's 21 bilinear energy equations of KMOD09's six harmonic
/// fields (as (A, B) blocks), when the prior or the fit uses them; a
/// cancel seen in their solves is the fit stage's.
fn harmonic_equations(
    s: &FitStage,
    method: &FitOptions,
    warnings: &mut Vec<String>,
) -> Result<Option<Vec<HarmonicEquations>>, HomogenizeError> {
    if method.prior == Prior::Harmonic || method.harmonic_weight > 0.0 {
        Ok(match s.harmonic_displacements() {
            Err(ModalError::Cancelled) => return Err(HomogenizeError::Cancelled { stage: "fit" }),
            Ok(u) => Some(harmonic_energies(
                s.fine,
                s.coarse_shape,
                &s.coarse.tets,
                s.overlaps,
                s.transfer,
                &u,
            )),
            Err(e) => {
                warnings.push(format!(
                    "harmonic fields unavailable ({e}): the fits use the modal fields and the average prior only"
                ));
                None
            }
        })
    } else {
        Ok(None)
    }
}

/// A cancel seen in the fit's solves is a cancel of the fit stage.
fn in_fit(e: ModalError) -> HomogenizeError {
    match e {
        ModalError::Cancelled => HomogenizeError::Cancelled { stage: "fit" },
        e => e.into(),
    }
}

/// The tensor each element's fit is pulled toward.
fn priors(
    s: &FitStage,
    harmonic: Option<&[HarmonicEquations]>,
    prior: Prior,
    warnings: &mut Vec<String>,
) -> Vec<ElasticityTensor> {
    match (harmonic, prior) {
        (Some(energies), Prior::Harmonic) => {
            let (priors, refused) = bounded_priors(matched_tensors(energies), s.averages);
            if refused > 0 {
                warnings.push(format!(
                    "{refused} coarse elements: the harmonic tensor is not bounded by the volume average (partly empty or ill-conditioned); their fits are pulled toward it clipped to the average's bound"
                ));
            }
            priors
        }
        _ => s.averages.iter().map(|a| a.tensor).collect(),
    }
}

/// The harmonic (KMOD09) tensor of each element where it is SPD and within
/// `HARMONIC_PRIOR_BOUND` of the Voigt average (the exact effective tensor
/// never exceeds it), else that tensor clipped into the bound
/// ([`clipped_to_voigt`]; the average only where it cannot be formed); and
/// how many were out of the bound. Clipped rather than replaced: at
/// contrast 1e4 two thirds of bar-swing's elements are out of it, and the
/// average's stiff directions left the correction at its iteration cap
/// (`fidelity --no-statics`, 11 scenes, 2026-12-23: contrast-10000 freq_err
/// 0.97 / 1.74 -> 0.39 / 0.55 %, contrast-1000 0.89 / 1.30 -> 0.42 / 0.58,
/// layers (1, 1, 1) at contrast 1e4, ν 0.49, jittered 6.2 / 8.6 -> 3.1 /
/// 5.2, no scene worse by more than 0.01 points).
/// Partly-empty coarse elements are where KMOD09 goes wrong (1e6 x the
/// average on Vega's turtle): coarse strains of the harmonic fields there
/// are mostly extrapolated.
fn bounded_priors(
    matched: Vec<Result<ElasticityTensor, String>>,
    averages: &[ElementAverage],
) -> (Vec<ElasticityTensor>, usize) {
    let mut refused = 0;
    let priors = matched
        .into_iter()
        .zip(averages)
        .map(|(m, avg)| {
            if avg.is_void() {
                return avg.tensor;
            }
            match m {
                Ok(c) if within_voigt(&c, &avg.tensor, avg.spd_floor()) => c,
                Ok(c) => {
                    refused += 1;
                    clipped_to_voigt(&c, &avg.tensor, avg.spd_floor()).unwrap_or(avg.tensor)
                }
                _ => {
                    refused += 1;
                    avg.tensor
                }
            }
        })
        .collect();
    (priors, refused)
}

/// Void treatment and the result records.
fn finish_elements(
    averages: &[ElementAverage],
    tensors: Vec<ElasticityTensor>,
    reports: Vec<FitReport>,
    warnings: &mut Vec<String>,
) -> Vec<CoarseElement> {
    let solid: Vec<usize> = (0..averages.len()).filter(|&p| !averages[p].is_void()).collect();
    let mean_c = solid
        .iter()
        .map(|&p| averages[p].tensor.0 / averages[p].covered)
        .sum::<nalgebra::Matrix6<f64>>()
        / solid.len().max(1) as f64;
    let mean_rho = solid
        .iter()
        .map(|&p| averages[p].density / averages[p].covered)
        .sum::<f64>()
        / solid.len().max(1) as f64;
    let voids: Vec<usize> = (0..averages.len()).filter(|&p| averages[p].is_void()).collect();
    if !voids.is_empty() {
        warnings.push(format!(
            "{} coarse elements overlap no fine material (first: {:?}); they get {VOID_SCALE:e} of the mean stiffness and density",
            voids.len(),
            &voids[..voids.len().min(10)]
        ));
    }
    tensors
        .into_iter()
        .zip(reports)
        .enumerate()
        .map(|(p, (c, mut fit))| {
            let (c, density) = if averages[p].is_void() {
                let c = ElasticityTensor(mean_c * VOID_SCALE);
                fit = average_report_of(&c, "void");
                (c, mean_rho * VOID_SCALE)
            } else {
                (c, averages[p].density)
            };
            CoarseElement {
                elasticity: c.to_rows(),
                density,
                fit,
            }
        })
        .collect()
}

fn average_report(avg: &ElementAverage, method: &str) -> FitReport {
    average_report_of(&avg.tensor, method)
}

fn average_report_of(c: &ElasticityTensor, method: &str) -> FitReport {
    let (min_eigenvalue, condition_number) = spectrum(c);
    FitReport {
        relative_residual: None,
        prior_relative_residual: None,
        design_rank: 0,
        design_condition: None,
        min_eigenvalue,
        condition_number,
        constraint_active: false,
        tikhonov_weight: 0.0,
        eigenvalue_floor: 0.0,
        samples: 0,
        method: method.to_string(),
    }
}

/// Further fields at every strain level, ±α, with the weight of the first
/// mode (1, divided by level⁴ like every sample).
fn extra_training_fields<'a>(fine: &FemModel, extra: &[&'a [f64]], method: &FitOptions) -> Vec<TrainingField<'a>> {
    extra
        .iter()
        .filter_map(|&u| {
            let strain = crate::modal::max_element_strain(fine, u);
            (strain > 0.0 && strain.is_finite()).then(|| TrainingField {
                fine: u,
                samples: method
                    .strain_levels
                    .iter()
                    .flat_map(|&level| [1.0, -1.0].map(|sign| (sign * level / strain, 1.0 / level.powi(4))))
                    .collect(),
            })
        })
        .collect()
}

/// Modes and derivatives with their amplitudes and weights: paper eq. 3 or
/// uniform, divided by level⁴ so that residuals are relative to level².
fn training_fields<'a>(
    fine: &FemModel,
    basis: &'a ModalBasis,
    derivatives: &'a [ModalDerivative],
    method: &FitOptions,
) -> Vec<TrainingField<'a>> {
    let derivative_fields: Vec<((usize, usize), &[f64])> =
        derivatives.iter().map(|d| (d.pair, d.vector.as_slice())).collect();
    let options = DeformationOptions {
        strain_levels: method.strain_levels.clone(),
        derivative_cutoff: method.derivative_cutoff,
    };
    let set = deformation_set(fine, &basis.eigenvalues, &basis.modes, &derivative_fields, &options);
    let mut fields: Vec<TrainingField> = basis
        .modes
        .iter()
        .map(|m| TrainingField {
            fine: m.as_slice(),
            samples: Vec::new(),
        })
        .chain(derivatives.iter().map(|d| TrainingField {
            fine: d.vector.as_slice(),
            samples: Vec::new(),
        }))
        .collect();
    let r = basis.modes.len();
    for d in set {
        let index = match d.source {
            Source::Mode(j) => j,
            Source::Derivative(j, k) => {
                r + derivatives
                    .iter()
                    .position(|x| x.pair == (j, k))
                    .expect("derivative in the set")
            }
        };
        let w = match method.weighting {
            Weighting::Paper => d.weight,
            Weighting::Uniform => 1.0,
        } / d.strain_level.powi(4);
        fields[index].samples.push((d.amplitude, w));
    }
    fields
}
