//! Issue 14, item 9: the static Newton solve converges at very small loads.
//! Its tolerance was relative only (rtol × the force scale, which shrinks
//! with the load), so at 1e-6 g the residual stalled at roundoff (the
//! internal forces are evaluated from positions, whose rounding does not
//! shrink with the load) above the tolerance: "residual 1.465e-12 N after
//! 10 Newton iterations" at 1e-5 g on bar-sag.

use homogenizer::job::{fine_model, fixed_vertices};
use homogenizer::scenes::Scene;
use homogenizer::simulate::{Held, SimSettings, Simulator, StaticOptions};

fn sag(scale: f64, cells: [usize; 3]) -> Vec<f64> {
    let job = Scene::BarSag.job_with_fine_cells(cells);
    let model = fine_model(&job).unwrap();
    let fixed = fixed_vertices(&job);
    let settings = SimSettings {
        gravity: [-9.81 * scale, 0.0, 0.0],
        ..SimSettings::default()
    };
    let sim = Simulator::new(model, &fixed, settings).unwrap();
    let (u, _) = sim
        .static_solve(&Held::none(), &StaticOptions::default())
        .unwrap_or_else(|e| panic!("gravity {scale} g: {e}"));
    u
}

#[test]
fn bar_sag_converges_at_a_millionth_of_gravity() {
    for cells in [[2, 2, 8], [3, 3, 13]] {
        // 1e-4 g converged before; the response is linear from there down
        let reference = sag(1e-4, cells);
        let size = reference.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(size > 0.0);
        for scale in [1e-5, 1e-6] {
            let tiny = sag(scale, cells);
            let err = tiny
                .iter()
                .zip(&reference)
                .fold(0.0f64, |m, (a, b)| m.max((a / scale - b / 1e-4).abs()));
            assert!(
                err <= 1e-3 * size / 1e-4,
                "{cells:?} at {scale} g: {err:e} of {:e}",
                size / 1e-4
            );
        }
    }
}
