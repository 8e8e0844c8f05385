//! `homogenizer plan JOB.json [--target-freq-err 0.03] [--out RESULT.json]`:
//! the accuracy planner's table: every candidate tried (coarse grid, mode
//! count, t_h, freq_err) and the one chosen; the chosen result with --out.

use std::path::PathBuf;

use super::{Failure, StageBar, read_job, write_json};
use crate::job::{Target, ValidJob};
use crate::pipeline::{DirCache, FineCache, RunOptions};
use crate::result::PlanReport;

#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    pub job: PathBuf,
    /// freq_err max to meet: every one of the first 10 modes within it (replaces the job's method.target).
    #[arg(long)]
    pub target_freq_err: Option<f64>,
    /// Write the chosen configuration's result here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Cache directory for the fine-model stages.
    #[arg(long, env = "HOMOGENIZER_CACHE")]
    pub cache: Option<PathBuf>,
    /// Print the plan report as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: &PlanArgs) -> Result<(), Failure> {
    let mut job = read_job(&args.job)?.into_job();
    if let Some(t) = args.target_freq_err {
        job.method.target = Some(Target { freq_err: t });
    }
    let Some(target) = job.method.target.clone() else {
        return Err(Failure::Input(
            "method.target: missing: give --target-freq-err or method.target in the job".into(),
        ));
    };
    // validated again: the flag's target is checked like the job's
    let job = ValidJob::new(job).map_err(|e| Failure::Input(format!("{}: {e}", args.job.display())))?;
    let bar = StageBar::new(args.quiet);
    let dir = args.cache.as_deref().map(DirCache::new);
    let result = crate::accuracy::plan::plan(
        &job,
        target.freq_err,
        &RunOptions {
            cache: dir.as_ref().map(|d| d as &dyn FineCache),
            progress: Some(&|s, f| bar.update(s, f)),
            cancel: None,
        },
        usize::MAX,
    );
    bar.finish();
    let result = result.map_err(|e| Failure::Runtime(e.to_string()))?;
    let report = result.diagnostics.plan.clone().expect("the planner reports its plan");
    if args.json {
        write_json(&report, None)?;
    } else {
        print!("{}", table(&report));
    }
    for w in result.warnings.iter().filter(|w| w.starts_with("method.target")) {
        eprintln!("warning: {w}");
    }
    if let Some(out) = &args.out {
        write_json(&result, Some(out))?;
    }
    Ok(())
}

/// The candidates as a Markdown table, the chosen one in bold.
pub fn table(report: &PlanReport) -> String {
    let pct = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{:.2} %", 100.0 * v));
    let mut out = format!(
        "target freq_err (max over the first 10 modes) {:.2} %: {}\n\n| coarse grid | coarse tets | modes | t_h s | freq_err mean | max | MAC<0.5 | linear static_err | meets |\n|---|---|---|---|---|---|---|---|---|\n",
        100.0 * report.target_freq_err,
        if report.met {
            "met".to_string()
        } else {
            format!("NOT met, best {:.2} %", 100.0 * report.best_freq_err)
        }
    );
    for (i, c) in report.candidates.iter().enumerate() {
        let [nx, ny, nz] = c.coarse_cells;
        let grid = if i == report.chosen {
            format!("**{nx}x{ny}x{nz}** (chosen)")
        } else {
            format!("{nx}x{ny}x{nz}")
        };
        out.push_str(&format!(
            "| {grid} | {} | {} | {:.2} | {} | {} | {} | {} | {} |\n",
            c.coarse_elements,
            c.modes,
            c.t_h_s,
            pct(c.freq_err_mean),
            pct(c.freq_err_max),
            c.unreliable_pairs,
            c.static_err_linear.map_or("-".to_string(), |e| format!("{e:.3}")),
            match (&c.failure, c.meets_target) {
                (Some(f), _) => format!("failed: {f}"),
                (None, true) => "yes".into(),
                (None, false) => "no".into(),
            }
        ));
    }
    out
}
