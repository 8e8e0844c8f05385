//! The frequency validation: exact on an identity coarse mesh, and the
//! ordering of methods on a small layered bar.

use homogenizer::job::{MeshSpec, MethodName};
use homogenizer::pipeline::run;
use homogenizer::scenes::Scene;
use homogenizer::validate::{coarse_model, fine_reference, frequency_report};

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
    let result = run(&job, None, &|_, _| {}).unwrap();
    let (fine, basis) = fine_reference(&job, 6).unwrap();
    let report = frequency_report(&job, &fine, &basis, &coarse_model(&result).unwrap()).unwrap();
    assert!(report.max <= 1e-6, "{report:?}");
    for p in &report.pairs {
        assert!(p.mac > 1.0 - 1e-6, "{p:?}");
    }
}

#[test]
fn fitted_methods_beat_plain_averaging_on_a_layered_bar() {
    let mut errors = Vec::new();
    for method in [MethodName::NonlinearModal, MethodName::Average] {
        let mut job = Scene::BarSwing.job_with_fine_cells([4, 4, 17]);
        job.method.name = method;
        let result = run(&job, None, &|_, _| {}).unwrap();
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
