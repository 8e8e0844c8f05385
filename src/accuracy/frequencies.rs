//! `freq_err`: the coarse model's lowest eigenfrequencies against the fine
//! model's, modes paired by the modal assurance criterion.

use serde::{Deserialize, Serialize};

use super::metrics::{frequency_error, mac_pairing};
use crate::fem::{FemModel, sym_matvec};
use crate::job::{self, Job};
use crate::modal::{FineSystem, ModalBasis, ModalOptions, modal_basis};
use crate::pipeline::PipelineError;

/// BENCHMARKS.md: the first 10 modes.
pub const FREQUENCY_MODES: usize = 10;

/// Coarse modes computed per fine mode (bounded by the coarse DOFs), so a
/// fine mode can find its partner even when the coarse spectrum is ordered
/// differently or has spurious modes in between: a fine mode is never
/// forced onto a wrong partner for lack of candidates.
pub const COARSE_MODES_PER_FINE: usize = 3;

/// Pairs whose MAC is below this are flagged unreliable: the coarse mode
/// is not the fine mode's shape, so its frequency error means little.
pub const RELIABLE_MAC: f64 = 0.5;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrequencyPair {
    pub fine_mode: usize,
    pub coarse_mode: usize,
    pub mac: f64,
    pub fine_hz: f64,
    pub coarse_hz: f64,
    pub relative_error: f64,
    /// MAC >= `RELIABLE_MAC`: the coarse mode has the fine mode's shape.
    pub reliable: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrequencyReport {
    pub pairs: Vec<FrequencyPair>,
    pub mean: f64,
    pub max: f64,
    /// Coarse modes the fine ones were paired against.
    pub coarse_modes: usize,
    /// Pairs with MAC < `RELIABLE_MAC`.
    pub unreliable: usize,
}

/// The fine model's modes used as the reference (computed afresh: the
/// validation needs `FREQUENCY_MODES` whatever the job's mode count).
pub fn fine_reference(job: &Job, modes: usize) -> Result<(FemModel, ModalBasis), PipelineError> {
    let model = job::fine_model(job)?;
    let system = FineSystem::new(model, &job::fixed_vertices(job))?;
    let (basis, _) = modal_basis(
        &system,
        &ModalOptions {
            modes,
            ..ModalOptions::default()
        },
    )?;
    Ok((system.model, basis))
}

/// Frequency errors of `coarse` (fixed by the job's boundary) against the
/// fine reference modes.
pub fn frequency_report(
    job: &Job,
    fine: &FemModel,
    fine_basis: &ModalBasis,
    coarse: &FemModel,
) -> Result<FrequencyReport, PipelineError> {
    let fixed = job::coarse_fixed_vertices(job, &coarse.mesh);
    let system = FineSystem::new(coarse.clone(), &fixed)?;
    let n_fine = fine_basis.modes.len();
    let available = system.dofs.num_free().saturating_sub(7);
    let n_coarse = (COARSE_MODES_PER_FINE * n_fine).min(available).max(n_fine);
    let (coarse_basis, _) = modal_basis(
        &system,
        &ModalOptions {
            modes: n_coarse,
            ..ModalOptions::default()
        },
    )?;
    let transfer = super::CoarseLocator::new(job, &coarse.mesh).vertex_transfer(&fine.mesh, &coarse.mesh);
    let n = system.dofs.num_free();
    let m_coarse: Vec<Vec<f64>> = coarse_basis
        .modes
        .iter()
        .map(|c| {
            let mut mc = vec![0.0; n];
            sym_matvec(&system.mass, &system.dofs.restrict(c), &mut mc);
            mc
        })
        .collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mac: Vec<Vec<f64>> = fine_basis
        .modes
        .iter()
        .map(|f| {
            let phi = system.dofs.restrict(&transfer.apply(f));
            let mut m_phi = vec![0.0; n];
            sym_matvec(&system.mass, &phi, &mut m_phi);
            let phi_norm = dot(&phi, &m_phi);
            coarse_basis
                .modes
                .iter()
                .zip(&m_coarse)
                .map(|(c, mc)| {
                    let c_norm = dot(&system.dofs.restrict(c), mc);
                    let cross = dot(&phi, mc);
                    if phi_norm > 0.0 && c_norm > 0.0 {
                        cross * cross / (phi_norm * c_norm)
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let pairing = mac_pairing(&mac);
    let (fine_hz, coarse_all) = (fine_basis.frequencies_hz(), coarse_basis.frequencies_hz());
    let coarse_hz: Vec<f64> = pairing.iter().map(|&(j, _)| coarse_all[j]).collect();
    let (mean, max) = frequency_error(&fine_hz, &coarse_hz);
    let pairs = pairing
        .iter()
        .enumerate()
        .map(|(i, &(j, m))| FrequencyPair {
            fine_mode: i,
            coarse_mode: j,
            mac: m,
            fine_hz: fine_hz[i],
            coarse_hz: coarse_all[j],
            relative_error: (coarse_all[j] - fine_hz[i]).abs() / fine_hz[i],
            reliable: m >= RELIABLE_MAC,
        })
        .collect::<Vec<_>>();
    let unreliable = pairs.iter().filter(|p| !p.reliable).count();
    Ok(FrequencyReport {
        pairs,
        mean,
        max,
        coarse_modes: coarse_basis.modes.len(),
        unreliable,
    })
}
