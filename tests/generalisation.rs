//! Generalisation loads (gravity +/- transverse, +/- axis, twist) and the
//! fidelity table: the frame a job implies, zero error for a coarse mesh
//! equal to the fine one and a positive one otherwise, and the off-axis
//! metric on cases with a known answer.

use homogenizer::accuracy::fidelity::fidelity;
use homogenizer::accuracy::generalisation::{TWIST_DEG, frame, generalisation_loads};
use homogenizer::accuracy::metrics::{main_deflection, off_axis_response};
use homogenizer::accuracy::variants::{DEFAULT_VARIANTS, variant, variants};
use homogenizer::job::{CoarseGrid, HeldSet, MeshSpec};
use homogenizer::scenes::vega::{VegaMesh, VegaScene};
use homogenizer::scenes::{Scene, scene_job};
use nalgebra::Vector3;

#[test]
fn the_frame_follows_the_fixed_region() {
    let bar = Scene::BarSag.job_with_fine_cells([2, 2, 8]);
    let f = frame(&bar).unwrap();
    assert_eq!(
        (f.axis, f.sign, f.transverse),
        (2, -1.0, 0),
        "bars: fixed top, free end at z = 0"
    );
    let loads = generalisation_loads(&bar);
    let labels: Vec<&str> = loads.iter().map(|l| l.label.as_str()).collect();
    assert_eq!(labels, ["g+x", "g-x", "g+z", "g-z", "twist"]);
    assert_eq!(loads[0].case.gravity, [9.81, 0.0, 0.0]);
    assert_eq!(loads[3].case.gravity, [0.0, 0.0, -9.81]);
    for l in &loads {
        assert!(!l.case.is_dynamic());
        assert_eq!(l.directions.len(), l.case.probes.len());
    }
    // the twist holds the bottom face only, rotated about the bar's axis,
    // and leaves out the probes there
    let twist = &loads[4];
    let hold = twist.case.hold.as_ref().unwrap();
    let rot = hold.rotation.as_ref().unwrap();
    assert_eq!((rot.axis, rot.angle_deg), ([0.0, 0.0, 1.0], TWIST_DEG));
    assert!((rot.point[0] - 0.04).abs() < 1e-12 && (rot.point[1] - 0.04).abs() < 1e-12);
    assert!(hold.bbox.contains(&[0.0, 0.0, 0.0]) && !hold.bbox.contains(&[0.0, 0.0, 0.0425]));
    assert!(twist.case.probes.iter().all(|p| p[2] > 0.0));
    assert!(twist.case.probes.len() >= 4 && twist.case.gravity == [0.0; 3]);
    // the tangential direction at a probe on the bar's edge x = y = 0
    let k = twist.case.probes.iter().position(|p| p[0] == 0.0 && p[1] == 0.0);
    if let Some(k) = k {
        let e = twist.directions[k];
        let s = 0.5f64.sqrt();
        assert!(
            (e[0] - s).abs() < 1e-12 && (e[1] + s).abs() < 1e-12 && e[2] == 0.0,
            "{e:?}"
        );
    }
    // beam3 is fixed at y = 1 and thinnest along z
    let beam = VegaScene {
        mesh: VegaMesh::Beam3,
        coarse_cells: [1, 5, 1],
    }
    .job();
    let f = frame(&beam).unwrap();
    assert_eq!((f.axis, f.sign, f.transverse), (1, -1.0, 2));
    let g = (0.981f64).abs();
    assert_eq!(generalisation_loads(&beam)[0].case.gravity, [0.0, 0.0, g]);
    // a free-floating body has no frame and no loads
    let mut free = bar.clone();
    free.fixed = None;
    assert!(frame(&free).is_none() && generalisation_loads(&free).is_empty());
}

/// The coarse model of a load case is held where the fine one is: on a
/// coarse mesh that follows the fine boundary that is every coarse vertex
/// in the hold's box (the bars), on an embedded grid only the grid vertices
/// nearest the held fine vertices, not the empty rest of the grid's face.
#[test]
fn a_coarse_mesh_is_held_where_the_fine_body_is() {
    let held_sets = |job: &homogenizer::job::Job| {
        let fine = homogenizer::job::fine_mesh(job);
        let fixed = homogenizer::job::fixed_vertices(job);
        let coarse = homogenizer::job::coarse_mesh(job, &fine.bounding_box());
        let coarse_fixed = homogenizer::job::coarse_fixed_vertices(job, &coarse);
        let twist = generalisation_loads(job).pop().unwrap();
        assert_eq!(twist.label, "twist");
        let points = twist.case.held_points(&fine.vertices, &fixed);
        let (in_box, _) = twist
            .case
            .held_displacements(&coarse.vertices, &coarse_fixed, HeldSet::InBox);
        let (near, d) = twist
            .case
            .held_displacements(&coarse.vertices, &coarse_fixed, HeldSet::NearestTo(&points));
        assert_eq!(near.len(), d.len());
        (points, coarse, in_box, near)
    };
    // bar: fine 4x4x12 and coarse 3x3x13 share the end face; every coarse
    // vertex on it is held either way
    let bar = Scene::BarTwist.job_with_fine_cells([4, 4, 12]);
    let (points, _, in_box, near) = held_sets(&bar);
    assert_eq!(points.len(), 25);
    assert_eq!(in_box.len(), 16);
    assert_eq!(near, in_box);
    // ... and at the bench's 8x8x34, whose face vertices mostly miss the
    // coarse ones
    let (points, _, in_box, near) = held_sets(&Scene::BarTwist.job());
    assert_eq!((points.len(), in_box.len()), (81, 16));
    assert_eq!(near, in_box);
    // dragon under a 5x5x5 grid: the 2 % slab at the free end holds a few
    // fine vertices of its tip; the grid's face there has 36 vertices, of
    // which only those nearest the tip are held, each within one grid cell
    let dragon = VegaScene {
        mesh: VegaMesh::Dragon,
        coarse_cells: [5, 5, 5],
    }
    .job();
    let (points, coarse, in_box, near) = held_sets(&dragon);
    assert_eq!(in_box.len(), 36);
    assert!(
        !near.is_empty() && near.len() < in_box.len() / 2,
        "{} of {}",
        near.len(),
        in_box.len()
    );
    let cell = coarse.bounding_box().diagonal() / 5.0;
    for v in &near {
        let x = coarse.vertices[*v];
        let d = points.iter().map(|p| (p - x).norm()).fold(f64::INFINITY, f64::min);
        assert!(d < cell, "held grid vertex {v} is {d} m from the fine body");
    }
    // no fine point to be near: the box rule (a hold never vanishes)
    let mut case = generalisation_loads(&dragon).pop().unwrap().case;
    let (all, _) = case.held_displacements(&coarse.vertices, &[], HeldSet::InBox);
    let (fallback, _) = case.held_displacements(&coarse.vertices, &[], HeldSet::NearestTo(&[]));
    assert_eq!((all.len(), &all), (36, &fallback));
    case.hold = None;
    assert!(
        case.held_displacements(&coarse.vertices, &[], HeldSet::NearestTo(&points))
            .0
            .is_empty()
    );
}

#[test]
fn off_axis_response_on_known_cases() {
    let dirs = [[1.0, 0.0, 0.0]; 2];
    let fine = [[2.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
    let coarse = [[2.0, 0.3, 0.0], [1.0, 0.0, -0.4]];
    let main = main_deflection(&fine, &dirs);
    assert!((main - 5f64.sqrt()).abs() < 1e-15);
    assert_eq!(off_axis_response(&fine, &dirs, main), 0.0);
    assert!((off_axis_response(&coarse, &dirs, main) - 0.5 / 5f64.sqrt()).abs() < 1e-15);
    // a rigid rotation by θ about the twist axis: the chord leaves the
    // tangent by θ/2, so the off-axis share is tan(θ/2) exactly
    let bar = Scene::BarSag.job_with_fine_cells([2, 2, 8]);
    let twist = generalisation_loads(&bar).pop().unwrap();
    let hold = twist.case.hold.as_ref().unwrap();
    let u: Vec<[f64; 3]> = twist
        .case
        .probes
        .iter()
        .map(|p| hold.displacement(&Vector3::from(*p)).into())
        .collect();
    let share = off_axis_response(&u, &twist.directions, main_deflection(&u, &twist.directions));
    let want = (0.5 * TWIST_DEG.to_radians()).tan();
    assert!((share - want).abs() < 1e-9, "{share} vs tan(θ/2) = {want}");
    assert_eq!(off_axis_response(&[[0.0; 3]], &dirs[..1], 0.0), 0.0);
    assert!(off_axis_response(&[[0.0, 1.0, 0.0]], &dirs[..1], 0.0).is_infinite());
}

#[test]
fn statics_match_exactly_on_an_identity_coarse_mesh_and_differ_on_a_coarse_grid() {
    let mut job = scene_job("oblique-layers", Some([2, 2, 8])).unwrap();
    job.coarse_grid = None;
    job.coarse_mesh = Some(MeshSpec {
        vertices: job.fine_mesh.vertices.clone(),
        tets: job.fine_mesh.tets.clone(),
        ..MeshSpec::default()
    });
    let average = vec![variant("average").unwrap()];
    let same = fidelity("identity", &job, &average, true, &|_, _| {}).unwrap();
    assert_eq!(same.coarse_elements, same.fine_elements);
    let row = &same.rows[0];
    assert!(row.error.is_none(), "{:?}", row.error);
    assert!(row.freq_err_max.unwrap() < 1e-6 && row.unreliable_pairs == Some(0));
    // the five loads and the torque: the twist's hold let go, its reactions
    // applied instead (the identity coarse model must find the twist again)
    let labels: Vec<&str> = row.loads.iter().map(|l| l.label.as_str()).collect();
    assert_eq!(labels, ["g+x", "g-x", "g+z", "g-z", "twist", "torque"]);
    for l in &row.loads {
        assert!(l.error.is_none(), "{}: {:?}", l.label, l.error);
        assert!(
            l.static_err.unwrap() < 1e-6,
            "{}: static_err {:?}",
            l.label,
            l.static_err
        );
        let (c, f) = (l.off_axis_coarse.unwrap(), l.off_axis_fine.unwrap());
        assert!((c - f).abs() < 1e-6, "{}: off-axis {c} vs {f}", l.label);
        assert!(l.fine_main_m.unwrap() > 0.0);
    }
    job.coarse_mesh = None;
    job.coarse_grid = Some(CoarseGrid { cells: [1, 1, 3] });
    let coarse = fidelity("coarse", &job, &average, true, &|_, _| {}).unwrap();
    for l in &coarse.rows[0].loads {
        assert!(
            l.static_err.unwrap() > 1e-3,
            "{}: static_err {:?}",
            l.label,
            l.static_err
        );
    }
    // the fine side does not depend on the coarse model
    for (a, b) in same.fine_loads.iter().zip(&coarse.fine_loads) {
        assert_eq!(a.main_deflection_m, b.main_deflection_m);
    }
    assert_eq!(same.fine_hz, coarse.fine_hz);
}

#[test]
fn fidelity_rows_are_the_labelled_variants() {
    let job = scene_job("bar-sag", Some([2, 2, 8])).unwrap();
    let mut job = job;
    job.coarse_grid = Some(CoarseGrid { cells: [1, 1, 4] });
    let vs = variants(&["kharevych".to_string(), "average".to_string()]).unwrap();
    let r = fidelity("bar-sag", &job, &vs, true, &|_, _| {}).unwrap();
    assert_eq!(r.axis.as_deref(), Some("-z"));
    let labels: Vec<&str> = r.rows.iter().map(|r| r.label.as_str()).collect();
    assert_eq!(labels, ["kharevych", "average"]);
    for row in &r.rows {
        assert!(row.freq_err_mean.unwrap().is_finite() && row.t_h_s.unwrap() > 0.0);
        assert_eq!(row.loads.len(), r.fine_loads.len());
    }
    let quick = fidelity("bar-sag", &job, &vs[..1], false, &|_, _| {}).unwrap();
    assert!(quick.fine_loads.is_empty() && quick.rows[0].loads.is_empty());
    assert_eq!(quick.rows[0].freq_err_mean, r.rows[0].freq_err_mean);
    assert_eq!(variants(&[]).unwrap().len(), DEFAULT_VARIANTS.len());
    assert!(variants(&["nope".to_string()]).unwrap_err().contains("nope"));
}

/// The correction's response rows (`response_weight`, README "Where the
/// coarse responses go"): on a homogeneous bar the tensor pattern that
/// unlocks the coarse tets' bending also bends the bar under gravity along
/// its axis; with the rows the axial loads' static_err drops and the
/// frequencies stay.
#[test]
fn response_rows_keep_an_axial_load_from_bending_a_homogeneous_bar() {
    let mut job = scene_job("contrast-1", Some([4, 4, 16])).unwrap();
    job.coarse_grid = Some(CoarseGrid { cells: [2, 2, 8] });
    let vs = variants(&["nonlinear-modal".to_string(), "nm-response-0".to_string()]).unwrap();
    let r = fidelity("contrast-1", &job, &vs, true, &|_, _| {}).unwrap();
    let (with, without) = (&r.rows[0], &r.rows[1]);
    let axial = |row: &homogenizer::accuracy::fidelity::FidelityRow, label: &str| {
        row.loads
            .iter()
            .find(|l| l.label == label)
            .and_then(|l| l.static_err)
            .unwrap()
    };
    for label in ["g+z", "g-z"] {
        let (a, b) = (axial(with, label), axial(without, label));
        assert!(a < 0.8 * b, "{label}: {a} with the rows, {b} without");
    }
    let (fa, fb) = (with.freq_err_mean.unwrap(), without.freq_err_mean.unwrap());
    assert!(fa < fb + 0.005, "freq_err mean {fa} with the rows, {fb} without");
}
