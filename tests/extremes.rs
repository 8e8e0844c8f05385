//! The extremes of BENCHMARKS.md: each gives a finite, positive-definite
//! result or a clear error, never NaN or a panic.

mod common;

use common::*;
use homogenizer::job::{CoarseGrid, FineMesh, FixedSpec, Job, MeshSpec, Method, load_job};
use homogenizer::material::IsotropicMaterial;
use homogenizer::mesh::{TetMesh, grid};
use homogenizer::pipeline::{RunOptions, run};
use homogenizer::result::HomogenizationResult;
use nalgebra::{Matrix6, SymmetricEigen, Vector3};

const SIZE: [f64; 3] = [0.1, 0.1, 0.3];

fn mat(e: f64, nu: f64) -> IsotropicMaterial {
    IsotropicMaterial {
        youngs_modulus: e,
        poisson_ratio: nu,
        density: 1000.0,
    }
}

/// A 2x2x6 bar clamped at z = 0 with alternating layers of `a` and `b`.
fn layered_job(a: IsotropicMaterial, b: IsotropicMaterial) -> Job {
    let mesh = grid(&unit_box(SIZE), [2, 2, 6]);
    job_from(
        &mesh,
        vec![a, b],
        Some(|mesh: &TetMesh, t: usize| ((mesh.tet_centroid(t).z / 0.05) as usize) % 2),
    )
}

fn job_from(mesh: &TetMesh, materials: Vec<IsotropicMaterial>, pick: Option<fn(&TetMesh, usize) -> usize>) -> Job {
    Job {
        fine_mesh: FineMesh {
            vertices: mesh.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
            tets: mesh.tets.clone(),
            element_materials: pick.map(|f| (0..mesh.num_tets()).map(|t| f(mesh, t)).collect()),
            materials,
            ..FineMesh::default()
        },
        coarse_mesh: None,
        coarse_grid: Some(CoarseGrid { cells: [1, 1, 2] }),
        fixed: Some(FixedSpec {
            vertices: None,
            bbox: Some(homogenizer::job::FixedBox {
                min: [-1.0, -1.0, -1e-9],
                max: [1.0, 1.0, 1e-9],
            }),
        }),
        method: Method {
            modes: 6,
            ..Method::default()
        },
        validation: None,
        scene: None,
    }
}

/// Validates through the JSON text (as a client would send it) and runs.
fn run_job(job: &Job) -> HomogenizationResult {
    let job = load_job(&serde_json::to_string(job).unwrap()).expect("valid job");
    run(&job, &RunOptions::default()).expect("pipeline runs")
}

fn assert_finite_spd(result: &HomogenizationResult, what: &str) {
    assert!(!result.elements.is_empty());
    for (p, e) in result.elements.iter().enumerate() {
        let c = Matrix6::from_fn(|i, j| e.elasticity[i][j]);
        assert!(
            c.iter().all(|x| x.is_finite()),
            "{what}: element {p} has non-finite entries"
        );
        assert!(
            e.density.is_finite() && e.density > 0.0,
            "{what}: element {p} density {}",
            e.density
        );
        let min = SymmetricEigen::new(c).eigenvalues.min();
        assert!(min > 0.0, "{what}: element {p} min eigenvalue {min:e}");
    }
    assert!(
        result.modes.frequencies_hz.iter().all(|f| f.is_finite() && *f > 0.0),
        "{what}: {:?}",
        result.modes
    );
}

#[test]
fn stiffness_contrast_of_1e6() {
    let result = run_job(&layered_job(mat(1e2, 0.3), mat(1e8, 0.3)));
    assert_finite_spd(&result, "contrast 1e6");
}

#[test]
fn nearly_incompressible_and_auxetic_materials() {
    for nu in [0.49, 0.499, -0.5] {
        let result = run_job(&layered_job(mat(1e6, nu), mat(1e5, nu)));
        assert_finite_spd(&result, &format!("nu = {nu}"));
    }
}

#[test]
fn one_coarse_element_over_the_whole_mesh() {
    let mut job = layered_job(mat(1e6, 0.4), mat(1e5, 0.4));
    job.coarse_grid = None;
    job.coarse_mesh = Some(MeshSpec {
        vertices: vec![
            [-0.05, -0.05, -0.05],
            [0.4, -0.05, -0.05],
            [-0.05, 0.4, -0.05],
            [-0.05, -0.05, 1.2],
        ],
        tets: vec![[0, 1, 2, 3]],
        ..MeshSpec::default()
    });
    let result = run_job(&job);
    assert_eq!(result.elements.len(), 1);
    assert_finite_spd(&result, "one coarse element");
}

#[test]
fn coarse_mesh_larger_than_the_domain_with_void_elements() {
    let mut job = layered_job(mat(1e6, 0.4), mat(1e5, 0.4));
    job.coarse_grid = None;
    let coarse = grid(
        &homogenizer::mesh::BoundingBox {
            min: Vector3::new(-0.05, -0.05, -0.05),
            max: Vector3::new(0.3, 0.15, 0.35),
        },
        [3, 1, 2],
    );
    job.coarse_mesh = Some(MeshSpec {
        vertices: coarse.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
        tets: coarse.tets,
        ..MeshSpec::default()
    });
    let result = run_job(&job);
    assert_finite_spd(&result, "large coarse mesh");
    assert!(
        result.warnings.iter().any(|w| w.contains("extrapolated")),
        "{:?}",
        result.warnings
    );
    assert!(
        result.warnings.iter().any(|w| w.contains("overlap no fine material")),
        "{:?}",
        result.warnings
    );
    assert!(result.elements.iter().any(|e| e.fit.method == "void"));
}

#[test]
fn sliver_fine_tets() {
    let mut mesh = grid(&unit_box(SIZE), [2, 2, 6]);
    // squash the vertex layer k = 3 onto k = 2 + 1e-4 of a cell: aspect ratio ~1e4
    let h = SIZE[2] / 6.0;
    for v in &mut mesh.vertices {
        if (v.z - 3.0 * h).abs() < 1e-9 {
            v.z = 2.0 * h + 1e-4 * h;
        }
    }
    let job = job_from(&mesh, vec![mat(1e6, 0.4)], None);
    assert_finite_spd(&run_job(&job), "slivers");
}

#[test]
fn strain_levels_1e_8_and_1() {
    for levels in [vec![1e-8], vec![1.0], vec![1e-8, 1.0]] {
        let mut job = layered_job(mat(1e6, 0.4), mat(1e5, 0.4));
        job.method.strain_levels = levels.clone();
        assert_finite_spd(&run_job(&job), &format!("strain levels {levels:?}"));
    }
}

#[test]
fn free_floating_body() {
    let mut job = layered_job(mat(1e6, 0.4), mat(1e5, 0.4));
    job.fixed = None;
    let result = run_job(&job);
    assert_eq!(result.diagnostics.rigid_modes_skipped, 6);
    assert_finite_spd(&result, "free-floating");
}

#[test]
fn disconnected_components_duplicate_and_unreferenced_vertices() {
    let bar = grid(&unit_box(SIZE), [1, 1, 3]);
    let mut vertices = bar.vertices.clone();
    let mut tets = bar.tets.clone();
    let off = vertices.len();
    // a second bar beside the first (its own component), not touching it
    vertices.extend(bar.vertices.iter().map(|v| v + Vector3::new(0.2, 0.0, 0.0)));
    tets.extend(bar.tets.iter().map(|t| t.map(|v| v + off)));
    // a duplicate of vertex 0 and an unreferenced vertex
    vertices.push(bar.vertices[0]);
    vertices.push(Vector3::new(5.0, 5.0, 5.0));
    let mesh = TetMesh::new(vertices, tets);
    let mut job = job_from(&mesh, vec![mat(1e6, 0.4)], None);
    job.coarse_grid = Some(CoarseGrid { cells: [2, 1, 2] });
    let checked = load_job(&serde_json::to_string(&job).unwrap()).unwrap();
    let warnings = checked.warnings();
    assert!(
        warnings.iter().any(|w| w.message.contains("unreferenced")),
        "{warnings:?}"
    );
    assert!(
        warnings.iter().any(|w| w.message.contains("disconnected")),
        "{warnings:?}"
    );
    let result = run(&checked, &RunOptions::default()).unwrap();
    assert_finite_spd(&result, "two components");
}

/// Stiffness contrast 3e4 on bar-swing's layers at 6x6x26: the harmonic
/// fields' projected CG stalls on roundoff near 3e-5. Those fields must
/// still be accepted (at the old 1e-6 bar they were refused, and the fit fell
/// back to the Voigt average: freq_err 5.1 % mean instead of 1.1 % on the
/// 8x8x34 scene); each is finite, free of rigid motion and not zero. With
/// ν = 0.499 besides, the axial field's residual stays at ~5e-4 after the
/// CG's 500 iterations, its backward error at ~4e-11: accepted by the
/// backward error (refused, the 8x8x34 scene read 18 % mean / 38 % max;
/// accepted, 0.96 / 1.9 %).
#[test]
fn harmonic_fields_at_stiffness_contrast_3e4_are_accepted() {
    for scene in ["contrast-30000", "contrast-30000/poisson=0.499"] {
        harmonic_fields_are_accepted(scene);
    }
}

fn harmonic_fields_are_accepted(scene: &str) {
    let job = homogenizer::scenes::scene_job(scene, Some([6, 6, 26])).unwrap();
    let fine = homogenizer::job::fine_model(&job).unwrap();
    let fields = homogenizer::fit::harmonic_displacements(&fine, &|| false)
        .unwrap_or_else(|e| panic!("{scene}: harmonic fields: {e}"));
    assert_eq!(fields.len(), 6);
    for (k, u) in fields.iter().enumerate() {
        assert!(u.iter().all(|x| x.is_finite()), "{scene}: field {k}");
        let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(norm > 0.0, "{scene}: field {k} is zero");
        // no net translation: the fields are M-orthogonal to the rigid
        // motions (tᵀ M u = 0 for the three translations t)
        let mu = fine.mass_times(u);
        let mu_norm = mu.iter().map(|x| x * x).sum::<f64>().sqrt();
        let mean: Vec<f64> = (0..3)
            .map(|i| mu.iter().skip(i).step_by(3).sum::<f64>().abs())
            .collect();
        assert!(
            mean.iter().all(|m| *m < 1e-9 * mu_norm * (u.len() as f64).sqrt()),
            "{scene}: field {k}: {mean:?} against |Mu| {mu_norm:e}"
        );
    }
}

/// Vega's turtle on a 4x4x4 grid: one partly-empty element's normal matrix
/// is so near singular that the log-barrier's last centring stage (mu
/// 1.5e-16) stalls; the fit used to fail the whole job there. The last
/// centred point (duality gap <= 1e-8 of the objective) is now its answer,
/// and the scene reads the usual accuracy.
#[test]
fn a_barrier_stage_that_roundoff_stalls_ends_at_the_last_centred_point() {
    use homogenizer::accuracy::{coarse_model, fine_reference, frequency_report};
    let job = homogenizer::scenes::scene_job("turtle-4x4x4", None).unwrap();
    let result = run_job(&job);
    assert_finite_spd(&result, "turtle-4x4x4");
    let (fine, basis) = fine_reference(&job, 10).unwrap();
    let report = frequency_report(&job, &fine, &basis, &coarse_model(&result).unwrap()).unwrap();
    assert!(report.mean < 0.02 && report.max < 0.03, "{report:?}");
}

/// Stiff inclusions at contrast 1e4 filling 40 % of the bar: the local
/// fits are far off (freq_err ~40 % before the correction) and the
/// correction needs log-changes of a factor 1e3 in some elements. With the
/// whole step scaled by its largest element's change it was still falling
/// at the former cap of 100 iterations; with the trust region per element
/// it converges (105 iterations on this grid) and the spectrum is matched.
#[test]
fn a_correction_that_needs_large_changes_converges() {
    use homogenizer::accuracy::{coarse_model, fine_reference, frequency_report};
    let job = homogenizer::scenes::scene_job("inclusions/contrast=10000/fraction=0.4", Some([6, 6, 26])).unwrap();
    let result = run_job(&job);
    assert_finite_spd(&result, "inclusions at contrast 1e4");
    let report = result.diagnostics.correction.as_ref().expect("a correction report");
    assert!(report.stop.starts_with("converged"), "{}", report.stop);
    assert!(
        !result.warnings.iter().any(|w| w.contains("max_iterations")),
        "{:?}",
        result.warnings
    );
    assert!(
        !result.warnings.iter().any(|w| w.contains("still")),
        "{:?}",
        result.warnings
    );
    let (fine, basis) = fine_reference(&job, 10).unwrap();
    let freq = frequency_report(&job, &fine, &basis, &coarse_model(&result).unwrap()).unwrap();
    assert!(freq.mean < 0.02 && freq.max < 0.04, "{freq:?}");
}

/// Vega's turtle under a 2x2x2 grid (27 coarse vertices for ten modes):
/// the correction converges, but a trained mode stays over 5 % off, and
/// the result says so and names the remedy instead of looking converged.
#[test]
fn a_coarse_mesh_too_coarse_for_the_spectrum_says_so() {
    let job = homogenizer::scenes::scene_job("turtle-2x2x2", None).unwrap();
    let result = run_job(&job);
    assert_finite_spd(&result, "turtle-2x2x2");
    let report = result.diagnostics.correction.as_ref().expect("a correction report");
    assert!(report.stop.starts_with("converged"), "{}", report.stop);
    let worst = report.frequency_error_after.iter().copied().fold(0.0, f64::max);
    assert!(worst > 0.05, "{report:?}");
    let warning = result
        .warnings
        .iter()
        .find(|w| w.contains("is still"))
        .unwrap_or_else(|| panic!("{:?}", result.warnings));
    assert!(
        warning.contains(&format!("{:.1} %", 100.0 * worst)) && warning.contains("finer coarse grid"),
        "{warning}"
    );
}
