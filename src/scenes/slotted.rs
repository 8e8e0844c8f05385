//! A bar with a slot: two prongs joined only at the fixed top.
//!
//! bar-swing's layered bar with a slot of width `gap` cut through it along
//! y, centred in x, from the bottom up to `length`. The standard 3x3x13
//! coarse grid's middle column straddles the slot: its elements hold both
//! prongs, which the fine body joins only above the slot, so the coarse
//! model ties the prongs together unless it splits those elements
//! (`method.virtual_nodes`). A tuning fork, a hand's fingers, a tree's
//! branches: the layout of real assets an embedded grid meets.

use super::bars::{BAR_SIZE, Scene};
use crate::job::Job;
use crate::mesh::TetMesh;

/// The slot's default width (m) and height from the bottom (m).
pub const SLOT_GAP: f64 = 0.02;
pub const SLOT_LENGTH: f64 = 0.24;

/// Probes: both prongs' bottoms and middles, the axis above the slot, and
/// the two bottom corners.
pub fn slotted_probes(gap: f64, length: f64) -> Vec<[f64; 3]> {
    let (cx, cy) = (BAR_SIZE[0] / 2.0, BAR_SIZE[1] / 2.0);
    let prong = (BAR_SIZE[0] - gap) / 4.0;
    let top = (length + BAR_SIZE[2]) / 2.0;
    vec![
        [prong, cy, 0.0],
        [BAR_SIZE[0] - prong, cy, 0.0],
        [prong, cy, length / 2.0],
        [BAR_SIZE[0] - prong, cy, length / 2.0],
        [cx, cy, top],
        [0.0, 0.0, 0.0],
        [BAR_SIZE[0], BAR_SIZE[1], 0.0],
    ]
}

/// The mesh's tets whose centroids `keep` accepts, on the vertices they
/// use (renumbered in order), with each kept tet's old index.
fn cut(mesh: &TetMesh, keep: impl Fn(usize) -> bool) -> (TetMesh, Vec<usize>) {
    let kept: Vec<usize> = (0..mesh.num_tets()).filter(|&t| keep(t)).collect();
    let mut new_index = vec![usize::MAX; mesh.num_vertices()];
    let mut vertices = Vec::new();
    for &t in &kept {
        for &v in &mesh.tets[t] {
            if new_index[v] == usize::MAX {
                new_index[v] = vertices.len();
                vertices.push(v);
            }
        }
    }
    let tets = kept.iter().map(|&t| mesh.tets[t].map(|v| new_index[v])).collect();
    let mesh = TetMesh::new(vertices.iter().map(|&v| mesh.vertices[v]).collect(), tets);
    (mesh, kept)
}

/// bar-swing's job (its fine grid `fine_cells`, materials, fixed top and
/// load case) with the slot cut out of the fine mesh and the probes on the
/// prongs.
pub fn slotted_bar(gap: f64, length: f64, fine_cells: [usize; 3]) -> Job {
    let mut job = Scene::BarSwing.job_with_fine_cells(fine_cells);
    let mesh = crate::job::fine_mesh(&job);
    let cx = BAR_SIZE[0] / 2.0;
    let (cut_mesh, kept) = cut(&mesh, |t| {
        let c = mesh.tet_centroid(t);
        (c.x - cx).abs() >= gap / 2.0 || c.z >= length
    });
    let materials = job
        .fine_mesh
        .element_materials
        .take()
        .expect("bar-swing has element materials");
    job.fine_mesh.element_materials = Some(kept.iter().map(|&t| materials[t]).collect());
    job.fine_mesh.vertices = cut_mesh.vertices.iter().map(|v| [v.x, v.y, v.z]).collect();
    job.fine_mesh.tets = cut_mesh.tets;
    if let Some(case) = &mut job.validation {
        case.probes = slotted_probes(gap, length);
    }
    job
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenes::BAR_FINE_CELLS;

    #[test]
    fn the_slot_removes_the_middle_cells_below_its_length_and_nothing_else() {
        let full = crate::job::fine_mesh(&Scene::BarSwing.job());
        let job = slotted_bar(SLOT_GAP, SLOT_LENGTH, BAR_FINE_CELLS);
        let mesh = crate::job::fine_mesh(&job);
        // 2 of 8 cells across x, 24 of 34 layers: 6 tets per cell
        assert_eq!(full.num_tets() - mesh.num_tets(), 6 * 2 * 8 * 24);
        let volume: f64 = mesh.volumes().iter().sum();
        let expected = BAR_SIZE.iter().product::<f64>() - SLOT_GAP * BAR_SIZE[1] * SLOT_LENGTH;
        assert!((volume - expected).abs() < 1e-12, "{volume} vs {expected}");
        for t in 0..mesh.num_tets() {
            let c = mesh.tet_centroid(t);
            assert!((c.x - 0.04).abs() > 0.01 || c.z > SLOT_LENGTH, "tet {t} in the slot");
        }
        // every vertex is used and the materials follow the tets
        let mut used = vec![false; mesh.num_vertices()];
        mesh.tets.iter().flatten().for_each(|&v| used[v] = true);
        assert!(used.iter().all(|&u| u));
        assert_eq!(job.fine_mesh.element_materials.as_ref().unwrap().len(), mesh.num_tets());
    }
}
