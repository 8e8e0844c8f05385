//! `homogenizer validate JOB.json RESULT.json`: the accuracy report of a
//! result against its job's fine model.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{Failure, read_job};
use crate::accuracy::bench::{Evaluation, FineSide, compare};
use crate::accuracy::horizon::TrajectoryMetrics;
use crate::accuracy::{FREQUENCY_MODES, FrequencyReport, Recorded, coarse_model, fine_reference, frequency_report};
use crate::result::HomogenizationResult;

#[derive(clap::Args, Debug)]
pub struct ValidateArgs {
    pub job: PathBuf,
    pub result: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Report {
    frequencies: FrequencyReport,
    /// Present when the job carries a `validation` load case.
    load_case: Option<LoadCaseReport>,
}

#[derive(Serialize)]
struct LoadCaseReport {
    static_err: Option<f64>,
    traj_err: Option<f64>,
    /// Dynamic cases: horizon-limited traj_err and the envelope error.
    trajectory: Option<TrajectoryMetrics>,
    fine_step_ms: Option<f64>,
    coarse_step_ms: Option<f64>,
    fine_static_s: f64,
    coarse_static_s: f64,
}

pub fn run(args: &ValidateArgs) -> Result<(), Failure> {
    let job = read_job(&args.job)?;
    let result = read_result(&args.result)?;
    if result.elements.len() != result.coarse_mesh.tets.len() {
        return Err(Failure::Input(format!(
            "{}: {} elements for {} coarse tets",
            args.result.display(),
            result.elements.len(),
            result.coarse_mesh.tets.len()
        )));
    }
    let runtime = |e: &dyn std::fmt::Display| Failure::Runtime(e.to_string());
    let coarse = coarse_model(&result).map_err(|e| Failure::Input(format!("{}: {e}", args.result.display())))?;
    let (frequencies, load_case) = match &job.validation {
        None => {
            let (fine, basis) = fine_reference(&job, FREQUENCY_MODES).map_err(|e| runtime(&e))?;
            (
                frequency_report(&job, &fine, &basis, &coarse).map_err(|e| runtime(&e))?,
                None,
            )
        }
        // the bench's comparison: the fine side once, then this result
        Some(case) => {
            let fine = FineSide::new(&job).map_err(|e| runtime(&e))?;
            let Evaluation {
                frequencies,
                coarse_run,
                static_err,
                traj_err,
                trajectory,
                ..
            } = compare(&job, result, &coarse, &fine).map_err(|e| runtime(&e))?;
            let c = match coarse_run {
                Ok(c) => c,
                // the frequencies are measured already: show them, then the failure
                Err(e) => {
                    show(
                        &Report {
                            frequencies,
                            load_case: None,
                        },
                        args.json,
                    )?;
                    return Err(runtime(&format!("coarse model: the load case failed: {e}")));
                }
            };
            let step = |r: &Recorded| case.is_dynamic().then_some(r.step_ms);
            let report = LoadCaseReport {
                static_err,
                traj_err,
                trajectory,
                fine_step_ms: step(&fine.run),
                coarse_step_ms: step(&c),
                fine_static_s: fine.run.static_s,
                coarse_static_s: c.static_s,
            };
            (frequencies, Some(report))
        }
    };
    show(&Report { frequencies, load_case }, args.json)
}

fn show(report: &Report, json: bool) -> Result<(), Failure> {
    if json {
        let text = serde_json::to_string_pretty(report).map_err(|e| Failure::Runtime(e.to_string()))?;
        println!("{text}");
    } else {
        print(report);
    }
    Ok(())
}

/// The report as text.
fn print(report: &Report) {
    println!("mode  fine Hz     coarse Hz   error    MAC");
    for p in &report.frequencies.pairs {
        println!(
            "{:>4}  {:>10.4}  {:>10.4}  {:>6.2} %  {:.3}  (coarse mode {}){}",
            p.fine_mode,
            p.fine_hz,
            p.coarse_hz,
            100.0 * p.relative_error,
            p.mac,
            p.coarse_mode,
            if p.reliable { "" } else { "  UNRELIABLE: MAC < 0.5" }
        );
    }
    println!(
        "freq_err: mean {:.2} %, max {:.2} %; {} of {} pairs unreliable (MAC < 0.5), paired against {} coarse modes",
        100.0 * report.frequencies.mean,
        100.0 * report.frequencies.max,
        report.frequencies.unreliable,
        report.frequencies.pairs.len(),
        report.frequencies.coarse_modes
    );
    if let Some(l) = &report.load_case {
        let ms = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2} ms"));
        if let Some(e) = l.static_err {
            println!("static_err: {e:.4}");
        }
        if let Some(e) = l.traj_err {
            println!("traj_err: {e:.4}");
        }
        if let Some(t) = &l.trajectory {
            let horizons: Vec<String> = t
                .horizons
                .iter()
                .map(|h| format!("0-{} s {:.4}", h.until_s, h.traj_err))
                .collect();
            println!("the released initial state's error alone: {:.4}", t.initial_err);
            println!(
                "traj_err over the first fine period ({:.3} s): {:.4}; {}",
                t.first_period_s,
                t.traj_err_first_period,
                horizons.join(", ")
            );
            println!(
                "envelope_err (running peak |u| over one fine period): {:.4}",
                t.envelope_err
            );
        }
        println!(
            "step time (one thread): fine {}, coarse {}",
            ms(l.fine_step_ms),
            ms(l.coarse_step_ms)
        );
    }
}

fn read_result(path: &Path) -> Result<HomogenizationResult, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Failure::Input(format!("{}: not a result: {e}", path.display())))
}
