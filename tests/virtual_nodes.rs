//! Virtual nodes (`method.virtual_nodes`) end to end: a coarse grid whose
//! middle column straddles a slot stops tying the two prongs together, the
//! validation rebuilds the same split from the job, and a mesh nothing
//! splits gives the same result bit for bit.

use homogenizer::accuracy::{CoarseLocator, coarse_model, fine_reference, frequency_report};
use homogenizer::job::{self, Job, MethodName, ValidJob};
use homogenizer::pipeline::{RunOptions, run};
use homogenizer::result::HomogenizationResult;
use homogenizer::scenes::Scene;
use homogenizer::scenes::slotted::{SLOT_GAP, SLOT_LENGTH, slotted_bar};

/// The slotted bar on a coarser fine grid (8x4x17 cells: the slot is
/// still x in [0.03, 0.05] up to z = 0.24), ten modes fewer, with `method`
/// `name`.
fn slotted(name: MethodName, virtual_nodes: bool) -> Job {
    let mut job = slotted_bar(SLOT_GAP, SLOT_LENGTH, [8, 4, 17]);
    job.method.name = name;
    job.method.modes = 6;
    job.method.virtual_nodes = virtual_nodes;
    job
}

fn run_job(job: &Job) -> HomogenizationResult {
    run(&ValidJob::new(job.clone()).unwrap(), &RunOptions::default()).unwrap()
}

fn freq_err_mean(job: &Job, result: &HomogenizationResult) -> f64 {
    let (fine, basis) = fine_reference(job, 6).unwrap();
    frequency_report(job, &fine, &basis, &coarse_model(result).unwrap())
        .unwrap()
        .mean
}

#[test]
fn split_prongs_move_apart_and_the_spectrum_follows_the_fine_one() {
    let (tied_job, split_job) = (
        slotted(MethodName::Kharevych, false),
        slotted(MethodName::Kharevych, true),
    );
    let (tied, split) = (run_job(&tied_job), run_job(&split_job));
    let report = split
        .diagnostics
        .virtual_nodes
        .clone()
        .expect("the middle column straddles the slot");
    assert!(report.split_elements > 0 && report.added_vertices > 0, "{report:?}");
    assert_eq!(
        split.coarse_mesh.tets.len(),
        tied.coarse_mesh.tets.len() + report.added_elements
    );
    assert_eq!(
        split.coarse_mesh.vertices.len(),
        tied.coarse_mesh.vertices.len() + report.added_vertices
    );
    // after the split no element holds two pieces
    assert_eq!(split.diagnostics.material_pieces.as_ref().unwrap().split_elements, 0);
    assert!(tied.diagnostics.material_pieces.as_ref().unwrap().split_elements > 0);
    // total mass is kept: the copies share out their element's material
    let mass = |r: &HomogenizationResult| {
        let m = coarse_model(r).unwrap();
        (0..m.mesh.num_tets())
            .map(|t| m.densities[t] * m.mesh.tet_volume(t))
            .sum::<f64>()
    };
    assert!((mass(&tied) - mass(&split)).abs() < 1e-9 * mass(&tied));
    // the tied prongs are far too stiff; split, KMOD09 (no correction to
    // hide it) lands many times closer to the fine spectrum
    let (e_tied, e_split) = (freq_err_mean(&tied_job, &tied), freq_err_mean(&split_job, &split));
    assert!(
        e_split < 0.25 * e_tied,
        "freq_err mean {e_split} split vs {e_tied} tied"
    );
}

#[test]
fn the_validation_rebuilds_the_split_from_the_job() {
    let job = slotted(MethodName::Average, true);
    let result = run_job(&job);
    let coarse = coarse_model(&result).unwrap();
    assert!(job::coarse_split(&job, &coarse.mesh).is_some());
    // the copies of a split vertex are held together (a fixed box takes
    // every copy inside it); the fixed top is above the slot, so none there
    let fixed = job::coarse_fixed_vertices(&job, &coarse.mesh);
    assert!(!fixed.is_empty());
    // a result of another job (no split) gets the plain transfers
    let plain = run_job(&slotted(MethodName::Average, false));
    assert!(job::coarse_split(&job, &coarse_model(&plain).unwrap().mesh).is_none());
    // the split is rebuilt from the result's own mesh, not the job's grid:
    // a result on another grid (as the planner, method.target, returns)
    // finds its copies too
    let mut finer = job.clone();
    finer.coarse_grid = Some(job::CoarseGrid { cells: [4, 4, 17] });
    let other = coarse_model(&run_job(&finer)).unwrap();
    let rebuilt = job::coarse_split(&job, &other.mesh).expect("the 4x4x17 split");
    assert_eq!(rebuilt.mesh, other.mesh);
    // points on either side of the slot inside one middle-column element
    // read the copy of their own prong: each copy holds one prong's tets
    let split = job::coarse_split(&job, &coarse.mesh).unwrap();
    let fine = job::fine_mesh(&job);
    let locator = CoarseLocator::new(&job, &coarse.mesh);
    let points = [
        nalgebra::Vector3::new(0.029, 0.02, 0.05),
        nalgebra::Vector3::new(0.051, 0.02, 0.05),
    ];
    let map = locator.at_points(&coarse.mesh, &points);
    for (i, left) in [(0, true), (1, false)] {
        let copy = map.tet(i);
        let tets = split.overlaps.entries_of_coarse(copy);
        assert!(!tets.is_empty());
        // (pieces under 1 % of an element's material stay with its largest)
        let total: f64 = tets.iter().map(|e| e.1).sum();
        let own: f64 = tets
            .iter()
            .filter(|&&(q, _)| (fine.tet_centroid(q).x < 0.04) == left)
            .map(|e| e.1)
            .sum();
        assert!(
            own >= 0.99 * total,
            "point {i} in copy {copy} of element {}: {own} of {total}",
            split.element_origin[copy]
        );
    }
}

#[test]
fn a_mesh_nothing_splits_gives_the_same_result() {
    let mut job = Scene::BarSwing.job_with_fine_cells([4, 4, 17]);
    job.method.name = MethodName::Kharevych;
    let plain = run_job(&job);
    job.method.virtual_nodes = true;
    let with = run_job(&job);
    assert!(with.diagnostics.virtual_nodes.is_none());
    assert_eq!(with.coarse_mesh, plain.coarse_mesh);
    assert_eq!(with.elements, plain.elements);
}
