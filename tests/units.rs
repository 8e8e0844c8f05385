//! The same body in other units: lengths x L, Young's moduli x S, densities
//! x R, and the load case carried along (gravity x S/(R L), held
//! displacements x L, time x L sqrt(R/S)), is the same physics. Every
//! unit-free number of the pipeline and of its validation must not move:
//! the fitted tensors (x S), the correction's iterations, the frequency
//! errors, the held state's and the trajectory's errors. An absolute
//! tolerance anywhere (a residual in newtons, a step in metres, a bound in
//! seconds) shows here as a difference between unit systems.

use homogenizer::accuracy::bench::{FineSide, evaluate};
use homogenizer::job::{CoarseGrid, Job};
use homogenizer::scenes::Scene;

fn scaled(job: &Job, l: f64, s: f64, r: f64) -> Job {
    let t = l * (r / s).sqrt();
    let mut job = job.clone();
    let len = |p: &mut [f64; 3]| p.iter_mut().for_each(|x| *x *= l);
    job.fine_mesh.vertices.iter_mut().for_each(len);
    for m in &mut job.fine_mesh.materials {
        m.youngs_modulus *= s;
        m.density *= r;
    }
    if let Some(b) = job.fixed.as_mut().and_then(|f| f.bbox.as_mut()) {
        len(&mut b.min);
        len(&mut b.max);
    }
    let case = job.validation.as_mut().expect("a load case");
    case.gravity.iter_mut().for_each(|g| *g *= s / (r * l));
    if let Some(hold) = &mut case.hold {
        len(&mut hold.bbox.min);
        len(&mut hold.bbox.max);
        len(&mut hold.translation);
        if let Some(rot) = &mut hold.rotation {
            len(&mut rot.point);
        }
    }
    case.duration_s *= t;
    case.time_step_s *= t;
    case.rayleigh.mass /= t;
    case.rayleigh.stiffness *= t;
    case.probes.iter_mut().for_each(len);
    job
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!(
        (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-30),
        "{what}: {a:e} against {b:e}"
    );
}

#[test]
fn errors_and_tensors_do_not_depend_on_the_units() {
    // bar-twist's hold (a turn and a stretch) released for 60 steps: the
    // Newton solves of the held state and of every step, on both meshes
    let mut job = Scene::BarTwist.job_with_fine_cells([3, 3, 10]);
    job.coarse_grid = Some(CoarseGrid { cells: [2, 2, 5] });
    job.method.modes = 6;
    let case = job.validation.as_mut().unwrap();
    case.duration_s = 0.06;
    let base_fine = FineSide::new(&job).unwrap();
    let base = evaluate(&job, &base_fine).unwrap();
    assert!(base.traj_err.unwrap() > 1e-3, "a trajectory that compares something");
    // a millimetre body of steel-like stiffness, and a kilometre one of foam
    for (l, s, r) in [(1e-4, 1e5, 8.0), (1e4, 1e-3, 1e-3)] {
        let other = scaled(&job, l, s, r);
        let fine = FineSide::new(&other).unwrap();
        let e = evaluate(&other, &fine).unwrap();
        let what = format!("L x{l:e}, E x{s:e}, rho x{r}");
        eprintln!(
            "{what}: it {:?} / {:?}, freq {:e} / {:e}, stop {:?} / {:?}",
            base.result.diagnostics.correction.as_ref().map(|c| c.iterations),
            e.result.diagnostics.correction.as_ref().map(|c| c.iterations),
            base.frequencies.mean,
            e.frequencies.mean,
            base.result.diagnostics.correction.as_ref().map(|c| c.stop.clone()),
            e.result.diagnostics.correction.as_ref().map(|c| c.stop.clone())
        );
        for (a, b) in base.result.elements.iter().zip(&e.result.elements) {
            let (ca, cb) = (a.elasticity, b.elasticity);
            let norm = ca.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
            let diff = ca
                .iter()
                .flatten()
                .zip(cb.iter().flatten())
                .map(|(x, y)| (x * s - y).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(diff <= 1e-6 * norm * s, "{what}: C off by {:e}", diff / (norm * s));
        }
        let iterations = |ev: &homogenizer::accuracy::bench::Evaluation| {
            ev.result.diagnostics.correction.as_ref().map(|c| c.iterations)
        };
        assert_eq!(iterations(&base), iterations(&e), "{what}: correction iterations");
        close(
            base.frequencies.mean,
            e.frequencies.mean,
            1e-6,
            &format!("{what}: freq_err mean"),
        );
        close(
            base.frequencies.max,
            e.frequencies.max,
            1e-6,
            &format!("{what}: freq_err max"),
        );
        close(
            base.traj_err.unwrap(),
            e.traj_err.unwrap(),
            1e-5,
            &format!("{what}: traj_err"),
        );
        let (ta, tb) = (base.trajectory.as_ref().unwrap(), e.trajectory.as_ref().unwrap());
        close(ta.initial_err, tb.initial_err, 1e-5, &format!("{what}: initial_err"));
        close(ta.envelope_err, tb.envelope_err, 1e-5, &format!("{what}: envelope_err"));
        close(
            ta.first_period_s * l * (r / s).sqrt(),
            tb.first_period_s,
            1e-8,
            &format!("{what}: period"),
        );
    }
}
