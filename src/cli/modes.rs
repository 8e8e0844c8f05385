//! `homogenizer modes JOB.json --out BASIS.json`: the fine model's modal
//! basis (modes and modal derivatives) for inspection.

use std::path::Path;

use serde::Serialize;

use super::{Failure, StageBar, read_job, write_json};
use crate::pipeline::{FineTimings, fine_stage};

#[derive(Serialize)]
struct Derivative<'a> {
    pair: [usize; 2],
    vector: &'a [f64],
}

#[derive(Serialize)]
struct Diagnostics {
    eigen_residuals: Vec<f64>,
    derivative_residuals: Vec<f64>,
    rigid_modes_skipped: usize,
    shift: f64,
    timings_s: FineTimings,
}

#[derive(Serialize)]
struct Basis<'a> {
    eigenvalues: &'a [f64],
    frequencies_hz: Vec<f64>,
    modes: &'a [Vec<f64>],
    modal_derivatives: Vec<Derivative<'a>>,
    diagnostics: Diagnostics,
}

pub fn run(job_path: &Path, out: Option<&Path>, quiet: bool) -> Result<(), Failure> {
    let (job, _warnings) = read_job(job_path)?;
    let bar = StageBar::new(quiet);
    let stage =
        fine_stage(&job, &|s, f| bar.update(s, f)).map_err(|e| Failure::Runtime(e.to_string()));
    bar.finish();
    let stage = stage?;
    let basis = &stage.basis;
    let doc = Basis {
        eigenvalues: &basis.eigenvalues,
        frequencies_hz: basis.frequencies_hz(),
        modes: &basis.modes,
        modal_derivatives: stage
            .derivatives
            .iter()
            .map(|d| Derivative {
                pair: [d.pair.0, d.pair.1],
                vector: &d.vector,
            })
            .collect(),
        diagnostics: Diagnostics {
            eigen_residuals: basis.residuals.clone(),
            derivative_residuals: stage.derivatives.iter().map(|d| d.residual).collect(),
            rigid_modes_skipped: basis.rigid.len(),
            shift: basis.shift,
            timings_s: stage.timings.clone(),
        },
    };
    write_json(&doc, out)?;
    if !quiet {
        let f = basis.frequencies_hz();
        eprintln!(
            "{} modes ({:.4} .. {:.4} Hz), {} modal derivatives; fem {:.3} s, modes {:.3} s, derivatives {:.3} s",
            f.len(),
            f.first().copied().unwrap_or(0.0),
            f.last().copied().unwrap_or(0.0),
            stage.derivatives.len(),
            stage.timings.fem,
            stage.timings.modes,
            stage.timings.derivatives
        );
    }
    Ok(())
}
