//! Forces + tangent stiffness assembly of the bar-swing fine mesh (13056
//! tets, top fixed) on one thread, and on all threads. Prints medians.
//!
//! cargo bench --bench fem_assembly

use std::time::Instant;

use homogenizer::fem::DofMap;
use homogenizer::job::{fine_model, fixed_vertices};
use homogenizer::scenes::Scene;

fn median_ms(samples: &mut [f64]) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

fn main() {
    let job = Scene::BarSwing.job();
    let model = fine_model(&job).expect("valid scene");
    let dofs = DofMap::with_fixed_vertices(model.mesh.num_vertices(), &fixed_vertices(&job));
    let t = Instant::now();
    let pattern = model.pattern(&dofs);
    let pattern_ms = t.elapsed().as_secs_f64() * 1e3;
    // a large, smooth deformation: bend + stretch
    let u: Vec<f64> = model
        .mesh
        .vertices
        .iter()
        .flat_map(|x| [0.3 * (0.34 - x.z).powi(2), 0.01 * x.y, 0.05 * x.z])
        .collect();
    let mut k = pattern.zeros();
    println!(
        "bar-swing fine mesh: {} tets, {} free DOFs, {} nonzeros; pattern built once in {pattern_ms:.1} ms",
        model.mesh.num_tets(),
        dofs.num_free(),
        pattern.nnz()
    );
    for threads in [1, rayon::current_num_threads()] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let (mut forces, mut tangent, mut both) = (Vec::new(), Vec::new(), Vec::new());
        pool.install(|| {
            for _ in 0..5 {
                std::hint::black_box(model.internal_forces(&pattern, &u));
                model.tangent_stiffness_into(&pattern, &u, &mut k);
            }
            for _ in 0..41 {
                let t0 = Instant::now();
                std::hint::black_box(model.internal_forces(&pattern, &u));
                let t1 = Instant::now();
                model.tangent_stiffness_into(&pattern, &u, &mut k);
                let t2 = Instant::now();
                forces.push((t1 - t0).as_secs_f64() * 1e3);
                tangent.push((t2 - t1).as_secs_f64() * 1e3);
                both.push((t2 - t0).as_secs_f64() * 1e3);
            }
        });
        println!(
            "threads {threads}: forces {:.2} ms, tangent {:.2} ms, forces + tangent {:.2} ms (median of 41)",
            median_ms(&mut forces),
            median_ms(&mut tangent),
            median_ms(&mut both)
        );
    }
}
