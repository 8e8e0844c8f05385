//! The frequency validation: exact on an identity coarse mesh, and the
//! ordering of methods on a small layered bar.

use homogenizer::accuracy::{COARSE_MODES_PER_FINE, RELIABLE_MAC, coarse_model, fine_reference, frequency_report};
use homogenizer::job::{CoarseGrid, MeshSpec, MethodName, ValidJob};
use homogenizer::material::{IsotropicMaterial, StvkLaw};
use homogenizer::pipeline::{RunOptions, run};
use homogenizer::rng::Rng;
use homogenizer::scenes::SOFT;
use homogenizer::scenes::Scene;

#[test]
fn identity_coarse_mesh_has_the_fine_frequencies() {
    let mut job = Scene::BarSwing.job_with_fine_cells([2, 2, 8]);
    job.method.modes = 6;
    job.coarse_grid = None;
    job.coarse_mesh = Some(MeshSpec {
        vertices: job.fine_mesh.vertices.clone(),
        tets: job.fine_mesh.tets.clone(),
        ..MeshSpec::default()
    });
    let result = run(&ValidJob::new(job.clone()).unwrap(), &RunOptions::default()).unwrap();
    let (fine, basis) = fine_reference(&job, 6).unwrap();
    let report = frequency_report(&job, &fine, &basis, &coarse_model(&result).unwrap()).unwrap();
    assert!(report.max <= 1e-6, "{report:?}");
    for p in &report.pairs {
        assert!(p.mac > 1.0 - 1e-6, "{p:?}");
        assert!(p.reliable);
    }
    assert_eq!(report.unreliable, 0);
    assert_eq!(report.coarse_modes, COARSE_MODES_PER_FINE * 6, "3x the fine modes");
}

#[test]
fn pairs_under_mac_half_are_flagged_unreliable() {
    let mut job = Scene::BarSwing.job_with_fine_cells([2, 2, 8]);
    job.coarse_grid = Some(CoarseGrid { cells: [2, 2, 8] });
    job.method.name = MethodName::Average;
    let result = run(&ValidJob::new(job.clone()).unwrap(), &RunOptions::default()).unwrap();
    let (fine, basis) = fine_reference(&job, 10).unwrap();
    let mut coarse = coarse_model(&result).unwrap();
    let good = frequency_report(&job, &fine, &basis, &coarse).unwrap();
    // stiffness scattered over six decades, element by element: the coarse
    // modes localise in the soft elements and match no fine mode's shape
    let mut rng = Rng::new(5);
    let scattered: Vec<StvkLaw> = (0..coarse.mesh.num_tets())
        .map(|_| {
            StvkLaw::Isotropic(
                IsotropicMaterial {
                    youngs_modulus: 10f64.powf(rng.range(2.0, 8.0)),
                    ..SOFT
                }
                .lame(),
            )
        })
        .collect();
    coarse.set_laws(&scattered).unwrap();
    let bad = frequency_report(&job, &fine, &basis, &coarse).unwrap();
    for r in [&good, &bad] {
        assert_eq!(r.pairs.len(), 10);
        assert_eq!(r.coarse_modes, 30);
        for p in &r.pairs {
            assert_eq!(p.reliable, p.mac >= RELIABLE_MAC, "{p:?}");
        }
        assert_eq!(r.unreliable, r.pairs.iter().filter(|p| p.mac < 0.5).count());
    }
    assert_eq!(good.unreliable, 0, "{:?}", good.pairs);
    assert!(bad.unreliable > 0, "{:?}", bad.pairs);
    // every fine mode has its own coarse partner
    let mut partners: Vec<usize> = bad.pairs.iter().map(|p| p.coarse_mode).collect();
    partners.sort_unstable();
    partners.dedup();
    assert_eq!(partners.len(), 10);
}

#[test]
fn fitted_methods_beat_plain_averaging_on_a_layered_bar() {
    let mut errors = Vec::new();
    for method in [MethodName::NonlinearModal, MethodName::Average] {
        let mut job = Scene::BarSwing.job_with_fine_cells([4, 4, 17]);
        job.method.name = method;
        let result = run(&ValidJob::new(job.clone()).unwrap(), &RunOptions::default()).unwrap();
        let (fine, basis) = fine_reference(&job, 10).unwrap();
        let report = frequency_report(&job, &fine, &basis, &coarse_model(&result).unwrap()).unwrap();
        assert!(report.mean.is_finite() && report.pairs.len() == 10);
        eprintln!("{method:?}: freq_err mean {:.3}, max {:.3}", report.mean, report.max);
        errors.push(report.mean);
    }
    assert!(
        errors[0] < 0.5 * errors[1],
        "nonlinear-modal {} vs average {}",
        errors[0],
        errors[1]
    );
}
