//! `homogenizer bench --scene bar-swing|bar-twist|bar-sag [--json]`: the
//! paper's Table 1 with accuracy columns, every method in one run.

use super::{Failure, StageBar};
use crate::job::MethodName;
use crate::scenes::Scene;
use crate::validate::bench;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[arg(long, value_enum)]
    pub scene: Scene,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Fine grid NXxNYxNZ instead of the scene's 8x8x34 (e.g. a quick 4x4x17).
    #[arg(long, value_parser = super::parse_cells)]
    pub fine_cells: Option<[usize; 3]>,
    #[arg(long)]
    pub quiet: bool,
}

pub const METHODS: [MethodName; 4] = [
    MethodName::NonlinearModal,
    MethodName::LinearModal,
    MethodName::Kharevych,
    MethodName::Average,
];

fn opt(x: Option<f64>, scale: f64, digits: usize) -> String {
    x.map_or("-".to_string(), |v| format!("{:.*}", digits, v * scale))
}

pub fn run(args: &BenchArgs) -> Result<(), Failure> {
    let job = args
        .scene
        .job_with_fine_cells(args.fine_cells.unwrap_or(crate::scenes::BAR_FINE_CELLS));
    let bar = StageBar::new(args.quiet);
    let report = bench::bench(args.scene.name(), &job, &METHODS, &|s, f| bar.update(s, f));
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
    println!("| method | t_h s | coarse step ms | freq_err mean % | max % | static_err | traj_err |");
    println!("|---|---|---|---|---|---|---|");
    for m in &report.methods {
        println!(
            "| {:?} | {:.2} | {} | {:.1} | {:.1} | {} | {} |{}",
            m.name,
            m.t_h_s,
            opt(m.step_ms, 1.0, 2),
            100.0 * m.freq_err_mean,
            100.0 * m.freq_err_max,
            opt(m.static_err, 1.0, 3),
            opt(m.traj_err, 1.0, 3),
            m.error
                .as_ref()
                .map_or(String::new(), |e| format!(" coarse simulation failed: {e}"))
        );
    }
    Ok(())
}
