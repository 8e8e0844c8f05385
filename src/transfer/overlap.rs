//! Exact intersection volumes of fine and coarse tets.
//!
//! Volume-weighted averages of fine quantities over coarse elements need
//! |T_q ∩ T_p| for every fine tet q and coarse tet p. The intersection of two
//! tets is a convex polyhedron: we clip one tet (kept as a closed surface of
//! outward-oriented polygon faces) by the four half-spaces of the other and
//! take the volume of the result by the divergence theorem (fanning every
//! face from one point).
//!
//! Robustness is the point, because the meshes we intersect are typically
//! grids over the same box: outer faces coincide, vertices of one mesh lie
//! exactly on faces and edges of the other, and a coarse mesh may equal the
//! fine one. Three rules make such input safe:
//!
//! * signed distances to a clipping plane with |s| <= eps (eps =
//!   [`OVERLAP_EPS_REL`] times the largest edge of the two tets) are snapped
//!   to 0, and every point's distance is computed once per plane from the same
//!   coordinates, so all faces sharing a vertex agree on its side;
//! * a plane that has no vertex strictly outside changes nothing, and one
//!   with no vertex strictly inside empties the polyhedron: coplanar faces and
//!   touching tets never produce sliver polygons;
//! * the hole a clip leaves is closed by caps built from exactly the clipped
//!   edges on the plane that have no reversed twin, and edge/plane crossings
//!   are computed from the inside endpoint so both faces of an edge get the
//!   identical point: the surface stays closed (each edge used once in each
//!   direction), so the divergence-theorem volume is right to O(eps * area)
//!   even where snapping makes a nearly coplanar face inconsistent with the
//!   plane. (A convex-hull cap does not have this property: it can overlap a
//!   kept, nearly coplanar face and double count it; a test guards this.)
//!
//! The result is clamped to [0, min(|a|, |b|)].

use nalgebra::Vector3;
use rayon::prelude::*;

use super::TetIndex;
use super::spatial::boxes_overlap;
use crate::mesh::{BoundingBox, TetMesh, signed_volume, tet_edge_lengths};

/// Snapping tolerance for signed distances, relative to the largest edge
/// length of the two tets being intersected.
pub const OVERLAP_EPS_REL: f64 = 1e-12;
/// Table entries with volume <= this fraction of the smaller tet's volume are
/// left out (they are rounding residue of touching tets).
const DROP_REL: f64 = 1e-14;

/// Outward faces of a positively oriented tet (vertex order of each face is
/// counter-clockwise seen from outside).
const FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]];

/// Half-space n·(x - origin) <= 0, n a unit outward normal.
#[derive(Clone, Copy, Debug)]
struct Plane {
    normal: Vector3<f64>,
    origin: Vector3<f64>,
}

impl Plane {
    fn distance(&self, x: &Vector3<f64>) -> f64 {
        self.normal.dot(&(x - self.origin))
    }
}

/// A tet prepared for intersection: positive orientation, outward planes.
#[derive(Clone, Copy, Debug)]
struct Solid {
    pts: [Vector3<f64>; 4],
    planes: [Plane; 4],
    volume: f64,
    max_edge: f64,
    bbox: BoundingBox,
}

impl Solid {
    /// `None` for a degenerate (zero-volume or non-finite) tet.
    fn new(p: &[Vector3<f64>; 4]) -> Option<Self> {
        let mut pts = *p;
        let mut volume = signed_volume(&pts[0], &pts[1], &pts[2], &pts[3]);
        if volume < 0.0 {
            pts.swap(2, 3);
            volume = -volume;
        }
        if !(volume > 0.0 && volume.is_finite()) {
            return None;
        }
        let planes = FACES.map(|[i, j, k]| Plane {
            normal: (pts[j] - pts[i]).cross(&(pts[k] - pts[i])).normalize(),
            origin: pts[i],
        });
        Some(Self {
            pts,
            planes,
            volume,
            max_edge: tet_edge_lengths(&pts).into_iter().fold(0.0, f64::max),
            bbox: BoundingBox::of_points(&pts),
        })
    }
}

/// A convex polyhedron as outward-oriented polygon faces; face f is
/// `points[face_end[f-1]..face_end[f]]`.
#[derive(Clone, Debug, Default)]
struct Polyhedron {
    points: Vec<Vector3<f64>>,
    face_end: Vec<usize>,
}

impl Polyhedron {
    fn clear(&mut self) {
        self.points.clear();
        self.face_end.clear();
    }

    fn faces(&self) -> impl Iterator<Item = &[Vector3<f64>]> {
        let starts = std::iter::once(0).chain(self.face_end.iter().copied());
        starts.zip(self.face_end.iter()).map(|(s, &e)| &self.points[s..e])
    }

    /// Volume by the divergence theorem: the sum of the signed tets fanned
    /// from the mean of the points over every face. For a closed surface the
    /// result does not depend on that point; the mean keeps terms small.
    fn volume(&self) -> f64 {
        if self.points.is_empty() {
            return 0.0;
        }
        let c = self.points.iter().sum::<Vector3<f64>>() / self.points.len() as f64;
        self.faces()
            .map(|f| {
                (1..f.len() - 1)
                    .map(|i| signed_volume(&c, &f[0], &f[i], &f[i + 1]))
                    .sum::<f64>()
            })
            .sum()
    }
}

/// Reusable buffers for clipping (one per thread), so the inner loop does
/// not allocate.
#[derive(Default)]
struct Clipper {
    poly: Polyhedron,
    next: Polyhedron,
    dist: Vec<f64>,
    /// For each point of `next`: whether it lies on the current plane.
    on_plane: Vec<bool>,
    /// Directed edges of `next` with both ends on the plane, and whether
    /// each has been matched with its reverse.
    edges: Vec<(Vector3<f64>, Vector3<f64>, bool)>,
}

impl Clipper {
    fn load(&mut self, s: &Solid) {
        self.poly.clear();
        for f in FACES {
            self.poly.points.extend(f.map(|i| s.pts[i]));
            self.poly.face_end.push(self.poly.points.len());
        }
    }

    /// Keeps the part of the polyhedron with `plane.distance <= 0`. Returns
    /// false when nothing of positive volume is left.
    ///
    /// Every face is clipped on its own (Sutherland–Hodgman); the hole this
    /// leaves is closed by cap polygons made of exactly the clipped edges
    /// that lie on the plane and have no reversed twin in another face. The
    /// surface therefore stays closed even where snapping makes the
    /// classification slightly inconsistent with the geometry (a face nearly
    /// coplanar with the plane), and the divergence-theorem volume stays
    /// within O(eps * area) of the truth. Convexity of faces is not needed.
    fn clip(&mut self, plane: &Plane, eps: f64) -> bool {
        self.dist.clear();
        self.dist.extend(self.poly.points.iter().map(|x| {
            let s = plane.distance(x);
            if s.abs() <= eps { 0.0 } else { s }
        }));
        if !self.dist.iter().any(|&s| s > 0.0) {
            return true;
        }
        if !self.dist.iter().any(|&s| s < 0.0) {
            self.poly.clear();
            return false;
        }
        self.next.clear();
        self.on_plane.clear();
        let mut start = 0;
        for f in 0..self.poly.face_end.len() {
            let end = self.poly.face_end[f];
            let (pts, dist) = (&self.poly.points[start..end], &self.dist[start..end]);
            start = end;
            if !dist.iter().any(|&s| s < 0.0) {
                // Nothing strictly inside: its edges on the plane become cap
                // edges, because no kept face matches them.
                continue;
            }
            let first = self.next.points.len();
            let push = |x: Vector3<f64>, zero: bool, next: &mut Polyhedron, on_plane: &mut Vec<bool>| {
                // Skip repeats (an intersection rounding onto an endpoint);
                // both faces of the edge see the same points, so they agree.
                if next.points.len() > first && next.points[next.points.len() - 1] == x {
                    return;
                }
                next.points.push(x);
                on_plane.push(zero);
            };
            for i in 0..pts.len() {
                let j = (i + 1) % pts.len();
                let (si, sj) = (dist[i], dist[j]);
                if si <= 0.0 {
                    push(pts[i], si == 0.0, &mut self.next, &mut self.on_plane);
                }
                if (si < 0.0 && sj > 0.0) || (si > 0.0 && sj < 0.0) {
                    // From the inside endpoint, so that the face on the other
                    // side of this edge computes the identical point.
                    let (a, sa, b, sb) = if si < 0.0 {
                        (pts[i], si, pts[j], sj)
                    } else {
                        (pts[j], sj, pts[i], si)
                    };
                    push(a + (b - a) * (sa / (sa - sb)), true, &mut self.next, &mut self.on_plane);
                }
            }
            if self.next.points.len() > first + 1
                && self.next.points[first] == self.next.points[self.next.points.len() - 1]
            {
                self.next.points.pop();
                self.on_plane.pop();
            }
            if self.next.points.len() - first >= 3 {
                self.next.face_end.push(self.next.points.len());
            } else {
                self.next.points.truncate(first);
                self.on_plane.truncate(first);
            }
        }
        self.push_caps();
        std::mem::swap(&mut self.poly, &mut self.next);
        if self.poly.face_end.is_empty() {
            return false;
        }
        true
    }

    /// Closes the clipped surface: directed edges with both ends on the
    /// plane that have no reversed twin are the boundary of the hole; reversed
    /// and chained into cycles, they are the cap faces (every vertex has as
    /// many unmatched edges in as out, so chaining always closes).
    fn push_caps(&mut self) {
        self.edges.clear();
        let mut start = 0;
        for &end in &self.next.face_end {
            for i in start..end {
                let j = if i + 1 == end { start } else { i + 1 };
                if self.on_plane[i] && self.on_plane[j] {
                    self.edges.push((self.next.points[i], self.next.points[j], false));
                }
            }
            start = end;
        }
        let n = self.edges.len();
        for e in 0..n {
            if self.edges[e].2 {
                continue;
            }
            let (u, v) = (self.edges[e].0, self.edges[e].1);
            if let Some(m) = (e + 1..n).find(|&m| !self.edges[m].2 && self.edges[m].0 == v && self.edges[m].1 == u) {
                self.edges[e].2 = true;
                self.edges[m].2 = true;
            }
        }
        // Unmatched edges reversed: cap edges v -> u. Chain them.
        for e in 0..n {
            if self.edges[e].2 {
                continue;
            }
            self.edges[e].2 = true;
            let (head, mut tail) = (self.edges[e].1, self.edges[e].0);
            let first = self.next.points.len();
            self.next.points.push(head);
            while tail != head {
                self.next.points.push(tail);
                let Some(m) = (0..n).find(|&m| !self.edges[m].2 && self.edges[m].1 == tail) else {
                    break; // cannot happen for a closed input surface
                };
                self.edges[m].2 = true;
                tail = self.edges[m].0;
            }
            if self.next.points.len() - first >= 3 {
                self.next.face_end.push(self.next.points.len());
            } else {
                self.next.points.truncate(first);
            }
        }
    }
}

/// Whether all of `pts` are outside one plane (`Some(0)`: disjoint up to a
/// measure-zero contact) or all inside all planes (`Some(1)`), else `None`.
fn classify(pts: &[Vector3<f64>; 4], planes: &[Plane; 4], eps: f64) -> Option<u8> {
    let mut all_inside = true;
    for plane in planes {
        let s = pts.map(|x| plane.distance(&x));
        if s.iter().all(|&d| d >= -eps) {
            return Some(0);
        }
        all_inside &= s.iter().all(|&d| d <= eps);
    }
    all_inside.then_some(1)
}

/// |a ∩ b| for prepared tets, clamped to [0, min(|a|, |b|)].
fn intersect(clipper: &mut Clipper, a: &Solid, b: &Solid) -> f64 {
    intersect_unclamped(clipper, a, b).clamp(0.0, a.volume.min(b.volume))
}

/// |a ∩ b| clipping `a` by the planes of `b`, before clamping (rounding and
/// snapping may put it a hair outside [0, min(|a|, |b|)]).
fn intersect_unclamped(clipper: &mut Clipper, a: &Solid, b: &Solid) -> f64 {
    let eps = OVERLAP_EPS_REL * a.max_edge.max(b.max_edge);
    let grown = BoundingBox {
        min: b.bbox.min.add_scalar(-eps),
        max: b.bbox.max.add_scalar(eps),
    };
    let max = a.volume.min(b.volume);
    if !boxes_overlap(&a.bbox, &grown) {
        return 0.0;
    }
    match classify(&a.pts, &b.planes, eps) {
        Some(0) => return 0.0,
        Some(_) => return max,
        None => {}
    }
    match classify(&b.pts, &a.planes, eps) {
        Some(0) => return 0.0,
        Some(_) => return max,
        None => {}
    }
    clipper.load(a);
    for plane in &b.planes {
        if !clipper.clip(plane, eps) {
            return 0.0;
        }
    }
    clipper.poly.volume()
}

/// Exact volume of the intersection of two tets (any orientation; 0 if
/// either is degenerate), robust to coincident faces, vertices on faces and
/// edges, identical, touching and disjoint tets.
pub fn tet_intersection_volume(a: &[Vector3<f64>; 4], b: &[Vector3<f64>; 4]) -> f64 {
    match (Solid::new(a), Solid::new(b)) {
        (Some(a), Some(b)) => intersect(&mut Clipper::default(), &a, &b),
        _ => 0.0,
    }
}

/// Sparse table of |T_q ∩ T_p| for fine tets q and coarse tets p, stored
/// CSR-style by coarse tet, with fine tets ascending within a row.
#[derive(Clone, Debug, PartialEq)]
pub struct OverlapTable {
    offsets: Vec<usize>,
    entries: Vec<(usize, f64)>,
    fine_covered: Vec<f64>,
}

impl OverlapTable {
    /// A table of the given rows (fine tets ascending within each) with
    /// the fine tets' covered volumes: one row per coarse tet.
    pub(crate) fn from_rows(rows: Vec<Vec<(usize, f64)>>, fine_covered: Vec<f64>) -> Self {
        let mut offsets = Vec::with_capacity(rows.len() + 1);
        offsets.push(0);
        let mut entries = Vec::with_capacity(rows.iter().map(Vec::len).sum());
        for row in rows {
            entries.extend(row);
            offsets.push(entries.len());
        }
        Self {
            offsets,
            entries,
            fine_covered,
        }
    }

    /// Per fine tet, the covered volume Σ_p |T_q ∩ T_p|.
    pub(crate) fn fine_covered(&self) -> &[f64] {
        &self.fine_covered
    }

    pub fn num_coarse(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn num_fine(&self) -> usize {
        self.fine_covered.len()
    }

    /// Number of stored (fine, coarse) pairs.
    pub fn nnz(&self) -> usize {
        self.entries.len()
    }

    /// Row starts: coarse tet p owns `entries()[offsets()[p]..offsets()[p+1]]`.
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }

    pub fn entries(&self) -> &[(usize, f64)] {
        &self.entries
    }

    /// (fine tet q, |T_q ∩ T_p|) for coarse tet p, q ascending.
    pub fn entries_of_coarse(&self, p: usize) -> &[(usize, f64)] {
        &self.entries[self.offsets[p]..self.offsets[p + 1]]
    }

    /// Σ_q |T_q ∩ T_p| = |T_p ∩ fine domain|.
    pub fn coarse_covered_volume(&self, p: usize) -> f64 {
        self.entries_of_coarse(p).iter().map(|e| e.1).sum()
    }

    /// Σ_p |T_q ∩ T_p| = |T_q ∩ coarse domain|.
    pub fn fine_covered_volume(&self, q: usize) -> f64 {
        self.fine_covered[q]
    }
}

/// All nonzero |T_q ∩ T_p|, in parallel over coarse tets; candidates come
/// from a spatial index over the fine mesh queried with each coarse tet's
/// bounding box. Degenerate tets contribute nothing.
pub fn overlap_volumes(fine: &TetMesh, coarse: &TetMesh) -> OverlapTable {
    overlap_volumes_cancellable(fine, coarse, &|| false).expect("never cancelled")
}

/// [`overlap_volumes`], polling `cancelled` per coarse tet; `None` when it said stop.
pub fn overlap_volumes_cancellable(
    fine: &TetMesh,
    coarse: &TetMesh,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Option<OverlapTable> {
    let index = TetIndex::new(fine);
    if cancelled() {
        return None;
    }
    let table = overlap_volumes_polling(fine, &index, coarse, cancelled);
    (!cancelled()).then_some(table)
}

/// As [`overlap_volumes`], reusing an index built from `fine`.
pub fn overlap_volumes_with_index(fine: &TetMesh, index: &TetIndex, coarse: &TetMesh) -> OverlapTable {
    overlap_volumes_polling(fine, index, coarse, &|| false)
}

/// The table, skipping the remaining coarse tets once `cancelled` says stop
/// (the caller then drops the partial table).
fn overlap_volumes_polling(
    fine: &TetMesh,
    index: &TetIndex,
    coarse: &TetMesh,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> OverlapTable {
    let solids: Vec<Option<Solid>> = (0..fine.num_tets())
        .into_par_iter()
        .map(|q| Solid::new(&fine.tet_points(q)))
        .collect();
    let rows: Vec<Vec<(usize, f64)>> = (0..coarse.num_tets())
        .into_par_iter()
        .map_init(Clipper::default, |clipper, p| {
            if cancelled() {
                return Vec::new();
            }
            let Some(cp) = Solid::new(&coarse.tet_points(p)) else {
                return Vec::new();
            };
            index
                .candidates_box(&cp.bbox)
                .into_iter()
                .filter_map(|q| {
                    let fq = solids[q].as_ref()?;
                    let v = intersect(clipper, fq, &cp);
                    (v > DROP_REL * fq.volume.min(cp.volume)).then_some((q, v))
                })
                .collect()
        })
        .collect();
    let mut offsets = Vec::with_capacity(rows.len() + 1);
    offsets.push(0);
    let mut entries = Vec::with_capacity(rows.iter().map(Vec::len).sum());
    let mut fine_covered = vec![0.0; fine.num_tets()];
    for row in rows {
        for &(q, v) in &row {
            fine_covered[q] += v;
        }
        entries.extend(row);
        offsets.push(entries.len());
    }
    OverlapTable {
        offsets,
        entries,
        fine_covered,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid;
    use crate::transfer::test_util::{Rng, assert_close, bbox, jitter_grid};
    use proptest::prelude::*;

    /// A tet with corners in [-1, 1]^3 and volume above 0.05 (not flat,
    /// so that relative tolerances mean something); a failing one shrinks
    /// towards small coordinates.
    fn tet() -> impl Strategy<Value = [Vector3<f64>; 4]> {
        prop::array::uniform4(prop::array::uniform3(-1.0f64..1.0))
            .prop_map(|p| p.map(Vector3::from))
            .prop_filter("flat tet", |p| vol(p) > 0.05)
    }

    fn vol(p: &[Vector3<f64>; 4]) -> f64 {
        signed_volume(&p[0], &p[1], &p[2], &p[3]).abs()
    }

    fn kuhn(t: f64) -> [Vector3<f64>; 4] {
        // {1 >= x >= y >= z >= 0} translated by t(1, 1, 1)
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 1.0, 1.0]]
            .map(|c| Vector3::from(c) + Vector3::repeat(t))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        #[test]
        fn identical_tets_overlap_fully(a in tet()) {
            assert_close(tet_intersection_volume(&a, &a), vol(&a), vol(&a), 1e-12, "identical");
            // Same tet, vertices listed in another (negative) order.
            let b = [a[1], a[0], a[2], a[3]];
            assert_close(tet_intersection_volume(&a, &b), vol(&a), vol(&a), 1e-12, "reordered");
        }

        #[test]
        fn disjoint_and_touching_tets_have_zero_overlap(a in tet()) {
            let far = a.map(|x| x + Vector3::new(5.0, 0.0, 0.0));
            prop_assert_eq!(tet_intersection_volume(&a, &far), 0.0);
            // Reflect through face (0, 1, 2): shares that face, no volume.
            let n = (a[1] - a[0]).cross(&(a[2] - a[0])).normalize();
            let mirror = a[3] - 2.0 * n * n.dot(&(a[3] - a[0]));
            let b = [a[0], a[1], a[2], mirror];
            prop_assert_eq!(tet_intersection_volume(&a, &b), 0.0);
            prop_assert_eq!(tet_intersection_volume(&b, &a), 0.0);
            // Touching at a vertex only.
            let c = a.map(|x| a[0] - (x - a[0]));
            prop_assert_eq!(tet_intersection_volume(&a, &c), 0.0);
        }
    }

    #[test]
    fn kuhn_tets_of_a_cube_touch_without_overlap() {
        // The six Kuhn tets of a cube touch pairwise along faces and edges.
        let cube = grid(&bbox([0.0; 3], [1.0; 3]), [1, 1, 1]);
        for s in 0..6 {
            for t in 0..6 {
                let v = tet_intersection_volume(&cube.tet_points(s), &cube.tet_points(t));
                if s == t {
                    assert_close(v, 1.0 / 6.0, 1.0 / 6.0, 1e-12, "self");
                } else {
                    assert_eq!(v, 0.0, "kuhn tets {s} and {t}");
                }
            }
        }
    }

    #[test]
    fn translated_kuhn_tets_match_closed_form() {
        // Kuhn ∩ (Kuhn + t(1,1,1)) = {1 >= x >= y >= z >= t}: (1 - t)^3 / 6.
        for t in [0.0, 0.1, 0.3, 0.5, 0.75, 1.0, 1.5] {
            let want = (1.0f64 - t).max(0.0).powi(3) / 6.0;
            let got = tet_intersection_volume(&kuhn(0.0), &kuhn(t));
            assert_close(got, want, 1.0 / 6.0, 1e-13, &format!("t = {t}"));
            let back = tet_intersection_volume(&kuhn(t), &kuhn(0.0));
            assert_close(back, want, 1.0 / 6.0, 1e-13, &format!("t = {t} swapped"));
        }
        // Translation by half an edge along x: {0 <= z <= y <= x - 1/2 <= 1/2}.
        let a = kuhn(0.0);
        let b = a.map(|x| x + Vector3::new(0.5, 0.0, 0.0));
        assert_close(tet_intersection_volume(&a, &b), 1.0 / 48.0, 1.0 / 6.0, 1e-13, "x shift");
    }

    /// Fraction of a Kuhn tet of a grid cell with `x_axis <= c`. The tet is
    /// {ordering of the local coordinates}: with x_axis the m-th largest, the
    /// fraction is the probability that the m-th order statistic of three
    /// uniforms is <= t (t the local coordinate of c).
    fn kuhn_fraction_below(p: &[Vector3<f64>; 4], axis: usize, c: f64) -> f64 {
        let b = BoundingBox::of_points(p);
        let local = (p.iter().sum::<Vector3<f64>>() / 4.0 - b.min).component_div(&b.extent());
        let rank = (0..3).filter(|&a| local[a] > local[axis]).count(); // 0: largest
        let t = ((c - b.min[axis]) / b.extent()[axis]).clamp(0.0, 1.0);
        match rank {
            0 => t.powi(3),
            1 => 3.0 * t * t - 2.0 * t.powi(3),
            _ => 1.0 - (1.0 - t).powi(3),
        }
    }

    #[test]
    fn unit_cube_against_half_shifted_cube() {
        let a = grid(&bbox([0.0; 3], [1.0; 3]), [1, 1, 1]);
        let b = grid(&bbox([0.5, 0.0, 0.0], [1.5, 1.0, 1.0]), [1, 1, 1]);
        let table = overlap_volumes(&a, &b);
        let total: f64 = (0..6).map(|p| table.coarse_covered_volume(p)).sum();
        assert_close(total, 0.5, 1.0, 1e-13, "total");
        for q in 0..6 {
            let want = (1.0 - kuhn_fraction_below(&a.tet_points(q), 0, 0.5)) / 6.0;
            assert_close(table.fine_covered_volume(q), want, 1.0 / 6.0, 1e-13, "fine side");
        }
        for p in 0..6 {
            let want = kuhn_fraction_below(&b.tet_points(p), 0, 1.0) / 6.0;
            assert_close(table.coarse_covered_volume(p), want, 1.0 / 6.0, 1e-13, "coarse side");
        }
        // Pairwise: symmetric in the arguments.
        for p in 0..6 {
            for &(q, v) in table.entries_of_coarse(p) {
                let w = tet_intersection_volume(&b.tet_points(p), &a.tet_points(q));
                assert_close(v, w, 1.0 / 6.0, 1e-13, "symmetry");
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// |a ∩ b| = |b ∩ a|, and splitting b into 4 tets around an
        /// interior point (faces shared exactly) gives the same total.
        #[test]
        fn random_pairs_are_symmetric_and_additive(a in tet(), b in tet()) {
            let v = tet_intersection_volume(&a, &b);
            let (sa, sb) = (Solid::new(&a).unwrap(), Solid::new(&b).unwrap());
            let raw = intersect_unclamped(&mut Clipper::default(), &sa, &sb);
            assert_close(raw, v, vol(&a), 1e-12, "clamping changed a generic pair");
            assert_close(tet_intersection_volume(&b, &a), v, vol(&a), 1e-12, "symmetry");
            let c = (b[0] + b[1] * 2.0 + b[2] * 3.0 + b[3] * 4.0) / 10.0;
            let parts: f64 = (0..4)
                .map(|i| {
                    let mut s = b;
                    s[i] = c;
                    tet_intersection_volume(&a, &s)
                })
                .sum();
            assert_close(parts, v, vol(&a), 1e-12, "additivity");
        }
    }

    /// Clamping may only absorb rounding: the raw clipped volume of every
    /// candidate pair lies within 1e-10 relative of [0, min(|a|, |b|)].
    fn check_unclamped(fine: &TetMesh, coarse: &TetMesh) {
        let index = TetIndex::new(fine);
        let mut clipper = Clipper::default();
        for p in 0..coarse.num_tets() {
            let cp = Solid::new(&coarse.tet_points(p)).unwrap();
            for q in index.candidates_box(&cp.bbox) {
                let fq = Solid::new(&fine.tet_points(q)).unwrap();
                let v = intersect_unclamped(&mut clipper, &fq, &cp);
                let max = fq.volume.min(cp.volume);
                assert!(
                    v >= -1e-10 * max && v <= max * (1.0 + 1e-10),
                    "raw {v:e} outside [0, {max:e}]"
                );
            }
        }
    }

    fn check_partition(fine: &TetMesh, coarse: &TetMesh, table: &OverlapTable, coarse_want: &[f64], fine_want: &[f64]) {
        let scale_c = coarse.volumes().iter().fold(0.0, |a: f64, &b| a.max(b));
        let scale_f = fine.volumes().iter().fold(0.0, |a: f64, &b| a.max(b));
        assert_eq!(table.num_coarse(), coarse.num_tets());
        assert_eq!(table.num_fine(), fine.num_tets());
        for (p, &want) in coarse_want.iter().enumerate() {
            assert_close(
                table.coarse_covered_volume(p),
                want,
                scale_c,
                1e-10,
                &format!("coarse {p}"),
            );
        }
        for (q, &want) in fine_want.iter().enumerate() {
            if want.is_finite() {
                assert_close(table.fine_covered_volume(q), want, scale_f, 1e-10, &format!("fine {q}"));
            }
        }
        let total_c: f64 = (0..table.num_coarse()).map(|p| table.coarse_covered_volume(p)).sum();
        let total_f: f64 = (0..table.num_fine()).map(|q| table.fine_covered_volume(q)).sum();
        assert_close(total_c, total_f, total_c, 1e-12, "totals");
        for p in 0..table.num_coarse() {
            let row = table.entries_of_coarse(p);
            assert!(row.windows(2).all(|w| w[0].0 < w[1].0));
            assert!(row.iter().all(|e| e.1 > 0.0 && e.1.is_finite()));
        }
    }

    #[test]
    fn partition_of_unity_aligned_non_nested_grids() {
        let b = bbox([0.0, 0.0, 0.0], [1.0, 1.0, 2.0]);
        let fine = grid(&b, [4, 4, 8]);
        let coarse = grid(&b, [2, 2, 3]);
        let table = overlap_volumes(&fine, &coarse);
        check_partition(&fine, &coarse, &table, &coarse.volumes(), &fine.volumes());
        // Nested too: fine vertices exactly on coarse faces and edges.
        let coarse = grid(&b, [2, 2, 4]);
        let table = overlap_volumes(&fine, &coarse);
        check_partition(&fine, &coarse, &table, &coarse.volumes(), &fine.volumes());
    }

    #[test]
    fn partition_of_unity_shifted_coarse_grid() {
        let b = bbox([0.0, 0.0, 0.0], [1.0, 1.0, 2.0]);
        let fine = grid(&b, [4, 4, 8]);
        for (axis, shift) in [(0, 0.25), (0, 0.3), (2, -0.2), (1, 0.5)] {
            let mut cb = b;
            cb.min[axis] += shift;
            cb.max[axis] += shift;
            let coarse = grid(&cb, [2, 2, 3]);
            let table = overlap_volumes(&fine, &coarse);
            // Coarse tets stick out of the fine box on one side, fine tets
            // out of the coarse box on the other; both are cut by one
            // axis-aligned plane, for which the Kuhn closed form applies.
            let coarse_want: Vec<f64> = (0..coarse.num_tets())
                .map(|p| {
                    let t = coarse.tet_points(p);
                    let f = kuhn_fraction_below(&t, axis, b.max[axis]) - kuhn_fraction_below(&t, axis, b.min[axis]);
                    coarse.tet_volume(p) * f
                })
                .collect();
            let fine_want: Vec<f64> = (0..fine.num_tets())
                .map(|q| {
                    let t = fine.tet_points(q);
                    let f = kuhn_fraction_below(&t, axis, cb.max[axis]) - kuhn_fraction_below(&t, axis, cb.min[axis]);
                    fine.tet_volume(q) * f
                })
                .collect();
            check_partition(&fine, &coarse, &table, &coarse_want, &fine_want);
            let covered = b.extent().product() - shift.abs() * b.extent().product() / b.extent()[axis];
            let total: f64 = (0..coarse.num_tets()).map(|p| table.coarse_covered_volume(p)).sum();
            assert_close(total, covered, covered, 1e-12, "covered volume");
        }
    }

    #[test]
    fn partition_of_unity_rotated_coarse_grid() {
        let b = bbox([0.0, 0.0, 0.0], [1.0, 1.0, 2.0]);
        let fine = grid(&b, [4, 4, 8]);
        let mut rng = Rng::new(9);
        let centre = (b.min + b.max) / 2.0;
        for _ in 0..3 {
            let rot = rng.rotation();
            // Coarse grid over the box enlarged 1.3 times, rotated about the centre.
            let big = bbox([-0.15, -0.15, -0.3], [1.15, 1.15, 2.3]);
            let mut coarse = grid(&big, [3, 3, 4]);
            for x in &mut coarse.vertices {
                *x = centre + rot * (*x - centre);
            }
            let table = overlap_volumes(&fine, &coarse);
            // A fine tet well inside the rotated coarse box is fully covered.
            let inside_coarse = |x: &Vector3<f64>| big.contains(&(centre + rot.transpose() * (x - centre)), -1e-9);
            let fine_want: Vec<f64> = (0..fine.num_tets())
                .map(|q| {
                    let pts = fine.tet_points(q);
                    if pts.iter().all(inside_coarse) {
                        fine.tet_volume(q)
                    } else {
                        f64::NAN
                    }
                })
                .collect();
            assert!(fine_want.iter().filter(|v| v.is_finite()).count() > fine.num_tets() / 4);
            // A coarse tet inside the fine box is fully covered.
            let coarse_want: Vec<f64> = (0..coarse.num_tets())
                .map(|p| {
                    let pts = coarse.tet_points(p);
                    if pts.iter().all(|x| b.contains(x, -1e-9)) {
                        coarse.tet_volume(p)
                    } else {
                        f64::NAN
                    }
                })
                .collect();
            let scale_c = coarse.volumes().iter().fold(0.0, |a: f64, &b| a.max(b));
            for (p, &want) in coarse_want.iter().enumerate() {
                let got = table.coarse_covered_volume(p);
                if want.is_finite() {
                    assert_close(got, want, scale_c, 1e-10, "coarse inside");
                }
                assert!(got <= coarse.tet_volume(p) * (1.0 + 1e-12));
            }
            check_partition(&fine, &coarse, &table, &[], &fine_want);
            check_unclamped(&fine, &coarse);
        }
    }

    #[test]
    fn same_mesh_gives_diagonal_table() {
        let cells = [3, 4, 5];
        let m = grid(&bbox([0.0; 3], [0.3, 0.4, 0.5]), cells);
        let jittered = jitter_grid(&m, cells, 0.2, &mut Rng::new(5));
        for mesh in [m, jittered] {
            let table = overlap_volumes(&mesh, &mesh);
            let vols = mesh.volumes();
            for p in 0..mesh.num_tets() {
                for &(q, v) in table.entries_of_coarse(p) {
                    if q == p {
                        assert_close(v, vols[p], vols[p], 1e-12, "diagonal");
                    } else {
                        assert!(v < 1e-15 * vols[p], "off-diagonal ({p}, {q}) = {v:e}");
                    }
                }
                assert!(table.entries_of_coarse(p).iter().any(|e| e.0 == p));
            }
        }
    }

    #[test]
    fn partition_of_unity_jittered_fine_mesh() {
        let b = bbox([0.0, 0.0, 0.0], [1.0, 1.0, 2.0]);
        let mut rng = Rng::new(13);
        for (fine_cells, coarse_cells) in [([4, 4, 8], [2, 2, 3]), ([6, 5, 7], [3, 2, 3]), ([5, 5, 10], [5, 5, 10])] {
            let fine = jitter_grid(&grid(&b, fine_cells), fine_cells, 0.2, &mut rng);
            let coarse = grid(&b, coarse_cells);
            let table = overlap_volumes(&fine, &coarse);
            check_partition(&fine, &coarse, &table, &coarse.volumes(), &fine.volumes());
            // And the other way round: jittered coarse against a plain fine grid.
            let table = overlap_volumes(&coarse, &fine);
            check_partition(&coarse, &fine, &table, &fine.volumes(), &coarse.volumes());
            check_unclamped(&fine, &coarse);
        }
    }

    #[test]
    fn partition_of_unity_nearly_coincident_meshes() {
        // The coarse mesh is the fine one with interior vertices moved by
        // tiny amounts around the snapping tolerance: nearly coplanar faces
        // everywhere, slivers of every thickness.
        let b = bbox([0.0, 0.0, 0.0], [1.0, 1.0, 2.0]);
        let cells = [3, 3, 5];
        let mut rng = Rng::new(17);
        let fine = jitter_grid(&grid(&b, cells), cells, 0.2, &mut rng);
        for delta in [1e-16, 1e-14, 1e-13, 1e-12, 1e-11, 1e-9, 1e-6] {
            let coarse = jitter_grid(&fine, cells, delta, &mut rng);
            let table = overlap_volumes(&fine, &coarse);
            check_partition(&fine, &coarse, &table, &coarse.volumes(), &fine.volumes());
            // Rigidly rotated copies of both: coordinates now carry rounding.
            let rot = rng.rotation();
            let spin = |m: &TetMesh| TetMesh::new(m.vertices.iter().map(|x| rot * x).collect(), m.tets.clone());
            let (f, c) = (spin(&fine), spin(&coarse));
            let table = overlap_volumes(&f, &c);
            check_partition(&f, &c, &table, &c.volumes(), &f.volumes());
            check_unclamped(&f, &c);
        }
    }

    #[test]
    fn degenerate_tets_overlap_nothing() {
        let flat = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]].map(Vector3::from);
        assert_eq!(tet_intersection_volume(&flat, &kuhn(0.0)), 0.0);
        assert_eq!(tet_intersection_volume(&kuhn(0.0), &flat), 0.0);
    }

    #[test]
    fn benchmark_sizes_timing() {
        let b = bbox([0.0; 3], [0.08, 0.08, 0.34]);
        let fine = grid(&b, [8, 8, 34]);
        let coarse = grid(&b, [3, 3, 13]);
        assert_eq!((fine.num_tets(), coarse.num_tets()), (13056, 702));
        let _ = overlap_volumes(&fine, &coarse); // warm up the thread pool
        let start = std::time::Instant::now();
        let table = overlap_volumes(&fine, &coarse);
        let elapsed = start.elapsed();
        eprintln!(
            "overlap_volumes 13056 x 702: {:.1} ms, {} pairs, {} threads",
            elapsed.as_secs_f64() * 1e3,
            table.nnz(),
            rayon::current_num_threads()
        );
        check_partition(&fine, &coarse, &table, &coarse.volumes(), &fine.volumes());
    }
}
