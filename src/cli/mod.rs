//! The `homogenizer` command line. Thin: parses arguments, reads files,
//! calls the library, prints. Exit status 0 on success, 2 on invalid input,
//! 1 on numerical failure.

mod bench;
mod check;
mod export;
mod fidelity;
mod job;
mod modes;
mod plan;
mod progress;
mod run;
mod scaling;
#[cfg(feature = "service")]
mod serve;
#[cfg(feature = "service")]
mod submit;
mod sweep;
mod validate;

pub use progress::StageBar;

use std::path::{Path, PathBuf};

use clap::{Parser, Subcommand};

use crate::job::{JobError, ValidJob, load_job};

#[derive(Parser, Debug)]
#[command(
    name = "homogenizer",
    version,
    about = "Nonlinear homogenization of heterogeneous StVK tet meshes"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Validate a job and print a summary (exit 2 with the errors on stderr if invalid).
    Check {
        job: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Homogenize: the whole pipeline; writes the result JSON (with method.target: the planner's choice).
    Run(PipelineArgs),
    /// The cheapest coarse grid and mode count meeting an accuracy target: the table of candidates tried.
    Plan(plan::PlanArgs),
    /// Compute the fine model's modes and modal derivatives and write them as JSON.
    Modes(ModesArgs),
    /// Accuracy of a result against its job's fine model (frequency errors).
    Validate(validate::ValidateArgs),
    /// Build a job from mesh files (.veg/.bou, .msh, TetGen) and print it as JSON.
    Job(job::JobArgs),
    /// Write a result's coarse mesh and tensors as VTK XML (.vtu) for ParaView.
    Export(export::ExportArgs),
    /// The paper's Table 1 with accuracy columns for a scene, every method side by side.
    Bench(bench::BenchArgs),
    /// The speed/accuracy trade of a scene: CSV, JSON and SVG plots.
    Sweep(sweep::SweepArgs),
    /// Frequencies and untrained static loads of every scene and method variant, one table.
    Fidelity(fidelity::FidelityArgs),
    /// Stage times, peak memory and growth exponents of bar-swing refined to 13k..1M fine tets (CSV, SVG).
    Scaling(scaling::ScalingArgs),
    #[cfg(feature = "service")]
    /// Run the HTTP job service (see README.md, openapi.yaml); `--role api` serves HTTP only.
    Serve(crate::service::ServeConfig),
    #[cfg(feature = "service")]
    /// Run job workers only (no HTTP) on a shared database: `homogenizer worker --database postgres://...`.
    Worker(crate::service::ServeConfig),
    #[cfg(feature = "service")]
    /// Apply the database's migrations and exit (the service's nodes also apply them at start).
    Migrate(crate::service::ServeConfig),
    #[cfg(feature = "service")]
    /// Submit a job to a service; --wait follows it and downloads the result.
    Submit(submit::SubmitArgs),
    #[cfg(feature = "service")]
    /// Print a service job's status JSON.
    Status(submit::JobIdArgs),
    #[cfg(feature = "service")]
    /// Download a service job's result JSON.
    Fetch(submit::JobIdArgs),
    /// Print a built-in scene as a complete job (`bar-swing`, `oblique-layers`, `turtle-3x3x3`, ...;
    /// with parameters: `oblique-layers/normal=3:-1:2/contrast=3000/coarse=4x4x17`, see README).
    Example {
        scene: String,
        /// Fine grid NXxNYxNZ (default 8x8x34; the scaling scenes use 16x16x68 and 24x24x102).
        #[arg(long, value_parser = parse_cells)]
        fine_cells: Option<[usize; 3]>,
    },
}

/// Arguments of the commands that run the pipeline on a job file.
#[derive(clap::Args, Debug)]
pub struct PipelineArgs {
    pub job: PathBuf,
    /// Output file (default: stdout), written atomically.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Cache directory for the fine-model stages (FEM, modes, derivatives).
    #[arg(long, env = "HOMOGENIZER_CACHE")]
    pub cache: Option<PathBuf>,
    /// No progress bar or summary on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// Parses "NXxNYxNZ" (each >= 1).
pub use crate::scenes::parse_cells;

/// `modes`: the pipeline arguments plus an optional viewer file.
#[derive(clap::Args, Debug)]
pub struct ModesArgs {
    #[command(flatten)]
    pub pipeline: PipelineArgs,
    /// Also write the fine mesh with every mode and modal derivative as point data (.vtu).
    #[arg(long)]
    pub vtk: Option<PathBuf>,
}

/// Exit status of a failed command.
pub enum Failure {
    /// Invalid input (exit 2).
    Input(String),
    /// Numerical or I/O failure (exit 1).
    Runtime(String),
}

/// Runs the command line; returns the process exit status.
pub fn main() -> i32 {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Command::Check { job, json } => check::run(&job, json),
        Command::Run(args) => run::run(&args),
        Command::Plan(args) => plan::run(&args),
        Command::Modes(args) => modes::run(&args),
        Command::Validate(args) => validate::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Fidelity(args) => fidelity::run(&args),
        Command::Scaling(args) => scaling::run_scaling(&args),
        Command::Job(args) => job::run(&args),
        Command::Export(args) => export::run(&args),
        #[cfg(feature = "service")]
        Command::Serve(config) => serve::run(&config),
        #[cfg(feature = "service")]
        Command::Worker(config) => serve::run_worker(&config),
        #[cfg(feature = "service")]
        Command::Migrate(config) => serve::run_migrate(&config),
        #[cfg(feature = "service")]
        Command::Submit(args) => submit::submit(&args),
        #[cfg(feature = "service")]
        Command::Status(args) => submit::status(&args),
        #[cfg(feature = "service")]
        Command::Fetch(args) => submit::fetch(&args),
        Command::Example { scene, fine_cells } => match crate::scenes::scene_job(&scene, fine_cells) {
            Ok(job) => write_json(&job, None),
            Err(e) => Err(Failure::Input(e.to_string())),
        },
    };
    match outcome {
        Ok(()) => 0,
        Err(Failure::Input(msg)) => {
            eprintln!("error: {msg}");
            2
        }
        Err(Failure::Runtime(msg)) => {
            eprintln!("error: {msg}");
            1
        }
    }
}

/// Reads a job file through the intake (parse, import, validate).
pub fn read_job(path: &Path) -> Result<ValidJob, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    load_job(&text).map_err(|e| match e {
        JobError::Parse(p) => Failure::Input(format!("{}: {p}", path.display())),
        invalid => Failure::Input(format!("{}: {invalid}", path.display())),
    })
}

/// Writes JSON to a file (atomically: temp file + rename) or to stdout.
pub fn write_json<T: serde::Serialize>(value: &T, out: Option<&Path>) -> Result<(), Failure> {
    let text = serde_json::to_string(value).map_err(|e| Failure::Runtime(e.to_string()))?;
    write_text(&text, out)
}

/// Writes text to a file (atomically: temp file + rename) or to stdout.
pub fn write_text(text: &str, out: Option<&Path>) -> Result<(), Failure> {
    match out {
        None => {
            println!("{text}");
            Ok(())
        }
        Some(path) => write_text_file(path, text),
    }
}

/// This process's peak resident memory so far (VmHWM, Linux), MiB; NaN
/// where /proc does not tell. The scaling command and the bench report it.
pub fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Writes `text` to `path` through a temporary file and a rename, so that a
/// reader never sees half a file; straight into `path` where it exists and
/// is not a regular file (`/dev/null`, a named pipe, a terminal: a rename
/// would replace the device itself with a file).
pub fn write_text_file(path: &Path, text: &str) -> Result<(), Failure> {
    let fail = |e: std::io::Error| Failure::Runtime(format!("{}: {e}", path.display()));
    if std::fs::metadata(path).is_ok_and(|m| !m.is_file() && !m.is_dir()) {
        return std::fs::write(path, text).map_err(fail);
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(fail)
}
