//! Fine-model stages (FEM, 10 modes, 55 modal derivatives) of bar-swing and
//! its refined scaling meshes: stage medians and peak memory.
//!
//! cargo bench --bench fine_stage            bar-swing (5 runs) + 16x16x68
//! cargo bench --bench fine_stage -- all     also 24x24x102 (352 512 tets)

use homogenizer::pipeline::fine_stage;
use homogenizer::scenes::Scene;

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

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
    println!(
        "| fine grid | tets | free DOFs | fem s | modes s | derivatives s | total s | peak RSS MiB |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (cells, runs) in scenes {
        let job = Scene::BarSwing.job_with_fine_cells(cells);
        let mut t = (Vec::new(), Vec::new(), Vec::new());
        let mut info = (0, 0, 0);
        for _ in 0..runs {
            let stage = fine_stage(&job, &|_, _| {}).expect("fine stage");
            t.0.push(stage.timings.fem);
            t.1.push(stage.timings.modes);
            t.2.push(stage.timings.derivatives);
            info = (
                stage.system.model.mesh.num_tets(),
                stage.system.dofs.num_free(),
                stage.derivatives.len(),
            );
        }
        let (fem, modes, derivs) = (median(t.0), median(t.1), median(t.2));
        println!(
            "| {}x{}x{} | {} | {} | {fem:.3} | {modes:.3} | {derivs:.3} ({} pairs) | {:.3} | {:.0} |",
            cells[0],
            cells[1],
            cells[2],
            info.0,
            info.1,
            info.2,
            fem + modes + derivs,
            peak_rss_mib()
        );
    }
}
