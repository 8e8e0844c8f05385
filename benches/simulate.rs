//! One backward-Euler step of bar-swing (Δt = 1 ms, C = 0.001 K, gravity,
//! top fixed) on the fine model (13056 tets) and on the coarse model (702
//! tets, tensors from `pipeline::run`), one thread. The state is mid-swing:
//! the static solve with the bottom held at (0.10, 0, 0.03) m, released and
//! run for `WARMUP` steps before the measured steps.
//!
//! cargo bench --bench simulate

use std::time::Instant;

use homogenizer::job::{coarse_fixed_vertices, fine_model, fixed_vertices};
use homogenizer::result::coarse_model;
use homogenizer::scenes::Scene;
use homogenizer::simulate::{DynamicsStats, Held, SimSettings, Simulator, StaticOptions};

const WARMUP: usize = 20;
const MEASURED: usize = 41;

fn bottom(mesh: &homogenizer::mesh::TetMesh) -> Vec<usize> {
    (0..mesh.num_vertices())
        .filter(|&v| mesh.vertices[v].z <= 1e-6)
        .collect()
}

fn bench(name: &str, sim: &Simulator) {
    let t = Instant::now();
    let held = Held::uniform(bottom(&sim.model().mesh), [0.10, 0.0, 0.03]);
    let (u0, st) = sim
        .static_solve(&held, &StaticOptions::default())
        .expect("static solve");
    println!(
        "{name}: {} tets, {} free DOFs; static solve {:.2} s ({} load steps, {} Newton iterations, {} projected)",
        sim.model().mesh.num_tets(),
        sim.dofs().num_free(),
        t.elapsed().as_secs_f64(),
        st.load_steps,
        st.newton_iterations,
        st.projected_iterations
    );
    let mut state = sim.initial_state(&u0, &vec![0.0; u0.len()]).unwrap();
    let mut ws = sim.workspace();
    let mut warm = DynamicsStats::default();
    for k in 1..=WARMUP {
        sim.step(&mut state, k, &mut ws, &mut warm).expect("step");
    }
    let mut stats = DynamicsStats::default();
    for k in 1..=MEASURED {
        sim.step(&mut state, WARMUP + k, &mut ws, &mut stats).expect("step");
    }
    println!(
        "{name}: one step median {:.2} ms, mean {:.2} ms (steps {}..{}); Newton iterations per step {:.2} (max {}), factorisations {}, projected steps {}, substeps {}",
        stats.median_step_s * 1e3,
        stats.mean_step_s * 1e3,
        WARMUP + 1,
        WARMUP + MEASURED,
        stats.newton_iterations as f64 / stats.steps as f64,
        stats.max_newton_iterations,
        stats.factorizations,
        stats.projected_steps,
        stats.substeps
    );
}

fn main() {
    let job = Scene::BarSwing.job();
    let fine = fine_model(&job).expect("valid scene");
    let fixed = fixed_vertices(&job);
    let skip_coarse = std::env::args().any(|a| a == "fine");
    let coarse = (!skip_coarse).then(|| {
        let cache = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("homogenizer-cache");
        let t = Instant::now();
        let dir = homogenizer::pipeline::DirCache::new(&cache);
        let valid = homogenizer::job::ValidJob::new(job.clone()).expect("a valid scene");
        let options = homogenizer::pipeline::RunOptions {
            cache: Some(&dir),
            ..Default::default()
        };
        let result = homogenizer::pipeline::run(&valid, &options).expect("pipeline");
        println!(
            "pipeline::run (all threads, cache {}) {:.1} s",
            cache.display(),
            t.elapsed().as_secs_f64()
        );
        let model = coarse_model(&result).expect("coarse model");
        let fixed = coarse_fixed_vertices(&job, &model.mesh);
        (model, fixed)
    });
    faer::set_global_parallelism(faer::Par::Seq);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    pool.install(|| {
        let sim = Simulator::new(fine, &fixed, SimSettings::default()).unwrap();
        bench("fine", &sim);
        if let Some((model, fixed)) = coarse {
            let sim = Simulator::new(model, &fixed, SimSettings::default()).unwrap();
            bench("coarse", &sim);
        }
    });
}
