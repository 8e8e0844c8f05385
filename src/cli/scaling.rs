//! `homogenizer scaling [--sizes 13k,104k,352k,1m] [--out DIR]`: bar-swing
//! with refined fine grids (coarse 3x3x13 throughout), one `homogenizer
//! run` per size in a child process of its own (so each size's peak
//! memory is its own): the time and peak RSS of every stage, the modes
//! stage step by step (ordering, factorisation, Lanczos), and the log-log
//! growth exponent of each stage between consecutive sizes. Writes
//! `scaling.csv` and `scaling.svg` (stage time against fine tets) to DIR.

use std::path::PathBuf;
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use super::{Failure, parse_cells};
use crate::job::ValidJob;
use crate::modal::ModalProfile;
use crate::pipeline::{FineCache, FineData, RunOptions, run};
use crate::result::Timings;
use crate::scenes::Scene;

#[derive(clap::Args, Debug)]
pub struct ScalingArgs {
    /// Fine grids: 13k, 104k, 352k, 1m (bar-swing's 8x8x34, 16x16x68,
    /// 24x24x102, 34x34x144: 13 056 to 998 784 tets) or NXxNYxNZ.
    #[arg(long, value_delimiter = ',', default_value = "13k,104k,352k")]
    pub sizes: Vec<String>,
    /// Directory of scaling.csv and scaling.svg.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Measure one grid in this process and print it as JSON (what each
    /// size's child process runs).
    #[arg(long, hide = true)]
    pub one: Option<String>,
}

/// The fine grid of a size name.
fn cells_of(size: &str) -> Result<[usize; 3], String> {
    match size.trim().to_ascii_lowercase().as_str() {
        "13k" => Ok([8, 8, 34]),
        "104k" => Ok([16, 16, 68]),
        "352k" => Ok([24, 24, 102]),
        "1m" | "998k" => Ok([34, 34, 144]),
        other => parse_cells(other),
    }
}

/// The stages in pipeline order (the progress callback's names).
const STAGES: [&str; 7] = [
    "fem",
    "modes",
    "derivatives",
    "overlaps",
    "transfer",
    "fit",
    "correction",
];

/// One size's measurement.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Measurement {
    cells: [usize; 3],
    tets: usize,
    timings: Timings,
    /// Peak RSS (MiB) while each stage ran (`/proc/self/clear_refs` resets
    /// it between stages; without it, the running peak), in [`STAGES`] order.
    stage_peak_mib: Vec<f64>,
    /// The whole process' peak RSS (MiB).
    peak_mib: f64,
    /// The modal analysis' steps; its iteration time.
    profile: ModalProfile,
    iteration_s: f64,
}

impl Measurement {
    fn stage(&self, name: &str) -> f64 {
        let t = &self.timings;
        match name {
            "fem" => t.fem,
            "modes" => t.modes,
            "derivatives" => t.derivatives,
            "overlaps" => t.overlaps,
            "transfer" => t.transfer,
            "fit" => t.fit,
            "correction" => t.correction,
            _ => t.total,
        }
    }
}

/// Keeps the modal profile of the fine stage's data; never a hit.
struct Capture(Mutex<Option<(ModalProfile, f64)>>);

impl FineCache for Capture {
    fn load(&self, _key: &str) -> Option<FineData> {
        None
    }
    fn store(&self, _key: &str, data: &FineData) {
        if let Ok(mut slot) = self.0.lock() {
            *slot = Some((data.basis.profile.clone(), data.basis.iteration_s));
        }
    }
}

/// Runs bar-swing on `cells` in this process.
fn measure(cells: [usize; 3]) -> Result<Measurement, Failure> {
    let job = ValidJob::new(Scene::BarSwing.job_with_fine_cells(cells)).map_err(|e| Failure::Input(e.to_string()))?;
    let capture = Capture(Mutex::new(None));
    // (current stage, peak of every stage seen)
    let state: Mutex<(Option<usize>, Vec<f64>)> = Mutex::new((None, vec![f64::NAN; STAGES.len()]));
    let progress = |stage: &str, _fraction: f64| {
        let Some(k) = STAGES.iter().position(|s| *s == stage) else {
            return;
        };
        let Ok(mut s) = state.lock() else { return };
        if s.0 != Some(k) {
            if let Some(prev) = s.0 {
                s.1[prev] = s.1[prev].max(super::peak_rss_mib()).max(0.0);
            }
            let _ = std::fs::write("/proc/self/clear_refs", "5");
            s.0 = Some(k);
        }
    };
    let options = RunOptions {
        cache: Some(&capture),
        progress: Some(&progress),
        cancel: None,
    };
    let result = run(&job, &options).map_err(|e| Failure::Runtime(e.to_string()))?;
    let mut stage_peak_mib = {
        let mut s = state.lock().map_err(|_| Failure::Runtime("poisoned".into()))?;
        if let Some(prev) = s.0 {
            s.1[prev] = s.1[prev].max(super::peak_rss_mib()).max(0.0);
        }
        s.1.clone()
    };
    stage_peak_mib.iter_mut().for_each(|p| *p = p.max(0.0));
    let (profile, iteration_s) = capture
        .0
        .into_inner()
        .ok()
        .flatten()
        .ok_or_else(|| Failure::Runtime("the fine stage stored no data".into()))?;
    let peak_mib = stage_peak_mib.iter().copied().fold(super::peak_rss_mib(), f64::max);
    Ok(Measurement {
        cells,
        tets: 6 * cells.iter().product::<usize>(),
        timings: result.timings_s,
        stage_peak_mib,
        peak_mib,
        profile,
        iteration_s,
    })
}

/// ln(b/a) / ln(nb/na): the growth exponent of a stage between two sizes.
fn exponent(na: usize, a: f64, nb: usize, b: f64) -> f64 {
    if a > 0.0 && b > 0.0 && nb != na {
        (b / a).ln() / (nb as f64 / na as f64).ln()
    } else {
        f64::NAN
    }
}

pub fn run_scaling(args: &ScalingArgs) -> Result<(), Failure> {
    if let Some(one) = &args.one {
        let m = measure(cells_of(one).map_err(Failure::Input)?)?;
        println!(
            "{}",
            serde_json::to_string(&m).map_err(|e| Failure::Runtime(e.to_string()))?
        );
        return Ok(());
    }
    let sizes: Vec<[usize; 3]> = args
        .sizes
        .iter()
        .map(|s| cells_of(s))
        .collect::<Result<_, _>>()
        .map_err(Failure::Input)?;
    let exe = std::env::current_exe().map_err(|e| Failure::Runtime(format!("own executable: {e}")))?;
    let mut all: Vec<Measurement> = Vec::new();
    for cells in sizes {
        let grid = format!("{}x{}x{}", cells[0], cells[1], cells[2]);
        eprintln!("scaling: {grid} ({} tets)", 6 * cells.iter().product::<usize>());
        let out = std::process::Command::new(&exe)
            .args(["scaling", "--one", &grid])
            .stderr(std::process::Stdio::inherit())
            .output()
            .map_err(|e| Failure::Runtime(format!("{grid}: {e}")))?;
        if !out.status.success() {
            return Err(Failure::Runtime(format!(
                "{grid}: the measurement failed ({})",
                out.status
            )));
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text.lines().last().unwrap_or_default();
        all.push(serde_json::from_str(line).map_err(|e| Failure::Runtime(format!("{grid}: {e}")))?);
    }
    print!("{}", tables(&all));
    std::fs::create_dir_all(&args.out).map_err(|e| Failure::Runtime(format!("{}: {e}", args.out.display())))?;
    let write = |name: &str, text: String| {
        let path = args.out.join(name);
        std::fs::write(&path, text).map_err(|e| Failure::Runtime(format!("{}: {e}", path.display())))
    };
    write("scaling.csv", csv(&all))?;
    write("scaling.svg", plot(&all))?;
    eprintln!(
        "wrote {} and {}",
        args.out.join("scaling.csv").display(),
        args.out.join("scaling.svg").display()
    );
    Ok(())
}

/// The columns of the stage table: (label, stages summed).
const COLUMNS: [(&str, &[&str]); 6] = [
    ("fem", &["fem"]),
    ("modes", &["modes"]),
    ("derivatives", &["derivatives"]),
    ("fit", &["overlaps", "transfer", "fit"]),
    ("correction", &["correction"]),
    ("total", &["total"]),
];

fn column(m: &Measurement, stages: &[&str]) -> f64 {
    stages.iter().map(|s| m.stage(s)).sum()
}

fn stage_peak(m: &Measurement, stages: &[&str]) -> f64 {
    if stages == ["total"] {
        return m.peak_mib;
    }
    stages
        .iter()
        .filter_map(|s| STAGES.iter().position(|x| x == s))
        .map(|k| m.stage_peak_mib.get(k).copied().unwrap_or(f64::NAN))
        .fold(0.0, f64::max)
}

/// The Markdown tables: stages (time / peak MiB), the modes stage's steps, the exponents.
fn tables(all: &[Measurement]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "threads: {}", rayon::current_num_threads());
    let _ = writeln!(
        s,
        "\n| fine grid | fine tets | {} |",
        COLUMNS
            .iter()
            .map(|c| format!("{} s (peak MiB)", c.0))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(s, "|---|---|{}", "---|".repeat(COLUMNS.len()));
    for m in all {
        let cells: Vec<String> = COLUMNS
            .iter()
            .map(|(_, st)| format!("{:.3} ({:.0})", column(m, st), stage_peak(m, st)))
            .collect();
        let _ = writeln!(
            s,
            "| {}x{}x{} | {} | {} |",
            m.cells[0],
            m.cells[1],
            m.cells[2],
            m.tets,
            cells.join(" | ")
        );
    }
    let _ = writeln!(
        s,
        "\n| fine tets | free DOFs | ordering | nnz(L) M | ordering + symbolic s | numeric s | Lanczos steps / block solves (restarts) | solves s | reorthogonalisation s | Rayleigh-Ritz + restarts s | residuals s | modes stage, rest s |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for m in all {
        let p = &m.profile;
        let l = &p.lanczos;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} | {:.3} | {:.3} | {} / {} ({}) | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            m.tets,
            p.symbolic.dim,
            p.symbolic.ordering,
            p.symbolic.nnz_l as f64 / 1e6,
            p.symbolic.ordering_s + p.symbolic.symbolic_s,
            p.numeric_s,
            l.steps,
            l.block_solves,
            l.restarts,
            l.solve_s,
            l.orthogonalize_s,
            l.rayleigh_ritz_s,
            l.residual_s,
            (m.timings.modes - p.numeric_s - m.iteration_s).max(0.0)
        );
    }
    if all.len() > 1 {
        let _ = writeln!(
            s,
            "\n| growth exponent | {} | peak RSS |",
            COLUMNS.iter().map(|c| c.0).collect::<Vec<_>>().join(" | ")
        );
        let _ = writeln!(s, "|---|{}---|", "---|".repeat(COLUMNS.len()));
        for w in all.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let e: Vec<String> = COLUMNS
                .iter()
                .map(|(_, st)| format!("{:.2}", exponent(a.tets, column(a, st), b.tets, column(b, st))))
                .collect();
            let _ = writeln!(
                s,
                "| {} -> {} tets | {} | {:.2} |",
                a.tets,
                b.tets,
                e.join(" | "),
                exponent(a.tets, a.peak_mib, b.tets, b.peak_mib)
            );
        }
    }
    s
}

fn csv(all: &[Measurement]) -> String {
    let mut s = String::from("cells,tets,free_dofs,");
    s.push_str(&STAGES.map(|x| format!("{x}_s")).join(","));
    s.push_str(",total_s,");
    s.push_str(&STAGES.map(|x| format!("{x}_peak_mib")).join(","));
    s.push_str(
        ",peak_mib,ordering,nnz_l,ordering_s,symbolic_s,numeric_s,lanczos_steps,block_solves,restarts,solve_s,orthogonalize_s,rayleigh_ritz_s,residual_s\n",
    );
    for m in all {
        let p = &m.profile;
        let l = &p.lanczos;
        let times: Vec<String> = STAGES.iter().map(|x| format!("{:.4}", m.stage(x))).collect();
        let peaks: Vec<String> = m.stage_peak_mib.iter().map(|x| format!("{x:.1}")).collect();
        s.push_str(&format!(
            "{}x{}x{},{},{},{},{:.4},{},{:.1},{},{},{:.4},{:.4},{:.4},{},{},{},{:.4},{:.4},{:.4},{:.4}\n",
            m.cells[0],
            m.cells[1],
            m.cells[2],
            m.tets,
            p.symbolic.dim,
            times.join(","),
            m.timings.total,
            peaks.join(","),
            m.peak_mib,
            p.symbolic.ordering,
            p.symbolic.nnz_l,
            p.symbolic.ordering_s,
            p.symbolic.symbolic_s,
            p.numeric_s,
            l.steps,
            l.block_solves,
            l.restarts,
            l.solve_s,
            l.orthogonalize_s,
            l.rayleigh_ritz_s,
            l.residual_s
        ));
    }
    s
}

fn plot(all: &[Measurement]) -> String {
    let series: Vec<(String, Vec<(f64, f64)>)> = COLUMNS
        .iter()
        .map(|(name, st)| {
            let points = all.iter().map(|m| (m.tets as f64, column(m, st))).collect();
            (name.to_string(), points)
        })
        .collect();
    crate::accuracy::plot::loglog_svg(
        &series,
        "bar-swing refined: stage time against fine tets",
        "fine tets",
        "seconds",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_exponents() {
        assert_eq!(cells_of("1M"), Ok([34, 34, 144]));
        assert_eq!(cells_of("4x5x6"), Ok([4, 5, 6]));
        assert!(cells_of("huge").is_err());
        // t ∝ n²: exponent 2
        assert!((exponent(1000, 1.0, 8000, 64.0) - 2.0).abs() < 1e-12);
        assert!(exponent(1000, 0.0, 8000, 1.0).is_nan());
    }
}
