//! `homogenizer sweep --scene S --out DIR`: the speed/accuracy trade of a
//! scene as CSV, JSON and SVG plots (error against t_h and against coarse
//! step time with the Pareto front; a probe trajectory, fine vs methods).

use std::path::PathBuf;

use super::{Failure, StageBar};
use crate::accuracy::plot::{lines_svg, pareto_svg};
use crate::accuracy::sweep::{SweepSpace, sweep, to_csv};
use crate::scenes::Scene;

#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    #[arg(long, value_enum)]
    pub scene: Scene,
    /// Output directory (created): sweep.csv, sweep.json, pareto_t_h.svg, pareto_step.svg, trajectory.svg.
    #[arg(long)]
    pub out: PathBuf,
    /// A small space (2 grids x 2 mode counts x with/without derivatives) for a quick look.
    #[arg(long)]
    pub quick: bool,
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: &SweepArgs) -> Result<(), Failure> {
    let job = args.scene.job();
    let mut space = SweepSpace::bars();
    if args.quick {
        space.coarse_cells.truncate(2);
        space.modes = vec![6, 10];
        space.strain_levels = vec![vec![0.01, 0.1, 0.3]];
        space.weightings.truncate(1);
    }
    let bar = StageBar::new(args.quiet);
    let s = sweep(args.scene.name(), &job, &space, &|st, f| bar.update(st, f));
    bar.finish();
    let s = s.map_err(|e| Failure::Runtime(e.to_string()))?;
    let io = |e: std::io::Error| Failure::Runtime(format!("{}: {e}", args.out.display()));
    std::fs::create_dir_all(&args.out).map_err(io)?;
    let write = |name: &str, text: String| std::fs::write(args.out.join(name), text).map_err(io);
    write("sweep.csv", to_csv(&s))?;
    write(
        "sweep.json",
        serde_json::to_string_pretty(&s).map_err(|e| Failure::Runtime(e.to_string()))?,
    )?;
    let metric = if s.trajectories.is_empty() {
        "static_err"
    } else {
        "traj_err"
    };
    // a point's label: what was swept (grid, modes, derivatives)
    let label = |p: &crate::accuracy::sweep::SweepPoint| {
        let [nx, ny, nz] = p.config.coarse_cells;
        let derivatives = if p.config.derivatives {
            "derivatives"
        } else {
            "no derivatives"
        };
        let scene = match p.config.training_set {
            crate::job::TrainingSet::Scene => ", scene-aware",
            crate::job::TrainingSet::Lowest => "",
        };
        format!("{nx}x{ny}x{nz}, {} modes, {derivatives}{scene}", p.config.modes)
    };
    let pts = |time: fn(&crate::accuracy::sweep::SweepPoint) -> Option<f64>,
               front: fn(&crate::accuracy::sweep::SweepPoint) -> bool| {
        s.points
            .iter()
            .filter_map(|p| Some((time(p)?, p.error?, front(p), label(p))))
            .collect::<Vec<_>>()
    };
    let ylabel = format!("{metric} (relative displacement error, 1)");
    write(
        "pareto_t_h.svg",
        pareto_svg(
            &pts(|p| Some(p.t_h_s), |p| p.pareto_t_h),
            &format!("{}: {metric} vs t_h", s.scene),
            "homogenization time t_h (s)",
            &ylabel,
        ),
    )?;
    write(
        "pareto_step.svg",
        pareto_svg(
            &pts(|p| p.step_ms, |p| p.pareto_step),
            &format!("{}: {metric} vs coarse step", s.scene),
            "coarse time step, one thread (ms)",
            &ylabel,
        ),
    )?;
    if !s.trajectories.is_empty() {
        write(
            "trajectory.svg",
            lines_svg(
                &s.trajectories,
                s.time_step_s,
                &format!("{}: probe 0, x displacement", s.scene),
                "probe 0 displacement u_x (m)",
            ),
        )?;
    }
    println!("{} points written to {}", s.points.len(), args.out.display());
    for p in s.points.iter().filter(|p| p.pareto_t_h) {
        println!(
            "pareto (t_h): {:?} {} modes derivatives {} levels {:?} {:?} training {:?}: t_h {:.2} s, {metric} {:.4}, freq_err {:.1} %",
            p.config.coarse_cells,
            p.config.modes,
            p.config.derivatives,
            p.config.strain_levels,
            p.config.weighting,
            p.config.training_set,
            p.t_h_s,
            p.error.unwrap_or(f64::NAN),
            100.0 * p.freq_err_mean
        );
    }
    Ok(())
}
