//! Virtual nodes: one coarse element per piece of the fine material inside it.
//!
//! An embedded coarse grid ties together parts of the body that pass
//! through one element but are joined only far away ([`super::pieces`]):
//! inside the element they share one linear field, and no tensor can undo
//! that. The virtual node algorithm (Molino, Bao and Fedkiw 2004; Nesme et
//! al. 2009 for embedded elastic bodies) gives such an element one copy per
//! piece, each holding only its piece's fine tets, and gives every coarse
//! vertex one copy per group of incident element copies whose material is
//! joined (the copies hold a common fine tet, or two fine tets that share a
//! face). A vertex where the parts meet only through other elements is
//! thereby split too, and a split element whose copies end up on the same
//! vertices is merged back: it would be the same element twice.
//!
//! The copies have the original geometry; what tells them apart is which
//! fine tets they hold, so the transfers between the fine and the split
//! coarse mesh ask which piece a point belongs to ([`SplitMesh::vertex_transfer`],
//! [`SplitMesh::at_points`], [`SplitMesh::at_fine_vertices`]). A mesh that
//! nothing splits gets no [`SplitMesh`], so its results are the same bit for bit.

use std::collections::{HashMap, HashSet};

use nalgebra::Vector3;
use rayon::prelude::*;

use super::pieces::{MINOR_PIECE, face_neighbours, find, piece_of_entries};
use super::{BARY_TOL, Location, OverlapTable, TetIndex, TransferMap, barycentric, locate, point_tet_distance};
use crate::mesh::TetMesh;

/// A coarse mesh with virtual nodes, its overlaps and where it came from.
#[derive(Clone, Debug)]
pub struct SplitMesh {
    /// Copies of the original elements (in their order, the largest piece
    /// first) on copies of its vertices (in their order).
    pub mesh: TetMesh,
    /// Each copy's row holds its piece's fine tets.
    pub overlaps: OverlapTable,
    /// Per element of `mesh`, the original element it copies.
    pub element_origin: Vec<usize>,
    /// Per vertex of `mesh`, the original vertex it copies.
    pub vertex_origin: Vec<usize>,
    /// Per vertex of `mesh` whose original has several copies: the fine
    /// tets its incident copies hold, ascending; empty for the others.
    candidates: Vec<Vec<usize>>,
}

/// What [`split_by_material`] found (`diagnostics.virtual_nodes`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VirtualNodeReport {
    /// Original elements with more than one copy.
    pub split_elements: usize,
    /// Elements and vertices the copies add.
    pub added_elements: usize,
    pub added_vertices: usize,
}

fn union(parent: &mut [usize], a: usize, b: usize) {
    let (a, b) = (find(parent, a), find(parent, b));
    if a != b {
        parent[a.max(b)] = a.min(b);
    }
}

/// Per fine tet, the rows (coarse elements) of `rows` that hold it.
fn holders(rows: &[Vec<(usize, f64)>], num_fine: usize) -> Vec<Vec<u32>> {
    let mut out = vec![Vec::new(); num_fine];
    for (s, row) in rows.iter().enumerate() {
        for &(q, _) in row {
            out[q].push(s as u32);
        }
    }
    out
}

/// Pairs of element copies (of different originals) whose material is
/// joined: a fine tet they both hold, or fine tets across a face.
fn joined_copies(rows: &[Vec<(usize, f64)>], origin: &[usize], neighbours: &[[u32; 4]]) -> HashSet<(u32, u32)> {
    let held = holders(rows, neighbours.len());
    let mut joined = HashSet::new();
    let mut join = |a: u32, b: u32| {
        if origin[a as usize] != origin[b as usize] {
            joined.insert((a.min(b), a.max(b)));
        }
    };
    for (q, h) in held.iter().enumerate() {
        for (i, &a) in h.iter().enumerate() {
            for &b in &h[i + 1..] {
                join(a, b);
            }
        }
        for &n in neighbours[q].iter().filter(|&&n| n != u32::MAX && n as usize > q) {
            for &a in h {
                for &b in &held[n as usize] {
                    join(a, b);
                }
            }
        }
    }
    joined
}

/// The copies' corners: per copy, its four vertex copies, and per vertex
/// copy its original. Around each original vertex the incident copies are
/// grouped by [`joined_copies`]; copies without material join the first
/// group with material (they only keep the mesh connected).
fn vertex_copies(
    coarse: &TetMesh,
    copies: &[Vec<usize>],
    origin: &[usize],
    rows: &[Vec<(usize, f64)>],
    joined: &HashSet<(u32, u32)>,
) -> (Vec<[usize; 4]>, Vec<usize>) {
    let mut incident: Vec<Vec<usize>> = vec![Vec::new(); coarse.num_vertices()];
    for (p, t) in coarse.tets.iter().enumerate() {
        for &v in t {
            incident[v].push(p);
        }
    }
    let mut corners = vec![[usize::MAX; 4]; origin.len()];
    let mut vertex_origin = Vec::with_capacity(coarse.num_vertices());
    for (v, elements) in incident.iter().enumerate() {
        let items: Vec<usize> = elements.iter().flat_map(|&p| copies[p].iter().copied()).collect();
        if items.is_empty() {
            vertex_origin.push(v);
            continue;
        }
        let mut parent: Vec<usize> = (0..items.len()).collect();
        for i in 0..items.len() {
            for j in i + 1..items.len() {
                let (a, b) = (items[i] as u32, items[j] as u32);
                if joined.contains(&(a.min(b), a.max(b))) {
                    union(&mut parent, i, j);
                }
            }
        }
        let anchor = (0..items.len()).find(|&i| !rows[items[i]].is_empty()).unwrap_or(0);
        for i in 0..items.len() {
            if rows[items[i]].is_empty() {
                union(&mut parent, i, anchor);
            }
        }
        let mut id_of: HashMap<usize, usize> = HashMap::new();
        for (i, &s) in items.iter().enumerate() {
            let root = find(&mut parent, i);
            let id = *id_of.entry(root).or_insert_with(|| {
                vertex_origin.push(v);
                vertex_origin.len() - 1
            });
            let local = coarse.tets[origin[s]].iter().position(|&w| w == v).expect("incident");
            corners[s][local] = id;
        }
    }
    (corners, vertex_origin)
}

/// The split of `coarse` by the pieces of the fine material in each
/// element (`overlaps` of `fine` on `coarse`); `None` when nothing splits.
pub fn split_by_material(fine: &TetMesh, coarse: &TetMesh, overlaps: &OverlapTable) -> Option<SplitMesh> {
    let neighbours = face_neighbours(fine);
    // pieces below MIN_PIECE_SHARE stay with the largest. Tried on the
    // 3x3x3 dragon and turtle grids and slotted-bar (2026-12-24): 0.1 and
    // 0.25 of the element's material instead moved freq_err by <= 0.4
    // points either way, so the split follows the same pieces the
    // diagnostics count.
    let pieces = piece_of_entries(overlaps, &neighbours, super::MIN_PIECE_SHARE);
    let mut origin = Vec::with_capacity(coarse.num_tets());
    let mut copies: Vec<Vec<usize>> = vec![Vec::new(); coarse.num_tets()];
    let mut rows: Vec<Vec<(usize, f64)>> = Vec::with_capacity(coarse.num_tets());
    // the rows without the minor pieces: what joins copies and locates vertices
    let mut cores: Vec<Vec<(usize, f64)>> = Vec::with_capacity(coarse.num_tets());
    for (p, (labels, count)) in pieces.iter().enumerate() {
        let entries = overlaps.entries_of_coarse(p);
        for k in 0..*count as u32 {
            copies[p].push(origin.len());
            origin.push(p);
            let of = |minor: bool| {
                let want = |l: u32| l & !MINOR_PIECE == k && (minor || l & MINOR_PIECE == 0);
                entries
                    .iter()
                    .zip(labels)
                    .filter(|e| want(*e.1))
                    .map(|e| *e.0)
                    .collect()
            };
            rows.push(of(true));
            cores.push(of(false));
        }
    }
    let joined = joined_copies(&cores, &origin, &neighbours);
    let (corners, vertex_origin) = vertex_copies(coarse, &copies, &origin, &cores, &joined);
    if vertex_origin.len() == coarse.num_vertices() {
        // no vertex split: every copy of an element sits on the same corners
        return None;
    }
    // merge copies of one element that sit on the same corners
    let mut tets = Vec::with_capacity(origin.len());
    let (mut element_origin, mut merged_rows, mut merged_cores) = (Vec::new(), Vec::new(), Vec::new());
    for (p, list) in copies.iter().enumerate() {
        let mut kept: Vec<(usize, [usize; 4])> = Vec::new();
        for &s in list {
            match kept.iter().position(|k| k.1 == corners[s]) {
                Some(i) => {
                    for (merged, own) in [(&mut merged_rows, &rows[s]), (&mut merged_cores, &cores[s])] {
                        let row: &mut Vec<(usize, f64)> = &mut merged[kept[i].0];
                        row.extend_from_slice(own);
                        row.sort_by_key(|e| e.0);
                    }
                }
                None => {
                    kept.push((tets.len(), corners[s]));
                    tets.push(corners[s]);
                    element_origin.push(p);
                    merged_rows.push(rows[s].clone());
                    merged_cores.push(cores[s].clone());
                }
            }
        }
    }
    let vertices: Vec<Vector3<f64>> = vertex_origin.iter().map(|&v| coarse.vertices[v]).collect();
    let mesh = TetMesh::new(vertices, tets);
    let mut count = vec![0usize; coarse.num_vertices()];
    vertex_origin.iter().for_each(|&v| count[v] += 1);
    let mut candidates: Vec<Vec<usize>> = vec![Vec::new(); mesh.num_vertices()];
    for (s, t) in mesh.tets.iter().enumerate() {
        for &c in t.iter().filter(|&&c| count[vertex_origin[c]] > 1) {
            candidates[c].extend(merged_cores[s].iter().map(|e| e.0));
        }
    }
    candidates.par_iter_mut().for_each(|c| {
        c.sort_unstable();
        c.dedup();
    });
    Some(SplitMesh {
        mesh,
        overlaps: OverlapTable::from_rows(merged_rows, overlaps.fine_covered().to_vec()),
        element_origin,
        vertex_origin,
        candidates,
    })
}

/// The mesh a split came from, rebuilt from the split mesh alone: vertices
/// at the same position merged (numbered by first appearance, which is the
/// original order: copies follow their original) and the copies of an
/// element, now on the same vertices, kept once. On a mesh without
/// coincident vertices, the mesh itself.
pub fn merge_copies(mesh: &TetMesh) -> TetMesh {
    let mut first: HashMap<[u64; 3], usize> = HashMap::new();
    let mut vertices = Vec::new();
    let index: Vec<usize> = mesh
        .vertices
        .iter()
        .map(|x| {
            *first.entry(x.map(f64::to_bits).into()).or_insert_with(|| {
                vertices.push(*x);
                vertices.len() - 1
            })
        })
        .collect();
    let mut seen = HashSet::new();
    let tets = mesh
        .tets
        .iter()
        .map(|t| t.map(|v| index[v]))
        .filter(|t| seen.insert(*t))
        .collect();
    TetMesh::new(vertices, tets)
}

/// `x` located among the fine tets `tets` alone: the one holding it best
/// (largest smallest barycentric coordinate), else the nearest; `None`
/// when every one of them is degenerate.
fn locate_among(fine: &TetMesh, tets: &[usize], x: &Vector3<f64>) -> Option<Location> {
    let min4 = |b: &[f64; 4]| b[0].min(b[1]).min(b[2]).min(b[3]);
    let mut inside: Option<(usize, [f64; 4])> = None;
    let mut nearest: Option<(usize, [f64; 4], f64)> = None;
    for &t in tets {
        let p = fine.tet_points(t);
        let Some(b) = barycentric(&p, x) else { continue };
        if min4(&b) >= -BARY_TOL {
            if inside.is_none_or(|(_, bi)| min4(&b) > min4(&bi)) {
                inside = Some((t, b));
            }
        } else if inside.is_none() {
            let d = point_tet_distance(&p, x);
            if nearest.is_none_or(|(_, bn, dn)| d < dn || (d == dn && min4(&b) > min4(&bn))) {
                nearest = Some((t, b, d));
            }
        }
    }
    match (inside, nearest) {
        (Some((tet, bary)), _) => Some(Location::Inside { tet, bary }),
        (None, Some((tet, bary, distance))) => Some(Location::Outside { tet, bary, distance }),
        (None, None) => None,
    }
}

impl SplitMesh {
    /// What the split added.
    pub fn report(&self) -> VirtualNodeReport {
        let originals = self.element_origin.last().map_or(0, |&p| p + 1);
        let mut copies = vec![0usize; originals];
        self.element_origin.iter().for_each(|&p| copies[p] += 1);
        VirtualNodeReport {
            split_elements: copies.iter().filter(|&&c| c > 1).count(),
            added_elements: self.element_origin.len() - originals,
            added_vertices: self.vertex_origin.len() - self.vertex_origin.last().map_or(0, |&v| v + 1),
        }
    }

    /// Fine displacements at the vertex copies: a copy of a split vertex
    /// interpolates (or extrapolates) from its own pieces' fine tets, every
    /// other vertex (no candidates) as [`TransferMap::new`] would.
    pub fn vertex_transfer(&self, fine: &TetMesh) -> TransferMap {
        let index = TetIndex::new(fine);
        let locs: Vec<Location> = (0..self.mesh.num_vertices())
            .into_par_iter()
            .map(|c| {
                let x = &self.mesh.vertices[c];
                locate_among(fine, &self.candidates[c], x).unwrap_or_else(|| locate(fine, &index, x))
            })
            .collect();
        TransferMap::from_locations(fine, &locs)
    }

    /// The coarse field at points of the fine body, each in the copy that
    /// holds one of its fine tets (`fine_tets[i]`) and contains it best; a
    /// point none of whose tets a copy holds goes where plain location puts
    /// it.
    fn at_points_in(&self, points: &[Vector3<f64>], fine_tets: &[Vec<usize>]) -> TransferMap {
        let rows: Vec<Vec<(usize, f64)>> = (0..self.overlaps.num_coarse())
            .map(|s| self.overlaps.entries_of_coarse(s).to_vec())
            .collect();
        let held = holders(&rows, self.overlaps.num_fine());
        let index = TetIndex::new(&self.mesh);
        let min4 = |b: &[f64; 4]| b[0].min(b[1]).min(b[2]).min(b[3]);
        let locs: Vec<Location> = points
            .par_iter()
            .zip(fine_tets)
            .map(|(x, tets)| {
                let plain = locate(&self.mesh, &index, x);
                let best = tets
                    .iter()
                    .flat_map(|&t| held[t].iter().map(|&s| s as usize))
                    .filter_map(|s| barycentric(&self.mesh.tet_points(s), x).map(|b| (s, b)))
                    .max_by(|a, b| min4(&a.1).total_cmp(&min4(&b.1)).then(b.0.cmp(&a.0)));
                match best {
                    Some((tet, bary)) if min4(&bary) >= -BARY_TOL => Location::Inside { tet, bary },
                    Some((tet, bary)) if !plain.is_inside() => Location::Outside {
                        tet,
                        bary,
                        distance: point_tet_distance(&self.mesh.tet_points(tet), x),
                    },
                    _ => plain,
                }
            })
            .collect();
        TransferMap::from_locations(&self.mesh, &locs)
    }

    /// The coarse field at `points` inside the fine body (probes, point
    /// forces): each point's fine tet decides its copy.
    pub fn at_points(&self, fine: &TetMesh, points: &[Vector3<f64>]) -> TransferMap {
        let index = TetIndex::new(fine);
        let tets: Vec<Vec<usize>> = points.par_iter().map(|x| vec![locate(fine, &index, x).tet()]).collect();
        self.at_points_in(points, &tets)
    }

    /// The coarse field at the fine mesh's vertices: a vertex's incident
    /// fine tets decide its copy.
    pub fn at_fine_vertices(&self, fine: &TetMesh) -> TransferMap {
        let mut tets: Vec<Vec<usize>> = vec![Vec::new(); fine.num_vertices()];
        for (t, tet) in fine.tets.iter().enumerate() {
            for &v in tet {
                tets[v].push(t);
            }
        }
        self.at_points_in(&fine.vertices, &tets)
    }
}

/// Fine displacements at the coarse vertices, through the virtual nodes
/// when there are any.
pub fn coarse_vertex_transfer(fine: &TetMesh, coarse: &TetMesh, split: Option<&SplitMesh>) -> TransferMap {
    match split {
        Some(s) => s.vertex_transfer(fine),
        None => TransferMap::new(fine, &coarse.vertices),
    }
}

/// The coarse field at points of the fine body, through the virtual nodes
/// when there are any.
pub fn coarse_at_points(
    fine: &TetMesh,
    coarse: &TetMesh,
    points: &[Vector3<f64>],
    split: Option<&SplitMesh>,
) -> TransferMap {
    match split {
        Some(s) => s.at_points(fine, points),
        None => TransferMap::new(coarse, points),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid;
    use crate::transfer::overlap_volumes;
    use crate::transfer::test_util::bbox;

    /// A U: two prongs (x < 0.3 and x > 0.7) joined by a base (z < 0.2),
    /// on a conforming fine grid.
    fn fork() -> TetMesh {
        let full = grid(&bbox([0.0, 0.0, 0.0], [1.0, 0.2, 1.0]), [10, 2, 10]);
        let keep: Vec<usize> = (0..full.num_tets())
            .filter(|&t| {
                let c = full.tet_centroid(t);
                c.z < 0.2 || c.x < 0.3 || c.x > 0.7
            })
            .collect();
        let mut index = vec![usize::MAX; full.num_vertices()];
        let mut vertices = Vec::new();
        let tets = keep
            .iter()
            .map(|&t| {
                full.tets[t].map(|v| {
                    if index[v] == usize::MAX {
                        index[v] = vertices.len();
                        vertices.push(full.vertices[v]);
                    }
                    index[v]
                })
            })
            .collect();
        TetMesh::new(vertices, tets)
    }

    fn coarse_over_fork() -> TetMesh {
        grid(&bbox([0.0, 0.0, 0.0], [1.0, 0.2, 1.0]), [1, 1, 2])
    }

    #[test]
    fn the_prongs_get_their_own_elements_and_vertices_above_the_base() {
        let (fine, coarse) = (fork(), coarse_over_fork());
        let overlaps = overlap_volumes(&fine, &coarse);
        let split = split_by_material(&fine, &coarse, &overlaps).expect("the upper cell holds two prongs");
        let report = split.report();
        assert!(report.split_elements >= 1 && report.added_vertices >= 1, "{report:?}");
        assert_eq!(split.mesh.num_tets(), coarse.num_tets() + report.added_elements);
        // every copy holds one piece: nothing is split any more
        assert_eq!(
            crate::transfer::material_pieces(&fine, &split.overlaps).split_elements,
            0
        );
        // the copies share out each element's material, and every fine tet's
        for p in 0..coarse.num_tets() {
            let copies: f64 = (0..split.mesh.num_tets())
                .filter(|&s| split.element_origin[s] == p)
                .map(|s| split.overlaps.coarse_covered_volume(s))
                .sum();
            assert!(
                (copies - overlaps.coarse_covered_volume(p)).abs() < 1e-14,
                "element {p}"
            );
        }
        // the top vertices (z = 1) are split: one copy per prong; the
        // bottom ones (z = 0, under the base) are not
        for (c, &v) in split.vertex_origin.iter().enumerate() {
            let copies = split.vertex_origin.iter().filter(|&&w| w == v).count();
            let z = coarse.vertices[v].z;
            if z == 0.0 {
                assert_eq!(copies, 1, "vertex {v}");
            }
            if z == 1.0 {
                assert_eq!(copies, 2, "vertex {v}");
            }
            assert_eq!(split.mesh.vertices[c], coarse.vertices[v]);
        }
        // a copy sits on copies of its element's vertices
        for (s, t) in split.mesh.tets.iter().enumerate() {
            let p = split.element_origin[s];
            assert_eq!(t.map(|c| split.vertex_origin[c]), coarse.tets[p]);
        }
        // the split mesh alone gives the original back
        assert_eq!(merge_copies(&split.mesh), coarse);
    }

    #[test]
    fn each_vertex_copy_sees_its_own_prong_and_each_fine_vertex_its_own_copy() {
        let (fine, coarse) = (fork(), coarse_over_fork());
        let split = split_by_material(&fine, &coarse, &overlap_volumes(&fine, &coarse)).unwrap();
        // a fine field affine on each prong (different maps; the base moves
        // with the left one): a copy of a split vertex reproduces its own
        // prong's map exactly (extrapolation of an affine field is exact)
        let left = |x: &Vector3<f64>| Vector3::new(0.1 * x.z, 0.02 * x.x, -0.03 * x.y);
        let right = |x: &Vector3<f64>| Vector3::new(-0.2 * x.z + 0.01, 0.05 * x.y, 0.04 * x.x);
        let on_right = |x: &Vector3<f64>| x.x > 0.6 && x.z > 0.2 + 1e-9;
        let u: Vec<f64> = fine
            .vertices
            .iter()
            .flat_map(|x| {
                let d = if on_right(x) { right(x) } else { left(x) };
                [d.x, d.y, d.z]
            })
            .collect();
        let at = split.vertex_transfer(&fine).apply(&u);
        let mut checked = 0;
        for c in 0..split.mesh.num_vertices() {
            let x = split.mesh.vertices[c];
            if split.candidates[c].is_empty() || x.z < 0.9 {
                continue;
            }
            let prong_right = split.candidates[c].iter().all(|&t| fine.tet_centroid(t).x > 0.6);
            let expect = if prong_right { right(&x) } else { left(&x) };
            let got = Vector3::new(at[3 * c], at[3 * c + 1], at[3 * c + 2]);
            assert!((got - expect).norm() < 1e-12, "copy {c}: {got:?} vs {expect:?}");
            checked += 1;
        }
        assert!(checked >= 4, "{checked} top copies checked");
        // the other way: a coarse field that is one affine map on the copies
        // of the right prong and another elsewhere reaches each fine vertex
        // of the upper prongs through its own prong's copy
        let right_copy: Vec<bool> = (0..split.mesh.num_vertices())
            .map(|c| {
                !split.candidates[c].is_empty() && split.candidates[c].iter().all(|&t| fine.tet_centroid(t).x > 0.6)
            })
            .collect();
        let uc: Vec<f64> = (0..split.mesh.num_vertices())
            .flat_map(|c| {
                let x = split.mesh.vertices[c];
                let d = if right_copy[c] { right(&x) } else { left(&x) };
                [d.x, d.y, d.z]
            })
            .collect();
        let to_fine = split.at_fine_vertices(&fine);
        let at_fine = to_fine.apply(&uc);
        for (v, x) in fine.vertices.iter().enumerate() {
            // on the top face only the split (top) vertices weigh: the
            // copies at z = 0.5 are shared with the base's cell
            if x.z < 1.0 - 1e-12 {
                continue;
            }
            let expect = if x.x > 0.6 { right(x) } else { left(x) };
            let got = Vector3::new(at_fine[3 * v], at_fine[3 * v + 1], at_fine[3 * v + 2]);
            assert!(
                (got - expect).norm() < 1e-12,
                "fine vertex {v} at {x:?}: {got:?} vs {expect:?}"
            );
        }
    }

    #[test]
    fn a_mesh_whose_elements_hold_one_piece_each_is_not_split() {
        let fine = grid(&bbox([0.0, 0.0, 0.0], [0.8, 1.0, 1.0]), [8, 10, 10]);
        let coarse = grid(&bbox([0.0, 0.0, 0.0], [0.8, 1.0, 1.0]), [2, 3, 3]);
        assert!(split_by_material(&fine, &coarse, &overlap_volumes(&fine, &coarse)).is_none());
    }
}
