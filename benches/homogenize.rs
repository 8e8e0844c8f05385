//! `homogenizer run` of bar-swing (13056 -> 702 tets, 10 modes + 55
//! derivatives) and of its refined scaling meshes: stage medians and peak
//! memory (VmHWM, monotonic: scenes run smallest first).
//!
//! cargo bench --bench homogenize            bar-swing (5 runs) + 16x16x68
//! cargo bench --bench homogenize -- all     also 24x24x102 (352 512 tets)
//!
//! `homogenizer scaling --sizes 13k,104k,352k,1m` measures the same meshes
//! one process per size, with per-stage peak memory, the modes stage's
//! profile and growth exponents (CSV and SVG).

use homogenizer::job::ValidJob;
use homogenizer::pipeline::{RunOptions, run};
use homogenizer::result::Timings;
use homogenizer::scenes::Scene;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let all = std::env::args().any(|a| a == "all");
    let mut scenes = vec![([8, 8, 34], 5), ([16, 16, 68], 1)];
    if all {
        scenes.push(([24, 24, 102], 1));
    }
    println!("threads: {}", rayon::current_num_threads());
    println!(
        "| fine grid | fine tets | fem | modes | derivatives | transfer | overlaps | fit | total s | peak RSS MiB |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (cells, runs) in scenes {
        let job = ValidJob::new(Scene::BarSwing.job_with_fine_cells(cells)).expect("a valid scene");
        let results: Vec<Timings> = (0..runs)
            .map(|_| run(&job, &RunOptions::default()).expect("pipeline").timings_s)
            .collect();
        let m = |f: fn(&Timings) -> f64| median(results.iter().map(f).collect());
        println!(
            "| {}x{}x{} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.0} |",
            cells[0],
            cells[1],
            cells[2],
            6 * cells[0] * cells[1] * cells[2],
            m(|t| t.fem),
            m(|t| t.modes),
            m(|t| t.derivatives),
            m(|t| t.transfer),
            m(|t| t.overlaps),
            m(|t| t.fit),
            m(|t| t.total),
            homogenizer::cli::peak_rss_mib()
        );
    }
}
