//! Horizon-limited trajectory errors and the envelope error on synthetic
//! recorded series: a pure phase shift has a small envelope error and a
//! large traj_err; an amplitude error shows in the envelope.

use std::f64::consts::PI;

use homogenizer::accuracy::horizon::{HORIZONS_S, envelope, envelope_err, traj_err_until, trajectory_metrics};
use homogenizer::accuracy::metrics::displacement_error;

const DT: f64 = 1e-3;
const STEPS: usize = 1000;

/// Two probes swinging along x (and a little along z) at `hz` with
/// amplitude `amp` and phase `phase`, states 0..=STEPS.
fn series(hz: f64, amp: f64, phase: f64) -> Vec<[f64; 3]> {
    (0..=STEPS)
        .flat_map(|k| {
            let t = k as f64 * DT;
            let s = (2.0 * PI * hz * t + phase).cos();
            [[amp * s, 0.0, 0.1 * amp * s], [0.5 * amp * s, 0.0, 0.0]]
        })
        .collect()
}

#[test]
fn a_pure_phase_shift_keeps_the_envelope_and_breaks_traj_err() {
    let (hz, period) = (4.0, 0.25);
    let fine = series(hz, 0.1, 0.0);
    let shifted = series(hz, 0.1, 0.5 * PI);
    let m = trajectory_metrics(&fine, &shifted, 2, DT, period);
    let full = displacement_error(&fine, &shifted);
    assert!(full > 1.0, "traj_err of a quarter-period shift {full}");
    assert!(m.envelope_err < 1e-3, "envelope_err {}", m.envelope_err);
    assert!(m.traj_err_first_period > 1.0);
    assert_eq!(
        m.horizons.iter().map(|h| h.until_s).collect::<Vec<_>>(),
        HORIZONS_S.to_vec()
    );
    assert!((m.horizons[2].traj_err - full).abs() < 1e-12, "0-1 s is the whole run");
    assert_eq!(m.first_period_s, period);
}

#[test]
fn an_amplitude_error_shows_in_the_envelope_and_grows_no_phase_error() {
    let fine = series(4.0, 0.1, 0.0);
    let louder = series(4.0, 0.13, 0.0);
    let m = trajectory_metrics(&fine, &louder, 2, DT, 0.25);
    assert!((m.envelope_err - 0.3).abs() < 1e-9, "envelope_err {}", m.envelope_err);
    // 30 % louder from the first state on: the initial state carries it all
    assert!((m.initial_err - 0.3).abs() < 1e-9, "initial_err {}", m.initial_err);
    for h in &m.horizons {
        assert!((h.traj_err - 0.3).abs() < 1e-9, "{h:?}");
    }
}

#[test]
fn a_slow_phase_drift_grows_with_the_horizon() {
    // 3 % off in frequency: in phase at first, out of phase by the end
    let fine = series(8.0, 0.1, 0.0);
    let drifting = series(8.24, 0.1, 0.0);
    let m = trajectory_metrics(&fine, &drifting, 2, DT, 0.125);
    let e: Vec<f64> = m.horizons.iter().map(|h| h.traj_err).collect();
    assert!(m.traj_err_first_period < e[0] && e[0] < e[1] && e[1] < e[2], "{e:?}");
    assert!(m.traj_err_first_period < 0.3 * e[2]);
    // both start from the same state
    assert_eq!(m.initial_err, 0.0);
    assert!(m.envelope_err < 0.05, "envelope_err {}", m.envelope_err);
}

#[test]
fn horizons_count_states_up_to_the_time_and_windows_take_peaks() {
    let fine = vec![[1.0, 0.0, 0.0]; 11]; // one probe, states t = 0..10 dt
    let mut coarse = fine.clone();
    coarse[10] = [2.0, 0.0, 0.0];
    assert_eq!(traj_err_until(&fine, &coarse, 1, DT, 9.0 * DT), 0.0);
    assert!((traj_err_until(&fine, &coarse, 1, DT, 10.0 * DT) - (1.0f64 / 11.0).sqrt()).abs() < 1e-12);
    assert!(
        traj_err_until(&fine, &coarse, 1, DT, 5.0).is_finite(),
        "beyond the run: all states"
    );
    let u = [
        [0.0, 3.0, 4.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 2.0, 0.0],
        [6.0, 0.0, 0.0],
    ];
    assert_eq!(
        envelope(&u, 1, 2),
        vec![5.0, 1.0, 2.0, 6.0],
        "running peak over 2 states"
    );
    assert_eq!(envelope(&u, 1, 3), vec![5.0, 2.0, 6.0]);
    assert_eq!(envelope(&u[..1], 1, 2), vec![5.0], "shorter than a window: one window");
    let two: Vec<[f64; 3]> = u.iter().flat_map(|x| [*x, [0.0, 0.0, 1.0]]).collect();
    assert_eq!(envelope(&two, 2, 3), vec![5.0, 1.0, 2.0, 1.0, 6.0, 1.0], "per probe");
    assert_eq!(envelope_err(&u, &u, 1, 2), 0.0);
    // a short run covers only the horizons within it
    let short = series(4.0, 0.1, 0.0)[..2 * 301].to_vec();
    assert_eq!(trajectory_metrics(&short, &short, 2, DT, 0.25).horizons.len(), 1);
}
