//! Issue 13 end to end on small bars: a frequency band instead of a mode
//! count, the scene-aware training set, and the accuracy planner
//! (`method.target`), in the library and on the command line.

use std::path::PathBuf;
use std::process::Command;

use homogenizer::accuracy::plan::run_job;
use homogenizer::job::{CoarseGrid, Job, Target, TrainingSet, ValidJob};
use homogenizer::pipeline::{self, RunOptions};
use homogenizer::scenes::Scene;

/// A bar scene on a 4x4x17 fine grid (1632 tets) onto 2x2x9.
fn small(scene: Scene) -> Job {
    let mut job = scene.job_with_fine_cells([4, 4, 17]);
    job.coarse_grid = Some(CoarseGrid { cells: [2, 2, 9] });
    job
}

fn run(job: Job) -> homogenizer::result::HomogenizationResult {
    pipeline::run(&ValidJob::new(job).unwrap(), &RunOptions::default()).unwrap()
}

#[test]
fn a_band_keeps_exactly_the_modes_below_its_top() {
    let reference = run(small(Scene::BarSag));
    let f = &reference.modes.frequencies_hz;
    // between the 7th and 8th of the default 10: fewer modes than the default
    let top = 0.5 * (f[6] + f[7]);
    let mut job = small(Scene::BarSag);
    job.method.max_frequency_hz = Some(top);
    let banded = run(job.clone());
    assert_eq!(
        banded.modes.frequencies_hz.len(),
        7,
        "{:?} vs {f:?}",
        banded.modes.frequencies_hz
    );
    for (a, b) in banded.modes.frequencies_hz.iter().zip(f) {
        assert!((a - b).abs() <= 1e-6 * b, "{a} vs {b}");
    }
    // a band under the lowest mode names the field
    job.method.max_frequency_hz = Some(0.5 * f[0]);
    let err = pipeline::run(&ValidJob::new(job).unwrap(), &RunOptions::default()).unwrap_err();
    assert!(
        err.is_input() && err.to_string().starts_with("method.max_frequency_hz:"),
        "{err}"
    );
}

#[test]
fn the_scene_aware_set_reports_its_choice_and_trains_on_the_scene() {
    let mut job = small(Scene::BarTwist);
    job.method.training_set = TrainingSet::Scene;
    let r = run(job);
    let s = r.diagnostics.scene_training.expect("reported");
    assert_eq!(s.load_case, "validation");
    assert!(s.response_used);
    assert_eq!(s.selected.len(), 10);
    assert_eq!(s.candidates.len(), 16);
    assert_eq!(r.modes.frequencies_hz.len(), 10);
    // the twist's response is carried by the torsion mode: it is chosen
    let top = s
        .candidates
        .iter()
        .max_by(|a, b| a.participation.total_cmp(&b.participation))
        .unwrap();
    assert!(top.selected && top.participation > 0.3, "{top:?}");
    let shares: f64 = s.candidates.iter().map(|c| c.participation).sum();
    assert!(
        shares <= 1.0 + 1e-9 && s.selected_participation > 0.9,
        "{shares} {}",
        s.selected_participation
    );
    // the levels are the scene's strain and fractions of it
    let m = s.max_strain.unwrap();
    assert!(m > 0.01 && m < 1.0, "{m}");
    assert!((s.strain_levels[2] - m).abs() < 1e-12 && s.strain_levels[0] < s.strain_levels[1]);
    // one more training field than the lowest set: 2 signs x 3 levels
    let lowest = run(small(Scene::BarTwist));
    assert!(lowest.diagnostics.scene_training.is_none());
    assert_eq!(
        r.diagnostics.training_deformations,
        lowest.diagnostics.training_deformations + 6
    );
}

#[test]
fn the_scene_section_trains_without_a_validation_section() {
    let mut job = small(Scene::BarSag);
    job.scene = job.validation.take();
    job.scene.as_mut().unwrap().probes.clear();
    job.method.training_set = TrainingSet::Scene;
    let r = run(job);
    let s = r.diagnostics.scene_training.unwrap();
    assert_eq!(s.load_case, "scene");
    // gravity along -x: the x bending pair carries the response
    assert!(s.selected_participation > 0.99, "{}", s.selected_participation);
}

#[test]
fn the_planner_returns_the_first_candidate_meeting_the_target() {
    let mut job = small(Scene::BarSwing);
    job.method.target = Some(Target { freq_err: 0.2 });
    let r = run_job(&ValidJob::new(job).unwrap(), &RunOptions::default(), usize::MAX).unwrap();
    let plan = r.diagnostics.plan.expect("plan reported");
    assert!(plan.met);
    let chosen = &plan.candidates[plan.chosen];
    assert_eq!(
        plan.chosen,
        plan.candidates.len() - 1,
        "stops at the first that meets it"
    );
    assert!(chosen.meets_target && chosen.freq_err_max.unwrap() <= 0.2);
    assert!(plan.candidates[..plan.chosen].iter().all(|c| !c.meets_target));
    // the result is the chosen configuration
    assert_eq!(r.elements.len(), chosen.coarse_elements);
    assert_eq!(r.modes.frequencies_hz.len(), chosen.modes);
    // the linear static measure of the validation load case, beside it
    for c in plan.candidates.iter().filter(|c| c.failure.is_none()) {
        let e = c.static_err_linear.expect("bar-swing has a load case");
        assert!(e.is_finite() && e > 0.0, "{c:?}");
    }
    // coarsest first
    let sizes: Vec<usize> = plan.candidates.iter().map(|c| c.coarse_elements).collect();
    assert!(sizes.windows(2).all(|w| w[0] <= w[1]), "{sizes:?}");
}

#[test]
fn an_unreachable_target_warns_with_the_best_error() {
    let mut job = small(Scene::BarSwing);
    job.method.target = Some(Target { freq_err: 1e-6 });
    // fine 1632 + at most 40 coarse tets: the 1x1x4 and 1x1x6 grids only
    let r = run_job(&ValidJob::new(job).unwrap(), &RunOptions::default(), 1632 + 40).unwrap();
    let plan = r.diagnostics.plan.unwrap();
    assert!(!plan.met);
    assert_eq!(plan.max_coarse_elements, 40);
    assert!(plan.candidates.iter().all(|c| c.coarse_elements <= 40));
    let w = r
        .warnings
        .iter()
        .find(|w| w.starts_with("method.target"))
        .expect("a warning");
    assert!(
        w.contains("no candidate reached") && w.contains(&format!("{:.4}", plan.best_freq_err)),
        "{w}"
    );
    let best = plan
        .candidates
        .iter()
        .filter_map(|c| c.freq_err_max)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(plan.best_freq_err, best);
    assert_eq!(plan.candidates[plan.chosen].freq_err_max, Some(best));
}

fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("homogenizer-scene-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn plan_prints_the_candidates_and_bad_targets_exit_2_naming_the_field() {
    let path = temp_path("swing.json");
    let mut job = small(Scene::BarSwing);
    job.fine_mesh = Scene::BarSwing.job_with_fine_cells([2, 2, 9]).fine_mesh;
    std::fs::write(&path, serde_json::to_string(&job).unwrap()).unwrap();
    let bin = || Command::new(env!("CARGO_BIN_EXE_homogenizer"));
    let out = bin()
        .arg("plan")
        .arg(&path)
        .args(["--target-freq-err", "0.5", "--quiet"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("| coarse grid |") && table.contains("(chosen)") && table.contains(": met"),
        "{table}"
    );
    for bad in ["0", "-0.1", "NaN"] {
        let out = bin()
            .arg("plan")
            .arg(&path)
            .arg(format!("--target-freq-err={bad}"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("method.target.freq_err"), "{bad}: {err}");
    }
    // a band holding no mode: exit 2 naming the field
    let mut banded = job.clone();
    banded.method.max_frequency_hz = Some(1e-3);
    std::fs::write(&path, serde_json::to_string(&banded).unwrap()).unwrap();
    let out = bin().arg("run").arg(&path).arg("--quiet").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("method.max_frequency_hz"));
}
