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
