//! Coarse elements that hold the fine material in several pieces.
//!
//! A coarse grid embedded in a real mesh (Vega's dragon on 3x3x3 cells)
//! has elements through which two parts of the body pass that the body
//! itself joins only far away (a leg and the tail): inside the element
//! they share one linear field, so the coarse model ties them together and
//! no tensor can undo it (the element is as stiff as the parts' sum in
//! every direction in which they would move apart). This counts, per
//! coarse element, the pieces of the fine material inside it: fine tets
//! that overlap the element, joined where two of them share a face. Two
//! tets whose shared face lies outside the element both overlap it
//! elsewhere only when the element wraps around them, which a convex
//! coarse tet larger than the fine ones does not; tets meeting at an edge
//! or a vertex alone are not joined (a hinge carries no shear).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::OverlapTable;
use crate::mesh::TetMesh;

/// A piece counts when it holds at least this share of the element's
/// material: a fine tet that a coarse corner barely clips is not a part.
pub const MIN_PIECE_SHARE: f64 = 0.01;

/// The flag [`piece_of_entries`] sets on the entries of pieces too small
/// to count (their piece number is 0, the largest).
pub(super) const MINOR_PIECE: u32 = 1 << 31;

/// The result warns from this share of the material detached on
/// (`MaterialPieces::detached_share`): below it the split elements are a
/// few fine tets clipped apart (dragon-8x8x8: 20 elements, 0.05 %).
pub const WARN_DETACHED_SHARE: f64 = 1e-3;

/// Result diagnostics (`diagnostics.material_pieces`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MaterialPieces {
    /// Coarse elements whose material falls into two or more pieces of at
    /// least [`MIN_PIECE_SHARE`] each.
    pub split_elements: usize,
    /// The most pieces in one element.
    pub max_pieces: usize,
    /// Share of the fine material (by volume) inside split elements, in
    /// pieces other than each element's largest.
    pub detached_share: f64,
    /// The first split elements (at most 10), ascending.
    pub first: Vec<usize>,
}

/// Per fine tet, the tet across each face (`u32::MAX` on the boundary):
/// faces sorted by their vertex triple, so a pair of equal neighbours is
/// an interior face (8 bytes of triple and 4 of tet per face while sorted).
pub(super) fn face_neighbours(fine: &TetMesh) -> Vec<[u32; 4]> {
    const FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];
    let mut faces: Vec<([u32; 3], u32, u8)> = Vec::with_capacity(4 * fine.num_tets());
    for (t, tet) in fine.tets.iter().enumerate() {
        for (k, f) in FACES.iter().enumerate() {
            let mut key = f.map(|i| tet[i] as u32);
            key.sort_unstable();
            faces.push((key, t as u32, k as u8));
        }
    }
    faces.par_sort_unstable_by_key(|f| f.0);
    let mut out = vec![[u32::MAX; 4]; fine.num_tets()];
    for w in faces.windows(2) {
        if w[0].0 == w[1].0 {
            out[w[0].1 as usize][w[0].2 as usize] = w[1].1;
            out[w[1].1 as usize][w[1].2 as usize] = w[0].1;
        }
    }
    out
}

/// The root of `x` in a union-find forest (halving the path on the way).
pub(super) fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// A piece label per entry of coarse element `p` (`entries_of_coarse`
/// order): the smallest entry index of its piece.
fn piece_roots(table: &OverlapTable, neighbours: &[[u32; 4]], p: usize) -> Vec<usize> {
    let entries = table.entries_of_coarse(p);
    let mut parent: Vec<usize> = (0..entries.len()).collect();
    for (i, &(q, _)) in entries.iter().enumerate() {
        for &n in &neighbours[q] {
            // entries are ascending in the fine tet: a binary search finds n
            if let Ok(j) = entries.binary_search_by_key(&(n as usize), |e| e.0) {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    (0..entries.len()).map(|i| find(&mut parent, i)).collect()
}

/// The volumes of coarse element `p`'s pieces, largest first.
fn piece_volumes(table: &OverlapTable, neighbours: &[[u32; 4]], p: usize) -> Vec<f64> {
    let entries = table.entries_of_coarse(p);
    let mut volume = vec![0.0; entries.len()];
    for (&(_, v), r) in entries.iter().zip(piece_roots(table, neighbours, p)) {
        volume[r] += v;
    }
    let mut pieces: Vec<f64> = volume.into_iter().filter(|&v| v > 0.0).collect();
    pieces.sort_by(|a, b| b.total_cmp(a));
    pieces
}

/// Per coarse element, the piece (0 = the largest, 1, ...) of each of its
/// overlap entries, and the number of pieces: only pieces of at least
/// `min_share` of the element's material count; smaller ones (a
/// fine tet a coarse corner clips) join the largest and are marked
/// [`MINOR_PIECE`] (or-ed into the label): they carry mass and stiffness
/// but must not join the largest piece to the parts they belong to. An
/// element without material has one (empty) piece.
pub(super) fn piece_of_entries(
    table: &OverlapTable,
    neighbours: &[[u32; 4]],
    min_share: f64,
) -> Vec<(Vec<u32>, usize)> {
    (0..table.num_coarse())
        .into_par_iter()
        .map(|p| {
            let entries = table.entries_of_coarse(p);
            let roots = piece_roots(table, neighbours, p);
            let mut volume = vec![0.0; entries.len()];
            for (&(_, v), &r) in entries.iter().zip(&roots) {
                volume[r] += v;
            }
            let total: f64 = volume.iter().sum();
            // roots by volume, largest first (ties: the lower root)
            let mut order: Vec<usize> = (0..entries.len()).filter(|&r| roots[r] == r).collect();
            order.sort_by(|&a, &b| volume[b].total_cmp(&volume[a]).then(a.cmp(&b)));
            let kept = order
                .iter()
                .take_while(|&&r| volume[r] > 0.0 && volume[r] >= min_share * total)
                .count()
                .max(1);
            let mut label = vec![MINOR_PIECE; entries.len()];
            for (k, &r) in order.iter().enumerate().take(kept) {
                label[r] = k as u32;
            }
            let labels = roots.iter().map(|&r| label[r]).collect();
            (labels, kept)
        })
        .collect()
}

/// Pieces of at least [`MIN_PIECE_SHARE`] of the element's material, per
/// coarse element (0 for an element that overlaps no material).
pub fn material_pieces_per_element(fine: &TetMesh, table: &OverlapTable) -> Vec<(usize, f64)> {
    let neighbours = face_neighbours(fine);
    (0..table.num_coarse())
        .into_par_iter()
        .map(|p| {
            let pieces = piece_volumes(table, &neighbours, p);
            let total: f64 = pieces.iter().sum();
            let kept: Vec<f64> = pieces.into_iter().filter(|&v| v >= MIN_PIECE_SHARE * total).collect();
            let detached = kept.iter().skip(1).fold(0.0, |s, v| s + v);
            (kept.len(), detached)
        })
        .collect()
}

/// The diagnostics of [`material_pieces_per_element`].
pub fn material_pieces(fine: &TetMesh, table: &OverlapTable) -> MaterialPieces {
    let per = material_pieces_per_element(fine, table);
    let split: Vec<usize> = (0..per.len()).filter(|&p| per[p].0 >= 2).collect();
    let material: f64 = (0..table.num_coarse()).map(|p| table.coarse_covered_volume(p)).sum();
    let detached = split.iter().fold(0.0, |s, &p| s + per[p].1);
    MaterialPieces {
        split_elements: split.len(),
        max_pieces: per.iter().map(|x| x.0).max().unwrap_or(0),
        detached_share: if material > 0.0 { detached / material } else { 0.0 },
        first: split.iter().take(10).copied().collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid;
    use crate::transfer::overlap_volumes;
    use crate::transfer::test_util::bbox;

    /// Two bars side by side, joined by nothing: a mesh of both.
    fn two_bars(gap: f64) -> TetMesh {
        let a = grid(&bbox([0.0, 0.0, 0.0], [0.4, 1.0, 1.0]), [4, 10, 10]);
        let b = grid(&bbox([0.4 + gap, 0.0, 0.0], [0.8 + gap, 1.0, 1.0]), [4, 10, 10]);
        let offset = a.vertices.len();
        let mut vertices = a.vertices.clone();
        vertices.extend(b.vertices.iter().copied());
        let mut tets = a.tets.clone();
        tets.extend(b.tets.iter().map(|t| t.map(|v| v + offset)));
        TetMesh::new(vertices, tets)
    }

    #[test]
    fn one_coarse_element_over_two_separate_bars_holds_two_pieces() {
        let fine = two_bars(0.2);
        let coarse = grid(&bbox([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]), [1, 1, 1]);
        let table = overlap_volumes(&fine, &coarse);
        let per = material_pieces_per_element(&fine, &table);
        let report = material_pieces(&fine, &table);
        // every coarse tet of the cube that reaches both bars holds two pieces
        assert!(report.split_elements >= 1, "{report:?}");
        assert_eq!(report.max_pieces, 2, "{per:?}");
        assert!(
            report.detached_share > 0.05 && report.detached_share < 0.5,
            "{report:?}"
        );
        assert!(per.iter().all(|&(n, _)| n <= 2));
    }

    #[test]
    fn touching_bars_and_a_plain_grid_are_one_piece_per_element() {
        // the same two bars without the gap share the vertices' positions
        // but no faces (two meshes): still two pieces
        let apart = two_bars(0.0);
        let coarse = grid(&bbox([0.0, 0.0, 0.0], [0.8, 1.0, 1.0]), [1, 1, 1]);
        assert_eq!(material_pieces(&apart, &overlap_volumes(&apart, &coarse)).max_pieces, 2);
        // one conforming mesh of the same box: one piece everywhere
        let fine = grid(&bbox([0.0, 0.0, 0.0], [0.8, 1.0, 1.0]), [8, 10, 10]);
        let coarse = grid(&bbox([0.0, 0.0, 0.0], [0.8, 1.0, 1.0]), [2, 3, 3]);
        let report = material_pieces(&fine, &overlap_volumes(&fine, &coarse));
        assert_eq!(report.split_elements, 0, "{report:?}");
        assert_eq!(report.max_pieces, 1);
        assert_eq!(report.detached_share, 0.0);
    }
}
