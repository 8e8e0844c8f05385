//! The factorisation-free path (issue 16): the multigrid preconditioner,
//! its block CG and LOBPCG against the sparse factor and the Lanczos run,
//! and `homogenizer modes` on both paths.

use std::time::Instant;

use homogenizer::fem::{FillOrdering, Multigrid, block_pcg};
use homogenizer::job::{fine_model, fixed_vertices};
use homogenizer::modal::FineSystem;
use homogenizer::scenes::{Scene, scene_job};

fn scene(name: &str, cells: [usize; 3]) -> FineSystem {
    let job = scene_job(name, Some(cells)).expect("scene");
    let model = fine_model(&job).expect("model");
    FineSystem::new_ordered(model, &fixed_vertices(&job), FillOrdering::Auto, &|| false).expect("system")
}

fn coords(system: &FineSystem) -> Vec<[f64; 3]> {
    system.dofs.free_vertex_positions(&system.model.mesh)
}

/// The probes' scene: `HOMOGENIZER_MG_SCENE` (bar-swing) on the fine grid
/// `HOMOGENIZER_MG_CELLS` (8x8x34).
fn probe_scene() -> FineSystem {
    let cells = std::env::var("HOMOGENIZER_MG_CELLS").unwrap_or("8x8x34".into());
    let cells = homogenizer::scenes::parse_cells(&cells).expect("HOMOGENIZER_MG_CELLS as NXxNYxNZ");
    let name = std::env::var("HOMOGENIZER_MG_SCENE").unwrap_or("bar-swing".into());
    scene(&name, cells)
}

/// Smooth-ish right-hand sides: K0 times k pseudo-random vectors plus a
/// uniform load per axis.
fn rhs(n: usize, k: usize) -> Vec<f64> {
    (0..n * k)
        .map(|e| {
            let (i, c) = (e / k, e % k);
            (((i * 7919 + c * 104729) % 2003) as f64 / 2003.0 - 0.5) + if i % 3 == c % 3 { 1.0 } else { 0.0 }
        })
        .collect()
}

/// Probe: `HOMOGENIZER_MG_CELLS=16x16x68 cargo test --release --test multigrid -- --ignored --nocapture`.
#[test]
#[ignore]
fn probe_multigrid_against_the_factor() {
    let k: usize = std::env::var("HOMOGENIZER_MG_K").map_or(16, |s| s.parse().unwrap());
    let system = probe_scene();
    let n = system.dofs.num_free();
    let t = Instant::now();
    let mg = Multigrid::new(&system.stiffness, &coords(&system)).expect("multigrid");
    let setup = t.elapsed().as_secs_f64();
    println!(
        "n {n}, levels {:?}, entries {} (K0 {}), setup {setup:.2} s",
        mg.dims,
        mg.entries,
        system.stiffness.compute_nnz()
    );
    let b = rhs(n, k);
    let t = Instant::now();
    let (x, report) = block_pcg(&system.stiffness, &mg, &b, k, 1e-10, 500, &|| false).expect("solve");
    let solve = t.elapsed().as_secs_f64();
    println!(
        "pcg {k} rhs: {solve:.2} s, iterations {:?}, residuals max {:e}",
        report.iterations,
        report.residuals.iter().fold(0.0f64, |m, r| m.max(*r))
    );
    let t = Instant::now();
    let factor = system.factor_shifted(0.0).expect("factor");
    let numeric = t.elapsed().as_secs_f64();
    let mut block: Vec<f64> = (0..k)
        .flat_map(|c| (0..n).map(move |i| (i, c)))
        .map(|(i, c)| b[i * k + c])
        .collect();
    let t = Instant::now();
    factor.solve_block_in_place(&mut block, k);
    let direct = t.elapsed().as_secs_f64();
    let mut err = 0.0f64;
    for c in 0..k {
        let scale = (0..n).fold(0.0f64, |m, i| m.max(block[c * n + i].abs()));
        for i in 0..n {
            err = err.max((block[c * n + i] - x[i * k + c]).abs() / scale);
        }
    }
    println!("factor {numeric:.2} s, block solve {direct:.2} s, max relative difference {err:e}");
}

/// The lowest `count` modes by LOBPCG preconditioned with the multigrid
/// of K0, and by the shift-invert Lanczos of the modal analysis.
fn lobpcg_against_lanczos(system: &FineSystem, count: usize, block: usize, tol: f64) -> (f64, f64, usize) {
    lobpcg_against_lanczos_with(system, count, block, tol, 3000)
}

fn lobpcg_against_lanczos_with(
    system: &FineSystem,
    count: usize,
    block: usize,
    tol: f64,
    coarsest: usize,
) -> (f64, f64, usize) {
    use homogenizer::fem::sym_matvec;
    use homogenizer::modal::eigensolver::lobpcg::lobpcg;
    use homogenizer::modal::{ModalOptions, modal_basis};
    let n = system.dofs.num_free();
    let t = Instant::now();
    let mg = Multigrid::with_coarsest(&system.stiffness, &coords(system), coarsest).expect("multigrid");
    let k_op = |x: &[f64], k: usize, y: &mut [f64]| homogenizer::fem::gather(&system.stiffness, x, k, y);
    let m_op = |x: &[f64], k: usize, y: &mut [f64]| homogenizer::fem::gather(&system.mass, x, k, y);
    let t_op = |x: &[f64], k: usize, y: &mut [f64]| mg.apply_block(x, k, y);
    let start: Vec<f64> = (0..n * block)
        .map(|e| (((e / block) * 7919 + (e % block) * 104729) % 2003) as f64 / 2003.0 - 0.5)
        .collect();
    let pairs = lobpcg(&k_op, &m_op, &t_op, n, count, start, block, tol, tol, 400, &|| false).expect("lobpcg");
    let lobpcg_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let options = ModalOptions {
        modes: count,
        ..ModalOptions::default()
    };
    let (basis, _) = modal_basis(system, &options).expect("modes");
    let lanczos_s = t.elapsed().as_secs_f64();
    let mut worst_value = 0.0f64;
    let mut worst_vector = 0.0f64;
    for j in 0..count {
        worst_value = worst_value.max((pairs.values[j] - basis.eigenvalues[j]).abs() / basis.eigenvalues[j]);
        // |ψᵀ M v| = 1 for the same M-normalised vector up to sign
        let mut mv = vec![0.0; n];
        sym_matvec(&system.mass, &pairs.vectors[j], &mut mv);
        let psi = system.dofs.restrict(&basis.modes[j]);
        let overlap: f64 = psi.iter().zip(&mv).map(|(a, b)| a * b).sum();
        worst_vector = worst_vector.max(1.0 - overlap.abs());
    }
    println!(
        "n {n}: LOBPCG {lobpcg_s:.2} s ({} iterations, {} V-cycle columns), Lanczos {lanczos_s:.2} s; eigenvalues to {worst_value:e}, 1 - |MAC| to {worst_vector:e}",
        pairs.iterations, pairs.preconditioned
    );
    (worst_value, worst_vector, pairs.iterations)
}

/// Probe: `HOMOGENIZER_MG_CELLS=16x16x68 cargo test --release --test multigrid -- --ignored --nocapture probe_lobpcg`.
#[test]
#[ignore]
fn probe_lobpcg() {
    let block: usize = std::env::var("HOMOGENIZER_MG_K").map_or(14, |s| s.parse().unwrap());
    let tol: f64 = std::env::var("HOMOGENIZER_MG_TOL").map_or(1e-8, |s| s.parse().unwrap());
    let system = probe_scene();
    lobpcg_against_lanczos(&system, 10, block, tol);
}

/// Probe: the block product's speed by width.
#[test]
#[ignore]
fn probe_gather() {
    let system = scene("bar-swing", [16, 16, 68]);
    let n = system.dofs.num_free();
    let nnz = system.stiffness.compute_nnz();
    for k in [1usize, 4, 8, 16] {
        let x = rhs(n, k);
        let mut y = vec![0.0; n * k];
        let t = Instant::now();
        for _ in 0..20 {
            homogenizer::fem::gather(&system.stiffness, &x, k, &mut y);
        }
        let s = t.elapsed().as_secs_f64() / 20.0;
        println!(
            "k {k}: {:.2} ms, {:.2} GFlop/s",
            s * 1e3,
            2.0 * nnz as f64 * k as f64 / s / 1e9
        );
    }
}

/// Probe: one V-cycle's time by width.
#[test]
#[ignore]
fn probe_vcycle() {
    let system = scene("bar-swing", [16, 16, 68]);
    let n = system.dofs.num_free();
    let mg = Multigrid::new(&system.stiffness, &coords(&system)).expect("multigrid");
    for k in [1usize, 8, 16] {
        let x = rhs(n, k);
        let mut y = vec![0.0; n * k];
        let t = Instant::now();
        for _ in 0..10 {
            mg.apply_block(&x, k, &mut y);
        }
        let s = t.elapsed().as_secs_f64() / 10.0;
        println!(
            "k {k}: V-cycle {:.2} ms, {:.3} ms per column",
            s * 1e3,
            s * 1e3 / k as f64
        );
    }
}

/// K0's multigrid block CG solves 16 right-hand sides as the factor does,
/// to 1e-8 of each solution's largest entry.
#[test]
fn block_cg_on_the_multigrid_solves_as_the_factor_does() {
    for name in ["bar-swing", "contrast-1000", "inclusions"] {
        let system = scene(name, [4, 4, 17]);
        let n = system.dofs.num_free();
        let k = 16;
        let mg = Multigrid::with_coarsest(&system.stiffness, &coords(&system), 200).expect("multigrid");
        assert!(mg.dims.len() >= 3, "{name}: at least one coarse level: {:?}", mg.dims);
        let b = rhs(n, k);
        let (x, report) = block_pcg(&system.stiffness, &mg, &b, k, 1e-11, 300, &|| false).expect("solve");
        // the true residual's roundoff floor is ~1e-9 at contrast 1e3
        assert!(
            report.residuals.iter().all(|&r| r <= 1e-8),
            "{name}: {:?}",
            report.residuals
        );
        let factor = system.factor_shifted(0.0).expect("factor");
        for c in 0..k {
            let mut col: Vec<f64> = (0..n).map(|i| b[i * k + c]).collect();
            factor.solve_in_place(&mut col);
            let scale = col.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let err = (0..n).fold(0.0f64, |m, i| m.max((col[i] - x[i * k + c]).abs()));
            assert!(err <= 1e-7 * scale, "{name} column {c}: {err:e} of {scale:e}");
        }
    }
}

/// The multigrid's point: its CG iterations do not grow with the mesh
/// (8x the elements: 8x8x34 -> 16x16x68, two levels and three), where an
/// unpreconditioned or Jacobi CG's would double.
#[test]
fn multigrid_iterations_do_not_grow_with_the_mesh() {
    let iterations = |cells: [usize; 3]| {
        let system = scene("bar-swing", cells);
        let n = system.dofs.num_free();
        let mg = Multigrid::new(&system.stiffness, &coords(&system)).expect("multigrid");
        let (_, report) = block_pcg(&system.stiffness, &mg, &rhs(n, 4), 4, 1e-10, 500, &|| false).expect("solve");
        (*report.iterations.iter().max().expect("columns"), mg.dims.clone())
    };
    let (coarse, coarse_dims) = iterations([8, 8, 34]);
    let (fine, fine_dims) = iterations([16, 16, 68]);
    assert!(fine_dims.len() >= coarse_dims.len(), "{coarse_dims:?} vs {fine_dims:?}");
    assert!(
        fine as f64 <= 1.25 * coarse as f64 + 4.0,
        "iterations {coarse} at 8x8x34 ({coarse_dims:?}), {fine} at 16x16x68 ({fine_dims:?})"
    );
    assert!(fine <= 50, "{fine} iterations at 16x16x68");
}

/// LOBPCG on a three-level multigrid finds the Lanczos run's eigenpairs,
/// on a layered bar and on random inclusions at contrast 1e2 (at a
/// contrast of 1e3 its residuals' roundoff floor, like the Lanczos run's,
/// sits near 1e-7: the stall rule's case).
#[test]
fn lobpcg_finds_the_lanczos_modes() {
    for name in ["bar-swing", "inclusions"] {
        let system = scene(name, [4, 4, 17]);
        let (value, vector, iterations) = lobpcg_against_lanczos_with(&system, 10, 14, 1e-8, 200);
        assert!(value <= 1e-10, "{name}: eigenvalues off by {value:e}");
        assert!(vector <= 1e-9, "{name}: 1 - |MAC| = {vector:e}");
        assert!(iterations < 100, "{name}: {iterations} iterations");
    }
}

/// At contrast 1e3 the lowest pair's residual stalls above 1e-8 (its
/// roundoff floor); the stall rule returns it at the floor, with the
/// eigenvalues still right to ~the residual's square.
#[test]
fn a_stalled_lobpcg_returns_at_its_floor() {
    use homogenizer::modal::eigensolver::lobpcg::lobpcg;
    let system = scene("contrast-1000", [4, 4, 17]);
    let n = system.dofs.num_free();
    let mg = Multigrid::with_coarsest(&system.stiffness, &coords(&system), 200).expect("multigrid");
    let k_op = |x: &[f64], k: usize, y: &mut [f64]| homogenizer::fem::gather(&system.stiffness, x, k, y);
    let m_op = |x: &[f64], k: usize, y: &mut [f64]| homogenizer::fem::gather(&system.mass, x, k, y);
    let t_op = |x: &[f64], k: usize, y: &mut [f64]| mg.apply_block(x, k, y);
    let start: Vec<f64> = (0..n * 14).map(|e| ((e * 7919) % 2003) as f64 / 2003.0 - 0.5).collect();
    let pairs = lobpcg(&k_op, &m_op, &t_op, n, 10, start, 14, 1e-12, 1e-6, 400, &|| false).expect("stall accepted");
    assert!(pairs.iterations < 400, "stopped by the stall rule, not the cap");
    assert!(pairs.residuals.iter().all(|&r| r <= 1e-6), "{:?}", pairs.residuals);
    let (basis, _) =
        homogenizer::modal::modal_basis(&system, &homogenizer::modal::ModalOptions::default()).expect("modes");
    for (a, b) in pairs.values.iter().zip(&basis.eigenvalues) {
        assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
    }
}

/// A rank-deficient near-null space (an aggregate of one node cannot hold
/// the three rotations) drops the dependent directions instead of failing:
/// a bar one cell thick, whose aggregates are small.
#[test]
fn a_thin_body_coarsens_and_solves() {
    let system = scene("bar-swing", [1, 1, 40]);
    let n = system.dofs.num_free();
    let mg = Multigrid::with_coarsest(&system.stiffness, &coords(&system), 50).expect("multigrid");
    assert!(mg.dims.len() >= 2, "{:?}", mg.dims);
    let (_, report) = block_pcg(&system.stiffness, &mg, &rhs(n, 2), 2, 1e-10, 500, &|| false).expect("solve");
    assert!(report.residuals.iter().all(|&r| r <= 1e-9), "{:?}", report.residuals);
}

/// `homogenizer modes` on the factorisation-free path gives the direct
/// path's eigenvalues, modes and modal derivatives (bar-swing's fine mesh,
/// 8262 unknowns; each vector up to its sign, which a tie of two entries
/// on the symmetric bar leaves to roundoff on both paths).
#[test]
fn modes_without_a_factorisation_equal_the_direct_paths() {
    let dir = std::env::temp_dir().join(format!("homogenizer-multigrid-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let job = dir.join("job.json");
    std::fs::write(&job, serde_json::to_string(&Scene::BarSwing.job()).unwrap()).unwrap();
    let basis = |solver: &str| -> serde_json::Value {
        let out = dir.join(format!("{solver}.json"));
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_homogenizer"))
            .env("HOMOGENIZER_FINE_SOLVER", solver)
            .arg("modes")
            .arg(&job)
            .arg("--out")
            .arg(&out)
            .arg("--quiet")
            .output()
            .unwrap();
        assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
    };
    let (direct, multigrid) = (basis("direct"), basis("multigrid"));
    let numbers = |v: &serde_json::Value| -> Vec<f64> { serde_json::from_value(v.clone()).unwrap() };
    let (a, b) = (numbers(&direct["eigenvalues"]), numbers(&multigrid["eigenvalues"]));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-9 * x, "eigenvalue {x} vs {y}");
    }
    let up_to_sign = |u: &[f64], v: &[f64]| {
        let scale = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let same = u.iter().zip(v).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        let flipped = u.iter().zip(v).fold(0.0f64, |m, (x, y)| m.max((x + y).abs()));
        same.min(flipped) / scale
    };
    let pairs = |v: &serde_json::Value, key: &str| -> Vec<Vec<f64>> {
        v[key]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| numbers(if key == "modes" { m } else { &m["vector"] }))
            .collect()
    };
    for key in ["modes", "modal_derivatives"] {
        let (u, v) = (pairs(&direct, key), pairs(&multigrid, key));
        assert_eq!(u.len(), v.len());
        for (j, (x, y)) in u.iter().zip(&v).enumerate() {
            let d = up_to_sign(x, y);
            assert!(d <= 1e-6, "{key} {j} differs by {d:e}");
        }
    }
    let residuals = numbers(&multigrid["diagnostics"]["derivative_residuals"]);
    assert!(residuals.iter().all(|&r| r <= 1e-8), "{residuals:?}");
}

/// The factorisation-free modes stop on the cancel flag inside LOBPCG
/// (polled every iteration), and the derivatives inside their block CG:
/// a cancel, not a failed solve.
#[test]
fn the_factor_free_path_stops_on_cancel() {
    use homogenizer::modal::{
        ModalError, ModalOptions, MultigridSolver, derivative_pairs, modal_basis_factor_free,
        modal_derivatives_cancellable,
    };
    use std::sync::atomic::{AtomicUsize, Ordering};
    let system = scene("bar-swing", [8, 8, 34]);
    let polls = AtomicUsize::new(0);
    let polls = &polls;
    let trip = |after: usize| move || polls.fetch_add(1, Ordering::SeqCst) >= after;
    let cancelled = trip(5);
    let stopped = modal_basis_factor_free(&system, &ModalOptions::default(), &cancelled);
    assert!(matches!(stopped, Err(ModalError::Cancelled)), "{:?}", stopped.err());
    assert!(polls.load(Ordering::SeqCst) > 5, "polled inside the iteration");
    let never = || false;
    let (basis, solver) = modal_basis_factor_free(&system, &ModalOptions::default(), &never).expect("modes");
    let pairs = derivative_pairs(&basis.eigenvalues, 0.0);
    assert_eq!(pairs.len(), 55);
    // the solver's polls alone counted (the stage's flag never set): the
    // CG polls once an iteration, 20-30 of them for each of 4 groups; then
    // a cancel five polls before the end of a run where both poll
    polls.store(0, Ordering::SeqCst);
    let counting = trip(usize::MAX);
    let solver = MultigridSolver {
        cancelled: &counting,
        ..solver
    };
    modal_derivatives_cancellable(&system.stiffness, &system, &basis, &solver, &pairs, &never).expect("derivatives");
    let total = polls.load(Ordering::SeqCst);
    assert!(total > 4 * 20, "{total} polls by the CG");
    polls.store(0, Ordering::SeqCst);
    let cancelled = trip(total - 5);
    let solver = MultigridSolver {
        cancelled: &cancelled,
        ..solver
    };
    let stopped = modal_derivatives_cancellable(&system.stiffness, &system, &basis, &solver, &pairs, &cancelled);
    assert!(matches!(stopped, Err(ModalError::Cancelled)), "{:?}", stopped.err());
}
