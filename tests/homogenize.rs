//! Homogenization end to end on small jobs: identity coarse mesh, the
//! baselines' exact cases, invariances, constraints, the extremes.

mod common;

use common::*;
use homogenizer::job::{Constraint, FineMesh, FixedSpec, Job, MeshSpec, Method, MethodName, ValidJob};
use homogenizer::material::{IsotropicMaterial, bond_matrix};
use homogenizer::mesh::{TetMesh, grid};
use homogenizer::pipeline::{DirCache, RunOptions, fine_stage, run};
use homogenizer::result::HomogenizationResult;
use nalgebra::{Matrix6, Rotation3, SymmetricEigen, Vector3};

fn spec(mesh: &TetMesh) -> MeshSpec {
    MeshSpec {
        vertices: mesh.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
        tets: mesh.tets.clone(),
        ..MeshSpec::default()
    }
}

/// A clamped (bottom layer fixed) bar with random materials per tet.
fn random_job(cells: [usize; 3], size: [f64; 3], seed: u64, coarse: TetMesh, modes: usize) -> Job {
    let mut rng = Rng::new(seed);
    let mesh = jittered_grid(cells, size, 0.15, &mut rng);
    let materials: Vec<IsotropicMaterial> = (0..4).map(|_| random_isotropic(&mut rng)).collect();
    let element_materials = (0..mesh.num_tets())
        .map(|_| (rng.uniform() * 4.0) as usize % 4)
        .collect();
    let fixed: Vec<usize> = (0..(cells[0] + 1) * (cells[1] + 1)).collect();
    Job {
        fine_mesh: FineMesh {
            vertices: spec(&mesh).vertices,
            tets: mesh.tets,
            materials,
            element_materials: Some(element_materials),
            ..FineMesh::default()
        },
        coarse_mesh: Some(spec(&coarse)),
        coarse_grid: None,
        fixed: Some(FixedSpec {
            vertices: Some(fixed),
            bbox: None,
        }),
        method: Method {
            modes,
            ..Method::default()
        },
        validation: None,
        scene: None,
    }
}

fn tensor(rows: &[[f64; 6]; 6]) -> Matrix6<f64> {
    Matrix6::from_fn(|i, j| rows[i][j])
}

fn run_ok(job: &Job) -> HomogenizationResult {
    let report = homogenizer::job::validate(job);
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    run(&ValidJob::new(job.clone()).unwrap(), &RunOptions::default()).expect("pipeline runs")
}

fn assert_sane(result: &HomogenizationResult, what: &str) {
    for (p, e) in result.elements.iter().enumerate() {
        let c = tensor(&e.elasticity);
        assert!(
            c.iter().all(|x| x.is_finite()) && e.density.is_finite() && e.density > 0.0,
            "{what}: element {p}"
        );
        assert!(
            (c - c.transpose()).norm() <= 1e-12 * c.norm(),
            "{what}: element {p} not symmetric"
        );
        let min = SymmetricEigen::new(c).eigenvalues.min();
        assert!(
            min > 0.0,
            "{what}: element {p} not positive definite (min eigenvalue {min:e})"
        );
    }
}

#[test]
fn identity_coarse_mesh_gives_back_every_fine_tensor() {
    for constraint in [Constraint::Spd, Constraint::Paper] {
        let mut job = random_job([2, 2, 3], [0.3, 0.3, 0.6], 1, TetMesh::new(vec![], vec![]), 6);
        job.coarse_mesh = Some(MeshSpec {
            vertices: job.fine_mesh.vertices.clone(),
            tets: job.fine_mesh.tets.clone(),
            ..MeshSpec::default()
        });
        job.method.constraint = constraint;
        if constraint == Constraint::Paper {
            // entries >= 0 cannot represent an auxetic material (λ < 0)
            job.fine_mesh
                .materials
                .iter_mut()
                .for_each(|m| m.poisson_ratio = m.poisson_ratio.abs());
        }
        let result = run_ok(&job);
        let model = homogenizer::job::fine_model(&job).unwrap();
        for (p, e) in result.elements.iter().enumerate() {
            let expected = model.law(p).tensor().0;
            let err = (tensor(&e.elasticity) - expected).norm() / expected.norm();
            assert!(
                err <= 1e-6,
                "{constraint:?}: element {p} off by {err:e}: {:?}\n{}\n{}",
                e.fit,
                tensor(&e.elasticity),
                expected
            );
            assert!((e.density - model.densities[p]).abs() <= 1e-12 * model.densities[p]);
        }
        // every coarse tet is one fine tet: Voigt = Reuss = C, within roundoff
        let b = result.diagnostics.tensor_bounds.as_ref().expect("bounds reported");
        assert!(
            (b.above_voigt_max - 1.0).abs() <= 1e-5 && (b.below_reuss_min - 1.0).abs() <= 1e-5,
            "{constraint:?}: {b:?}"
        );
        assert_eq!(b.overly_stiff, 0);
        // the coarse model is the fine one: its unit-gravity responses
        // project on the fine modes exactly as the fine responses do
        if constraint == Constraint::Spd {
            let c = result.diagnostics.correction.as_ref().expect("the default corrects");
            let before = c.response_error_before.expect("response rows on by default");
            assert!(before <= 1e-5, "response error {before:e} on the identity coarse mesh");
            assert!(c.response_error_after.unwrap() <= before.max(1e-9));
        }
    }
}

#[test]
fn spd_results_are_positive_definite_above_their_floor() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let job = random_job([3, 3, 6], [0.3, 0.3, 0.6], 2, coarse, 8);
    let result = run_ok(&job);
    assert_sane(&result, "spd");
    for e in &result.elements {
        assert!(
            e.fit.min_eigenvalue >= e.fit.eigenvalue_floor * (1.0 - 1e-6),
            "{:?}",
            e.fit
        );
        assert!(e.fit.eigenvalue_floor > 0.0);
        assert!(e.fit.relative_residual.is_some_and(|r| r.is_finite()));
    }
}

#[test]
fn paper_results_satisfy_the_paper_constraints() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let mut job = random_job([3, 3, 6], [0.3, 0.3, 0.6], 3, coarse, 8);
    job.method.constraint = Constraint::Paper;
    let result = run_ok(&job);
    for (p, e) in result.elements.iter().enumerate() {
        let c = tensor(&e.elasticity);
        let scale = c.norm();
        assert!(
            c.iter().all(|&x| x >= -1e-10 * scale),
            "element {p}: negative entry in {c}"
        );
        assert!((c - c.transpose()).norm() <= 1e-12 * scale);
        assert!(c.determinant().abs() > 0.0, "element {p}: singular");
    }
}

#[test]
fn scaling_lengths_leaves_c_unchanged_and_scaling_stiffness_scales_it() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let base_job = random_job([2, 2, 4], [0.3, 0.3, 0.6], 4, coarse, 6);
    let base = run_ok(&base_job);
    for length in [1e-3, 1e3] {
        let mut job = base_job.clone();
        let scale_points =
            |pts: &mut Vec<[f64; 3]>| pts.iter_mut().for_each(|p| p.iter_mut().for_each(|x| *x *= length));
        scale_points(&mut job.fine_mesh.vertices);
        scale_points(&mut job.coarse_mesh.as_mut().unwrap().vertices);
        let scaled = run_ok(&job);
        for (a, b) in base.elements.iter().zip(&scaled.elements) {
            let err = (tensor(&a.elasticity) - tensor(&b.elasticity)).norm() / tensor(&a.elasticity).norm();
            assert!(err <= 1e-6, "length x{length}: C changed by {err:e}");
        }
    }
    let mut job = base_job.clone();
    job.fine_mesh.materials.iter_mut().for_each(|m| m.youngs_modulus *= 1e6);
    let stiff = run_ok(&job);
    for (a, b) in base.elements.iter().zip(&stiff.elements) {
        let err = (tensor(&a.elasticity) * 1e6 - tensor(&b.elasticity)).norm() / (tensor(&a.elasticity).norm() * 1e6);
        assert!(err <= 1e-6, "E x1e6: C off by {err:e}");
    }
}

#[test]
fn rotating_the_problem_rotates_c_by_the_bond_matrix() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let base_job = random_job([2, 2, 4], [0.3, 0.3, 0.6], 5, coarse, 6);
    let base = run_ok(&base_job);
    let rot = Rotation3::from_euler_angles(0.7, -0.4, 2.2);
    let mut job = base_job.clone();
    let turn = |pts: &mut Vec<[f64; 3]>| {
        pts.iter_mut().for_each(|p| {
            let v = rot * Vector3::from(*p);
            *p = [v.x, v.y, v.z];
        })
    };
    turn(&mut job.fine_mesh.vertices);
    turn(&mut job.coarse_mesh.as_mut().unwrap().vertices);
    let rotated = run_ok(&job);
    let m = bond_matrix(rot.matrix());
    for (p, (a, b)) in base.elements.iter().zip(&rotated.elements).enumerate() {
        let expected = m * tensor(&a.elasticity) * m.transpose();
        let err = (expected - tensor(&b.elasticity)).norm() / expected.norm();
        assert!(err <= 1e-6, "element {p}: rotated C off by {err:e}");
    }
}

fn homogeneous_bar(method: MethodName, coarse_cells: [usize; 3]) -> (Job, Matrix6<f64>) {
    let size = [0.1, 0.1, 0.4];
    let fine = grid(&unit_box(size), [4, 4, 12]);
    let mat = IsotropicMaterial {
        youngs_modulus: 1e6,
        poisson_ratio: 0.3,
        density: 1000.0,
    };
    let fixed = (0..fine.num_vertices())
        .filter(|&v| fine.vertices[v].z > 0.4 - 1e-9)
        .collect();
    let job = Job {
        fine_mesh: FineMesh {
            vertices: spec(&fine).vertices,
            tets: fine.tets.clone(),
            materials: vec![mat],
            element_materials: None,
            ..FineMesh::default()
        },
        coarse_mesh: None,
        coarse_grid: Some(homogenizer::job::CoarseGrid { cells: coarse_cells }),
        fixed: Some(FixedSpec {
            vertices: Some(fixed),
            bbox: None,
        }),
        method: Method {
            name: method,
            modes: 8,
            ..Method::default()
        },
        validation: None,
        scene: None,
    };
    (job, mat.lame().tensor().0)
}

#[test]
fn baselines_give_back_a_homogeneous_material_exactly() {
    for method in [MethodName::Average, MethodName::Kharevych] {
        let (job, iso) = homogeneous_bar(method, [1, 1, 3]);
        let result = run_ok(&job);
        for (p, e) in result.elements.iter().enumerate() {
            let err = (tensor(&e.elasticity) - iso).norm() / iso.norm();
            assert!(err <= 1e-8, "{method:?}: element {p} off by {err:e}");
        }
    }
}

/// `method.correction.max_iterations` is a cap: a correction cut short says
/// so in the warnings (not a silent, looser result), and the default cap
/// lets it run to its convergence test and a lower objective.
/// The correction's shape-only modes (`method.correction.shape_modes`
/// above `method.modes`): the modal analysis finds them, the correction
/// matches their Rayleigh quotients (no eigenvalue row, no coarse
/// partner), and everything else sees the training modes alone: the
/// result's modes, the derivatives, the eigenvalue rows. The default has
/// none.
#[test]
fn shape_only_modes_reach_the_correction_alone() {
    let (mut job, _) = homogeneous_bar(MethodName::NonlinearModal, [2, 2, 6]);
    let modes = job.method.modes;
    let by_default = run_ok(&job);
    let mut spec = job.method.correction_or_default();
    spec.shape_modes = Some(modes + 6);
    job.method.correction = Some(spec);
    let with = run_ok(&job);
    for (r, shaped) in [(&by_default, modes), (&with, modes + 6)] {
        let c = r.diagnostics.correction.as_ref().expect("a correction report");
        assert_eq!((c.trained_modes, c.shape_modes), (modes, shaped));
        assert_eq!((c.frequency_error_after.len(), c.mac_after.len()), (modes, modes));
        assert_eq!(c.shape_error_after.len(), shaped);
        assert_eq!(r.modes.eigenvalues.len(), modes);
        assert!(c.shape_error_after.iter().all(|e| e.is_finite()));
        assert_sane(r, "shape-only modes");
    }
    // the training modes and their derivatives are the same in both
    assert_eq!(
        by_default.diagnostics.modal_derivatives,
        with.diagnostics.modal_derivatives
    );
    for (a, b) in by_default.modes.eigenvalues.iter().zip(&with.modes.eigenvalues) {
        assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
    }
    // fewer modes matched: shape rows on those alone, as before the option
    let mut spec = job.method.correction_or_default();
    (spec.modes, spec.shape_modes) = (Some(4), None);
    job.method.correction = Some(spec);
    let four = run_ok(&job);
    let c = four.diagnostics.correction.as_ref().unwrap();
    assert_eq!((c.trained_modes, c.shape_modes, c.shape_error_after.len()), (4, 4, 4));
    // and the extra modes' rows moved the result
    let moved = by_default
        .elements
        .iter()
        .zip(&with.elements)
        .any(|(a, b)| (tensor(&a.elasticity) - tensor(&b.elasticity)).norm() > 1e-6 * tensor(&b.elasticity).norm());
    assert!(moved, "the shape-only rows changed no tensor");
}

#[test]
fn a_correction_cut_at_its_cap_warns_and_the_default_converges() {
    let (mut job, _) = homogeneous_bar(MethodName::NonlinearModal, [1, 1, 3]);
    let mut spec = job.method.correction_or_default();
    // the cap's semantics, without the response rows: on this 18-tet coarse
    // bar they keep lowering the objective by more than 0.1 % a step past
    // 100 iterations (a bar that coarse cannot answer the loads' responses)
    spec.response_weight = 0.0;
    spec.max_iterations = 1;
    job.method.correction = Some(spec.clone());
    let capped = run_ok(&job);
    let cut = capped.diagnostics.correction.as_ref().expect("a correction report");
    assert_eq!((cut.iterations, cut.stop.as_str()), (1, "iteration cap"));
    assert!(
        capped.warnings.iter().any(|w| w.contains("max_iterations (1)")),
        "{:?}",
        capped.warnings
    );
    spec.max_iterations = homogenizer::fit::DEFAULT_CORRECTION_ITERATIONS;
    job.method.correction = Some(spec);
    let full = run_ok(&job);
    let done = full.diagnostics.correction.as_ref().unwrap();
    assert!(done.stop.starts_with("converged"), "{}", done.stop);
    assert!(done.iterations > 1 && done.objective_final < cut.objective_final);
    assert!(
        !full.warnings.iter().any(|w| w.contains("max_iterations")),
        "{:?}",
        full.warnings
    );
}

/// A homogeneous bar on a coarser grid does not come back isotropic, and
/// should not: the training modes bend the bar, the coarse linear tets lock
/// in bending (spurious shear in the coarse strain), so the fit softens the
/// shear entries, while the fine strain varies inside each coarse element
/// (energy the coarse constant strain does not see), so the fit stiffens
/// the normal entries the modes excite. What must hold: the fit matches the
/// fine energies better than the isotropic tensor itself (it minimises that
/// residual, the isotropic tensor being feasible), and the deviation stays
/// within what we measured with the default (uniform) weighting: median
/// 0.65 / 0.45, max 1.65 / 1.70 of ‖C_iso‖ for the 1x1x3 / 2x2x6 grids (eq. 3
/// weights: 0.68 / 0.47, 1.17 / 2.31).
#[test]
fn homogeneous_material_on_a_coarser_grid_deviates_boundedly_and_fits_better_than_isotropic() {
    for (cells, median_bound, max_bound) in [([1, 1, 3], 0.8, 2.0), ([2, 2, 6], 0.6, 2.5)] {
        let (mut job, iso) = homogeneous_bar(MethodName::NonlinearModal, cells);
        // the local fit alone: the global correction then moves the tensors
        // further on purpose (a coarse tet is too stiff in bending)
        job.method.correction = Some(homogenizer::job::CorrectionSpec::none());
        job.method.harmonic_weight = 0.0;
        let result = run_ok(&job);
        assert_sane(&result, "homogeneous");
        let mut devs: Vec<f64> = result
            .elements
            .iter()
            .map(|e| (tensor(&e.elasticity) - iso).norm() / iso.norm())
            .collect();
        devs.sort_by(f64::total_cmp);
        let (median, max) = (devs[devs.len() / 2], devs[devs.len() - 1]);
        eprintln!("coarse {cells:?}: deviation from the isotropic tensor median {median:.3}, max {max:.3}");
        assert!(
            median <= median_bound && max <= max_bound,
            "{cells:?}: median {median}, max {max}"
        );
        for (p, e) in result.elements.iter().enumerate() {
            let (fit, prior) = (e.fit.relative_residual.unwrap(), e.fit.prior_relative_residual.unwrap());
            assert!(
                fit <= prior * (1.0 + 1e-6),
                "element {p}: fit residual {fit} above the isotropic {prior}"
            );
        }
    }
}

#[test]
fn the_cache_skips_the_fine_stages_and_changes_nothing() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let job = random_job([2, 2, 4], [0.3, 0.3, 0.6], 6, coarse, 5);
    let dir = std::env::temp_dir().join(format!("homogenizer-cache-{}", std::process::id()));
    let cache = DirCache::new(&dir);
    let options = RunOptions {
        cache: Some(&cache),
        ..RunOptions::default()
    };
    let valid = ValidJob::new(job.clone()).unwrap();
    let first = run(&valid, &options).unwrap();
    let second = run(&valid, &options).unwrap();
    assert!(!first.diagnostics.cache_hit && second.diagnostics.cache_hit);
    assert_eq!(first.elements, second.elements);
    // another coarse mesh reuses the same fine stages
    let mut other = job.clone();
    other.coarse_mesh = Some(spec(&grid(&unit_box([0.3, 0.3, 0.6]), [2, 1, 2])));
    assert!(
        run(&ValidJob::new(other).unwrap(), &options)
            .unwrap()
            .diagnostics
            .cache_hit
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn flipping_the_sign_of_a_mode_changes_nothing() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let job = random_job([2, 2, 4], [0.3, 0.3, 0.6], 8, coarse.clone(), 5);
    let fine = fine_stage(&ValidJob::new(job.clone()).unwrap(), &RunOptions::default()).unwrap();
    let (basis, derivs) = (&fine.data.basis, &fine.data.derivatives);
    // the fine stage's harmonic fields here, the fit's own solve below: the
    // comparison also checks that the two give the same tensors
    assert!(fine.data.harmonic.is_some(), "the defaults read the harmonic fields");
    let base = homogenizer::fit::homogenize(
        &fine.model,
        &coarse,
        &job.method.fit_options(),
        Some((basis, derivs)),
        fine.data.harmonic.as_deref(),
        &|_, _| {},
        &|| false,
    )
    .unwrap();
    for flip in [0, 3] {
        let mut b = basis.clone();
        b.modes[flip].iter_mut().for_each(|x| *x = -*x);
        let mut d = derivs.clone();
        for x in &mut d {
            // Φ_jk is bilinear in (ψ_j, ψ_k): it flips when exactly one index is flipped
            if (x.pair.0 == flip) != (x.pair.1 == flip) {
                x.vector.iter_mut().for_each(|v| *v = -*v);
            }
        }
        let flipped = homogenizer::fit::homogenize(
            &fine.model,
            &coarse,
            &job.method.fit_options(),
            Some((&b, &d)),
            None,
            &|_, _| {},
            &|| false,
        )
        .unwrap();
        for (p, (a, f)) in base.elements.iter().zip(&flipped.elements).enumerate() {
            let err = (tensor(&a.elasticity) - tensor(&f.elasticity)).norm() / tensor(&a.elasticity).norm();
            assert!(err <= 1e-9, "mode {flip} flipped: element {p} changed by {err:e}");
        }
    }
}

#[test]
fn a_cancelled_job_stops_with_a_cancelled_error() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let job = random_job([2, 2, 4], [0.3, 0.3, 0.6], 9, coarse, 4);
    let calls = std::sync::atomic::AtomicUsize::new(0);
    // cancel at the third poll: after the fine stages started
    let cancelled = || calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst) >= 2;
    let options = RunOptions {
        cancel: Some(&cancelled),
        ..RunOptions::default()
    };
    match run(&ValidJob::new(job).unwrap(), &options) {
        Err(e) => assert!(e.to_string().contains("cancelled during"), "{e}"),
        Ok(_) => panic!("a cancelled job must not produce a result"),
    }
}

#[test]
fn a_cancel_during_the_fit_is_a_cancel_not_a_homogenization_failure() {
    let coarse = grid(&unit_box([0.3, 0.3, 0.6]), [1, 1, 2]);
    let job = random_job([2, 2, 4], [0.3, 0.3, 0.6], 9, coarse, 4);
    let in_fit = std::sync::atomic::AtomicBool::new(false);
    let progress = |stage: &str, _: f64| {
        if stage == "fit" || stage == "overlaps" {
            in_fit.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    };
    let cancelled = || in_fit.load(std::sync::atomic::Ordering::SeqCst);
    let options = RunOptions {
        progress: Some(&progress),
        cancel: Some(&cancelled),
        ..RunOptions::default()
    };
    match run(&ValidJob::new(job).unwrap(), &options) {
        Err(homogenizer::pipeline::PipelineError::Cancelled { stage }) => {
            assert!(["overlaps", "transfer", "fit"].contains(&stage), "{stage}")
        }
        Err(e) => panic!("expected PipelineError::Cancelled, got {e:?}"),
        Ok(_) => panic!("a cancelled job must not produce a result"),
    }
}
