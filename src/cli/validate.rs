//! `homogenizer validate JOB.json RESULT.json`: the accuracy report of a
//! result against its job's fine model.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{Failure, read_job};
use crate::pipeline::HomogenizationResult;
use crate::validate::{FREQUENCY_MODES, FrequencyReport, coarse_model, fine_reference, frequency_report};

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
}

pub fn run(args: &ValidateArgs) -> Result<(), Failure> {
    let (job, _) = read_job(&args.job)?;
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
    let (fine, basis) = fine_reference(&job, FREQUENCY_MODES).map_err(|e| runtime(&e))?;
    let coarse = coarse_model(&result).map_err(|e| Failure::Input(format!("{}: {e}", args.result.display())))?;
    let frequencies = frequency_report(&job, &fine, &basis, &coarse).map_err(|e| runtime(&e))?;
    let report = Report { frequencies };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| runtime(&e))?);
        return Ok(());
    }
    println!("mode  fine Hz     coarse Hz   error    MAC");
    for p in &report.frequencies.pairs {
        println!(
            "{:>4}  {:>10.4}  {:>10.4}  {:>6.2} %  {:.3}  (coarse mode {})",
            p.fine_mode,
            p.fine_hz,
            p.coarse_hz,
            100.0 * p.relative_error,
            p.mac,
            p.coarse_mode
        );
    }
    println!(
        "freq_err: mean {:.2} %, max {:.2} %",
        100.0 * report.frequencies.mean,
        100.0 * report.frequencies.max
    );
    Ok(())
}

fn read_result(path: &Path) -> Result<HomogenizationResult, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Failure::Input(format!("{}: not a result: {e}", path.display())))
}
