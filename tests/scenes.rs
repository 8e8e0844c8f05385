//! The built-in scenes match BENCHMARKS.md.

use homogenizer::job::{fine_mesh, fixed_vertices};
use homogenizer::scenes::{SOFT, STIFF, Scene};

#[test]
fn bar_swing_has_the_benchmark_mesh_and_layers() {
    let job = Scene::BarSwing.job();
    let mesh = fine_mesh(&job);
    assert_eq!(mesh.num_tets(), 13056);
    assert_eq!(mesh.num_vertices(), 2835);
    let volumes = mesh.volumes();
    assert!(volumes.iter().all(|&v| v > 0.0));
    let total: f64 = volumes.iter().sum();
    assert!((total - 0.08 * 0.08 * 0.34).abs() <= 1e-12 * total);
    assert_eq!(job.fine_mesh.materials, vec![STIFF, SOFT]);
    let em = job.fine_mesh.element_materials.as_ref().unwrap();
    for t in 0..mesh.num_tets() {
        let layer = (mesh.tet_centroid(t).z / 0.02).floor() as usize;
        assert_eq!(em[t], layer % 2, "tet {t} in layer {layer}");
    }
    // 17 layers of 0.02 m, 8x8 cells x 2 cell layers x 6 tets each; bottom stiff
    let stiff = em.iter().filter(|&&m| m == 0).count();
    assert_eq!(stiff, 9 * 2 * 64 * 6);
    assert_eq!(em[0], 0);
    // top face fixed: 9 x 9 vertices at z = 0.34
    let fixed = fixed_vertices(&job);
    assert_eq!(fixed.len(), 81);
    assert!(fixed.iter().all(|&v| (mesh.vertices[v].z - 0.34).abs() < 1e-12));
    assert_eq!(job.coarse_grid.as_ref().unwrap().cells, [3, 3, 13]);
}

#[test]
fn bar_twist_has_nine_layers() {
    let job = Scene::BarTwist.job();
    let mesh = fine_mesh(&job);
    let em = job.fine_mesh.element_materials.as_ref().unwrap();
    let thickness = 0.34 / 9.0;
    for t in 0..mesh.num_tets() {
        let layer = (mesh.tet_centroid(t).z / thickness).floor() as usize;
        assert_eq!(em[t], layer % 2);
    }
    assert!(em.contains(&1) && em[0] == 0);
}

// ---- held-out scenes (issue 12) ----

use homogenizer::job::{Job, validate};
use homogenizer::scenes::inclusions::Inclusions;
use homogenizer::scenes::layered::{ObliqueLayers, contrast_layers, density_layers};
use homogenizer::scenes::vega::{VEGA_PROBES, VegaMesh, VegaScene};
use homogenizer::scenes::{SCENE_NAMES, scene_job};

fn youngs(job: &Job) -> Vec<f64> {
    job.fine_mesh.materials.iter().map(|m| m.youngs_modulus).collect()
}

/// Volume share of the tets of material `m`.
fn volume_share(job: &Job, m: usize) -> f64 {
    let mesh = fine_mesh(job);
    let em = job.fine_mesh.element_materials.as_ref().unwrap();
    let v = mesh.volumes();
    let total: f64 = v.iter().sum();
    (0..v.len()).filter(|&t| em[t] == m).map(|t| v[t]).sum::<f64>() / total
}

#[test]
fn every_named_scene_is_a_valid_job_with_a_load_case_and_probes_inside() {
    for name in SCENE_NAMES {
        let job = scene_job(name, None).unwrap();
        let report = validate(&job);
        assert!(report.errors.is_empty(), "{name}: {:?}", report.errors);
        let case = job
            .validation
            .as_ref()
            .unwrap_or_else(|| panic!("{name}: no load case"));
        assert!(!case.probes.is_empty(), "{name}");
        let b = fine_mesh(&job).bounding_box();
        for p in &case.probes {
            assert!(b.contains(&(*p).into(), 1e-9), "{name}: probe {p:?} outside");
        }
        assert!(!fixed_vertices(&job).is_empty(), "{name}: not fixed");
        // the JSON round trip gives the job back (what `example` prints)
        let back: Job = serde_json::from_str(&serde_json::to_string(&job).unwrap()).unwrap();
        assert_eq!(back, job, "{name}");
    }
    assert!(
        scene_job("no-such-scene", None)
            .unwrap_err()
            .to_string()
            .contains("oblique-layers")
    );
}

#[test]
fn oblique_layers_are_tilted_against_every_axis_with_the_contrast() {
    let spec = ObliqueLayers::default();
    let job = spec.job();
    assert_eq!(youngs(&job), vec![3e7, 1e5]);
    let mesh = fine_mesh(&job);
    let em = job.fine_mesh.element_materials.as_ref().unwrap();
    let n = nalgebra::Vector3::new(1.0, 2.0, 4.0).normalize();
    for t in 0..mesh.num_tets() {
        let c = mesh.tet_centroid(t);
        assert_eq!(em[t], ((n.dot(&c) / 0.02).floor() as i64 % 2) as usize, "tet {t}");
    }
    // no axis-aligned plane holds one material only: for each axis, some
    // slab of tets with (nearly) the same coordinate holds both materials
    for axis in 0..3 {
        let mixed = (0..mesh.num_tets()).any(|a| {
            (0..mesh.num_tets())
                .any(|b| em[a] != em[b] && (mesh.tet_centroid(a)[axis] - mesh.tet_centroid(b)[axis]).abs() < 1e-9)
        });
        assert!(mixed, "layers parallel to axis {axis}");
    }
    let share = volume_share(&job, 0);
    assert!((0.35..0.65).contains(&share), "stiff share {share}");
    let other = ObliqueLayers {
        contrast: 1e3,
        fine_cells: [2, 2, 8],
        ..spec
    }
    .job();
    assert_eq!(youngs(&other), vec![1e8, 1e5]);
    assert_eq!(other.fine_mesh.tets.len(), 2 * 2 * 8 * 6);
}

#[test]
fn inclusions_are_seeded_stiff_separate_and_fill_the_volume_fraction() {
    let spec = Inclusions::default();
    let job = spec.job();
    assert_eq!(youngs(&job), vec![1e5, 1e7], "matrix, inclusions: contrast 100");
    let share = volume_share(&job, 1);
    assert!((0.2..0.23).contains(&share), "inclusion volume share {share}");
    let centres = spec.centres();
    assert!(centres.len() > 10, "{} inclusions", centres.len());
    for (i, a) in centres.iter().enumerate() {
        for b in &centres[..i] {
            assert!((a - b).norm() >= 2.1 * spec.radius);
        }
    }
    assert_eq!(spec.job(), job, "same seed, same job");
    let other = Inclusions {
        seed: 2,
        ..spec.clone()
    }
    .job();
    assert_ne!(other.fine_mesh.element_materials, job.fine_mesh.element_materials);
    let sparse = Inclusions {
        volume_fraction: 0.05,
        contrast: 10.0,
        ..spec
    }
    .job();
    assert!((0.05..0.08).contains(&volume_share(&sparse, 1)));
    assert_eq!(youngs(&sparse), vec![1e5, 1e6]);
}

#[test]
fn contrast_and_density_families_keep_bar_swing_layout() {
    let swing = Scene::BarSwing.job();
    assert_eq!(contrast_layers(10.0, [8, 8, 34]), swing, "contrast 10 is bar-swing");
    for (name, c) in [
        ("contrast-10", 1e1),
        ("contrast-100", 1e2),
        ("contrast-1000", 1e3),
        ("contrast-10000", 1e4),
    ] {
        let job = scene_job(name, None).unwrap();
        let e = youngs(&job);
        assert!((e[0] / e[1] - c).abs() <= 1e-9 * c, "{name}: {e:?}");
        assert_eq!(e[1], SOFT.youngs_modulus);
        assert_eq!(job.fine_mesh.element_materials, swing.fine_mesh.element_materials);
        assert_eq!(job.validation, swing.validation);
    }
    let d = density_layers(5000.0, 1000.0, [8, 8, 34]);
    assert_eq!(scene_job("density-layers", None).unwrap(), d);
    let rho: Vec<f64> = d.fine_mesh.materials.iter().map(|m| m.density).collect();
    assert_eq!(rho, vec![5000.0, 1000.0]);
    assert_eq!(youngs(&d), vec![1e6, 1e5], "stiffness contrast 10");
    assert_eq!(d.fine_mesh.element_materials, swing.fine_mesh.element_materials);
}

#[test]
fn vega_scenes_have_their_mesh_fixed_vertices_and_far_probes() {
    for (mesh, counts, fixed_count) in [
        (VegaMesh::Turtle, (347, 1185), 23),
        (VegaMesh::Dragon, (959, 2591), 3),
        (VegaMesh::Beam3, (208, 450), 8),
    ] {
        let job = VegaScene {
            mesh,
            coarse_cells: [2, 3, 4],
        }
        .job();
        assert!(validate(&job).errors.is_empty(), "{mesh:?}");
        assert_eq!((job.fine_mesh.vertices.len(), job.fine_mesh.tets.len()), counts);
        assert_eq!(job.coarse_grid.as_ref().unwrap().cells, [2, 3, 4]);
        let fixed = fixed_vertices(&job);
        assert_eq!(fixed.len(), fixed_count, "{mesh:?}");
        let case = job.validation.as_ref().unwrap();
        assert!(!case.is_dynamic() && case.gravity == mesh.gravity());
        assert_eq!(case.probes.len(), VEGA_PROBES);
        // every probe is a fine vertex at least half as far from the fixed
        // ones as the farthest vertex
        let v = &job.fine_mesh.vertices;
        let dist = |p: &[f64; 3]| {
            fixed
                .iter()
                .map(|&f| (0..3).map(|k| (v[f][k] - p[k]).powi(2)).sum::<f64>().sqrt())
                .fold(f64::INFINITY, f64::min)
        };
        let far = v.iter().map(dist).fold(0.0, f64::max);
        for p in &case.probes {
            assert!(v.contains(p) && dist(p) >= 0.5 * far, "{mesh:?}: probe {p:?}");
        }
    }
    let turtle = scene_job("turtle-3x3x3", None).unwrap();
    assert_eq!(youngs(&turtle), vec![2.5e7, 2.5e5]);
    assert_eq!(
        scene_job("dragon-5x5x5", None).unwrap().coarse_grid.unwrap().cells,
        [5, 5, 5]
    );
}

#[test]
fn example_prints_every_named_scene() {
    for name in ["oblique-layers", "beam3-1x5x1"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_homogenizer"))
            .args(["example", name, "--fine-cells", "2x2x8"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        let job: Job = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(job, scene_job(name, Some([2, 2, 8])).unwrap());
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_homogenizer"))
        .args(["example", "nope"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn scene_rng_is_seeded_and_uniform() {
    use homogenizer::rng::Rng;
    let (mut a, mut b, mut c) = (Rng::new(3), Rng::new(3), Rng::new(4));
    let xs: Vec<f64> = (0..1000).map(|_| a.uniform()).collect();
    assert!(xs.iter().all(|x| (0.0..1.0).contains(x)));
    assert!((0..1000).all(|k| b.uniform() == xs[k]));
    assert!((0..10).any(|k| c.uniform() != xs[k]));
    let mean = xs.iter().sum::<f64>() / 1000.0;
    assert!((mean - 0.5).abs() < 0.05, "mean {mean}");
    let r = Rng::new(9).range(2.0, 3.0);
    assert!((2.0..3.0).contains(&r));
}

#[test]
fn far_vertices_start_at_the_far_end_and_spread() {
    use homogenizer::scenes::probes::far_vertices;
    use nalgebra::Vector3;
    // a row of points x = 0..10, fixed at x = 0
    let v: Vec<Vector3<f64>> = (0..11).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
    let p = far_vertices(&v, &[0], 3, 0.5);
    assert_eq!(p[0], 10);
    assert_eq!(p[1], 5, "the candidate (x >= 5) farthest from x = 10");
    assert_eq!(p.len(), 3);
    assert!(p.iter().all(|&i| i >= 5));
    assert!(far_vertices(&v, &[], 3, 0.5).is_empty());
}
