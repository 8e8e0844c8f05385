//! `homogenizer modes JOB.json --out BASIS.json`: the fine model's modal
//! basis (modes and modal derivatives) for inspection; `--vtk OUT.vtu` also
//! writes them as point data on the fine mesh for ParaView.

use serde::Serialize;

use super::{Failure, ModesArgs, StageBar, read_job, write_json};
use crate::formats::vtu;
use crate::pipeline::{DirCache, FineCache, FineTimings, RunOptions, fine_stage};

#[derive(Serialize)]
struct Derivative<'a> {
    pair: [usize; 2],
    vector: &'a [f64],
}

#[derive(Serialize)]
struct Diagnostics<'a> {
    eigen_residuals: Vec<f64>,
    derivative_residuals: Vec<f64>,
    rigid_modes_skipped: usize,
    shift: f64,
    /// Of the modes stage: the factorisation of K0 − σM and the Lanczos iteration.
    factorization_s: f64,
    iteration_s: f64,
    /// The modal analysis step by step (ordering, factorisation, Lanczos).
    profile: &'a crate::modal::ModalProfile,
    timings_s: FineTimings,
}

#[derive(Serialize)]
struct Basis<'a> {
    eigenvalues: &'a [f64],
    frequencies_hz: Vec<f64>,
    modes: &'a [Vec<f64>],
    modal_derivatives: Vec<Derivative<'a>>,
    diagnostics: Diagnostics<'a>,
}

pub fn run(modes_args: &ModesArgs) -> Result<(), Failure> {
    let args = &modes_args.pipeline;
    let (job_path, out, cache, quiet) = (
        args.job.as_path(),
        args.out.as_deref(),
        args.cache.as_deref(),
        args.quiet,
    );
    let job = read_job(job_path)?;
    let bar = StageBar::new(quiet);
    let dir = cache.map(DirCache::new);
    let options = RunOptions {
        cache: dir.as_ref().map(|d| d as &dyn FineCache),
        progress: Some(&|s, f| bar.update(s, f)),
        cancel: None,
    };
    let stage = fine_stage(&job, &options).map_err(|e| Failure::Runtime(e.to_string()));
    bar.finish();
    let stage = stage?;
    let (basis, derivatives) = (&stage.data.basis, &stage.data.derivatives);
    let doc = Basis {
        eigenvalues: &basis.eigenvalues,
        frequencies_hz: basis.frequencies_hz(),
        modes: &basis.modes,
        modal_derivatives: derivatives
            .iter()
            .map(|d| Derivative {
                pair: [d.pair.0, d.pair.1],
                vector: &d.vector,
            })
            .collect(),
        diagnostics: Diagnostics {
            eigen_residuals: basis.residuals.clone(),
            derivative_residuals: derivatives.iter().map(|d| d.residual).collect(),
            rigid_modes_skipped: basis.rigid.len(),
            shift: basis.shift,
            factorization_s: basis.factorization_s,
            iteration_s: basis.iteration_s,
            profile: &basis.profile,
            timings_s: stage.data.timings.clone(),
        },
    };
    write_json(&doc, out)?;
    if let Some(path) = &modes_args.vtk {
        let mut fields: Vec<vtu::PointVectors> = basis
            .modes
            .iter()
            .enumerate()
            .map(|(i, m)| vtu::PointVectors {
                name: format!("mode_{i}"),
                values: m,
            })
            .collect();
        fields.extend(derivatives.iter().map(|d| vtu::PointVectors {
            name: format!("derivative_{}_{}", d.pair.0, d.pair.1),
            values: &d.vector,
        }));
        let f = &job.fine_mesh;
        super::write_text_file(path, &vtu::write(&f.vertices, &f.tets, &fields, &[]))?;
    }
    if !quiet {
        let f = basis.frequencies_hz();
        eprintln!(
            "{} modes ({:.4} .. {:.4} Hz), {} modal derivatives; fem {:.3} s, modes {:.3} s, derivatives {:.3} s",
            f.len(),
            f.first().copied().unwrap_or(0.0),
            f.last().copied().unwrap_or(0.0),
            derivatives.len(),
            stage.data.timings.fem,
            stage.data.timings.modes,
            stage.data.timings.derivatives
        );
    }
    Ok(())
}
