//! The numeric factorisation of bar-swing's K0 refined (the fine stage's
//! largest cost from 100k tets on): faer's supernodal loop against ours
//! with the elimination tree split over two threads
//! (`src/fem/supernodal_llt.rs`), alternated in one process on the same
//! analysis so that the machine's drift hits both alike. Prints each run
//! and the medians.
//!
//! cargo bench --bench factorise                  24x24x102 (352 512 tets), 5 rounds
//! cargo bench --bench factorise -- 34x34x144 3   1M tets, 3 rounds

use std::time::Instant;

use homogenizer::fem::{CholeskySymbolic, DofMap, FillOrdering, SparseCholesky};
use homogenizer::job::{fine_model, fixed_vertices};
use homogenizer::scenes::Scene;

fn median(samples: &mut [f64]) -> f64 {
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let cells: Vec<usize> = args
        .first()
        .map_or("24x24x102", String::as_str)
        .split('x')
        .map(|c| c.parse().expect("cells as NXxNYxNZ"))
        .collect();
    let rounds: usize = args.get(1).map_or(5, |r| r.parse().expect("rounds"));
    let job = Scene::BarSwing.job_with_fine_cells([cells[0], cells[1], cells[2]]);
    let model = fine_model(&job).expect("valid scene");
    let fixed = fixed_vertices(&job);
    let dofs = DofMap::with_fixed_vertices(model.mesh.num_vertices(), &fixed);
    let k0 = model.tangent_stiffness(&model.pattern(&dofs), &vec![0.0; model.num_dofs()]);
    let mut is_fixed = vec![false; model.mesh.num_vertices()];
    fixed.iter().for_each(|&v| is_fixed[v] = true);
    let coords: Vec<[f64; 3]> = (0..model.mesh.num_vertices())
        .filter(|&v| !is_fixed[v])
        .map(|v| {
            let p = model.mesh.vertices[v];
            [p.x, p.y, p.z]
        })
        .collect();
    drop(model);
    let symbolic = CholeskySymbolic::analyse_ordered(&k0, FillOrdering::NestedDissection, &coords).expect("analysis");
    let p = symbolic.profile();
    println!(
        "K0 of bar-swing on {}x{}x{}: {} unknowns, nnz(L) {:.1} M, {:.3e} multiply-adds; {} threads",
        cells[0],
        cells[1],
        cells[2],
        p.dim,
        p.nnz_l as f64 / 1e6,
        p.flops,
        rayon::current_num_threads()
    );
    let (mut faer, mut split) = (Vec::new(), Vec::new());
    let rhs: Vec<f64> = (0..p.dim).map(|i| ((i * 7919 % 1000) as f64) / 500.0 - 1.0).collect();
    let mut solutions: Vec<Vec<f64>> = Vec::new();
    for round in 0..rounds {
        for (name, times) in [("faer", &mut faer), ("split", &mut split)] {
            // SAFETY: this bench is single-threaded here; the variable is
            // read by the factorisation below only
            unsafe {
                match name {
                    "faer" => std::env::set_var("HOMOGENIZER_FAER_FACTOR", "1"),
                    _ => std::env::remove_var("HOMOGENIZER_FAER_FACTOR"),
                }
            }
            let t = Instant::now();
            let factor = SparseCholesky::factor_cancellable(&symbolic, k0.clone(), &|| false)
                .expect("factor")
                .expect("not cancelled");
            let s = t.elapsed().as_secs_f64();
            if round == 0 {
                let mut x = rhs.clone();
                factor.solve_in_place(&mut x);
                solutions.push(x);
            }
            drop(factor);
            println!("round {round}: {name} {s:.3} s ({:.1} Gmadd/s)", p.flops / s / 1e9);
            times.push(s);
        }
    }
    let scale = solutions[0].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = solutions[0]
        .iter()
        .zip(&solutions[1])
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    println!(
        "solves with the two factors: largest difference {:.1e} of the largest value",
        diff / scale
    );
    let (f, s) = (median(&mut faer), median(&mut split));
    println!("median of {rounds}: faer {f:.3} s, split {s:.3} s, ratio {:.3}", s / f);
}
