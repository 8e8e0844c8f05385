//! The bench and the sweep end to end on a reduced static scene (bar-sag on
//! a 4x4x17 fine grid): every method reported, metrics that apply present,
//! the others null; the Pareto front marked.

use homogenizer::accuracy::bench::bench;
use homogenizer::accuracy::sweep::{SweepSpace, sweep, to_csv};
use homogenizer::accuracy::variants::of_names;
use homogenizer::job::{Constraint, MethodName, TrainingSet, Weighting};
use homogenizer::scenes::Scene;

#[test]
fn bench_reports_every_method_with_the_static_metric() {
    let job = Scene::BarSag.job_with_fine_cells([4, 4, 17]);
    let methods = of_names(&[MethodName::NonlinearModal, MethodName::Kharevych, MethodName::Average]);
    let report = bench("bar-sag", &job, &methods, &|_, _| {}).unwrap();
    assert_eq!(report.fine_elements, 4 * 4 * 17 * 6);
    assert_eq!(report.coarse_elements, 702);
    assert!(report.fine.step_ms.is_none(), "a static scene has no time step");
    assert_eq!(report.methods.len(), 3);
    let labels: Vec<&str> = report.methods.iter().map(|m| m.label.as_str()).collect();
    assert_eq!(labels, ["nonlinear-modal", "kharevych", "average"]);
    for m in &report.methods {
        assert!(m.error.is_none(), "{:?}: {:?}", m.name, m.error);
        assert!(m.t_h_s > 0.0 && m.freq_err_mean.is_finite() && m.freq_err_max >= m.freq_err_mean);
        let e = m.static_err.expect("bar-sag has a static error");
        assert!(e.is_finite() && e > 0.0, "{:?}: static_err {e}", m.name);
        assert!(m.traj_err.is_none() && m.step_ms.is_none());
    }
    let json = serde_json::to_value(&report).unwrap();
    assert!(json["methods"][0]["traj_err"].is_null());
}

#[test]
fn sweep_marks_a_pareto_front_and_writes_csv() {
    let job = Scene::BarSag.job_with_fine_cells([4, 4, 17]);
    let space = SweepSpace {
        coarse_cells: vec![[2, 2, 9], [3, 3, 13]],
        modes: vec![6],
        derivatives: vec![true],
        strain_levels: vec![vec![0.1]],
        constraints: vec![Constraint::Spd],
        weightings: vec![Weighting::Uniform],
        training_sets: vec![TrainingSet::Lowest, TrainingSet::Scene],
    };
    let s = sweep("bar-sag", &job, &space, &|_, _| {}).unwrap();
    assert_eq!(s.points.len(), 4);
    assert!(s.points.iter().any(|p| p.pareto_t_h));
    // no point on the front is beaten in both time and error by another
    for p in s.points.iter().filter(|p| p.pareto_t_h) {
        let (t, e) = (p.t_h_s, p.error.unwrap());
        assert!(!s.points.iter().any(|q| q.t_h_s < t && q.error.unwrap() < e));
    }
    let csv = to_csv(&s);
    assert_eq!(csv.lines().count(), 5);
    assert!(
        csv.lines()
            .nth(1)
            .unwrap()
            .starts_with("2x2x9,216,6,true,0.1,Spd,Uniform,Lowest,")
    );
    assert!(csv.lines().nth(2).unwrap().contains(",Scene,"), "{csv}");
}
