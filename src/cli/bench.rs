//! `homogenizer bench --scene NAME [--methods a,b] [--json]`: the paper's
//! Table 1 with accuracy columns, every method variant in one run, on any
//! built-in scene (`scenes::SCENE_NAMES`).

use super::{Failure, StageBar};
use crate::accuracy::bench;
use crate::accuracy::variants::variants;
use crate::scenes::scene_job;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// A built-in scene: bar-swing, bar-twist, bar-sag, oblique-layers, inclusions, contrast-10 ... (see README).
    #[arg(long)]
    pub scene: String,
    /// Method variants, comma separated (default: the four methods).
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<String>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Fine grid NXxNYxNZ instead of the scene's 8x8x34 (e.g. a quick 4x4x17).
    #[arg(long, value_parser = super::parse_cells)]
    pub fine_cells: Option<[usize; 3]>,
    #[arg(long)]
    pub quiet: bool,
}

fn opt(x: Option<f64>, scale: f64, digits: usize) -> String {
    x.map_or("-".to_string(), |v| format!("{:.*}", digits, v * scale))
}

pub fn run(args: &BenchArgs) -> Result<(), Failure> {
    let job = scene_job(&args.scene, args.fine_cells).map_err(|e| Failure::Input(e.to_string()))?;
    let variants = variants(&args.methods).map_err(Failure::Input)?;
    let bar = StageBar::new(args.quiet);
    let report = bench::bench(&args.scene, &job, &variants, &|s, f| bar.update(s, f));
    bar.finish();
    let report = report.map_err(|e| Failure::Runtime(e.to_string()))?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| Failure::Runtime(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "{}: {} fine -> {} coarse elements; fine step {} ms (one thread)",
        report.scene,
        report.fine_elements,
        report.coarse_elements,
        opt(report.fine.step_ms, 1.0, 1)
    );
    println!(
        "| method | t_h s | coarse step ms | freq_err mean % | max % | MAC<0.5 | static_err | traj_err | traj_err T1 | 0-0.25 s | 0-0.5 s | 0-1 s | envelope_err |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for m in &report.methods {
        let t = m.trajectory.as_ref();
        let horizon = |until: f64| {
            opt(
                t.and_then(|t| t.horizons.iter().find(|h| h.until_s == until).map(|h| h.traj_err)),
                1.0,
                3,
            )
        };
        println!(
            "| {} | {:.2} | {} | {:.1} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} |{}",
            m.label,
            m.t_h_s,
            opt(m.step_ms, 1.0, 2),
            100.0 * m.freq_err_mean,
            100.0 * m.freq_err_max,
            m.unreliable_pairs,
            opt(m.static_err, 1.0, 3),
            opt(m.traj_err, 1.0, 3),
            opt(t.map(|t| t.traj_err_first_period), 1.0, 3),
            horizon(0.25),
            horizon(0.5),
            horizon(1.0),
            opt(t.map(|t| t.envelope_err), 1.0, 3),
            m.error
                .as_ref()
                .map_or(String::new(), |e| format!(" coarse simulation failed: {e}"))
        );
    }
    Ok(())
}
