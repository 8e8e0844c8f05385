//! Point location in a tet mesh: the containing tet, or else the nearest one.
//!
//! Points inside the mesh get the tet that contains them. Points on shared
//! faces, edges or vertices belong to several tets; any of them interpolates a
//! continuous piecewise-linear field to the same value, so we just pick the
//! one whose smallest barycentric coordinate is largest (the "most inside"),
//! accepting coordinates down to `-BARY_TOL` so rounding never rejects them.
//!
//! Points outside the mesh (coarse vertices just outside a curved or jittered
//! fine boundary, quadrature points of a slightly larger coarse mesh) get the
//! nearest tet in Euclidean distance, found exactly by searching rings of grid
//! cells outwards until no unvisited tet can be closer. Their barycentric
//! coordinates are those of the point itself, some negative: evaluating them
//! extrapolates that tet's linear field.

use nalgebra::Vector3;

use super::TetIndex;
use crate::mesh::TetMesh;

/// Barycentric coordinates down to `-BARY_TOL` count as inside (they are
/// dimensionless, so this is relative to the tet size).
pub const BARY_TOL: f64 = 1e-12;

/// Where a point lies relative to a mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Location {
    /// In tet `tet` (all barycentric coordinates >= `-BARY_TOL`).
    Inside { tet: usize, bary: [f64; 4] },
    /// Outside the mesh; `tet` is a nearest tet, at Euclidean `distance`, and
    /// `bary` the point's (partly negative) barycentric coordinates in it.
    Outside { tet: usize, bary: [f64; 4], distance: f64 },
}

impl Location {
    pub fn tet(&self) -> usize {
        match *self {
            Location::Inside { tet, .. } | Location::Outside { tet, .. } => tet,
        }
    }

    pub fn bary(&self) -> [f64; 4] {
        match *self {
            Location::Inside { bary, .. } | Location::Outside { bary, .. } => bary,
        }
    }

    pub fn is_inside(&self) -> bool {
        matches!(self, Location::Inside { .. })
    }

    /// Distance to the mesh (0 inside).
    pub fn distance(&self) -> f64 {
        match *self {
            Location::Inside { .. } => 0.0,
            Location::Outside { distance, .. } => distance,
        }
    }
}

/// Barycentric coordinates of `x` in the tet `p` (any orientation), `None`
/// for a degenerate tet. Each coordinate is computed from its own face,
/// λ_i = n_i·(x - p_j) / n_i·(p_i - p_j) with n_i the normal of the face
/// opposite i and p_j on it, so the error grows only linearly with the
/// distance of `x` from the tet: extrapolation far outside stays accurate.
pub fn barycentric(p: &[Vector3<f64>; 4], x: &Vector3<f64>) -> Option<[f64; 4]> {
    let mut bary = [0.0; 4];
    for i in 0..4 {
        let (j, k, l) = ((i + 1) % 4, (i + 2) % 4, (i + 3) % 4);
        let n = (p[k] - p[j]).cross(&(p[l] - p[j]));
        let denom = n.dot(&(p[i] - p[j]));
        if denom == 0.0 || !denom.is_finite() {
            return None;
        }
        bary[i] = n.dot(&(x - p[j])) / denom;
    }
    Some(bary)
}

/// Exact Euclidean distance from `x` to the (closed, solid) tet `p`: 0 inside,
/// otherwise the smallest point-triangle distance to its four faces.
pub fn point_tet_distance(p: &[Vector3<f64>; 4], x: &Vector3<f64>) -> f64 {
    if let Some(b) = barycentric(p, x)
        && b.iter().all(|&l| l >= 0.0)
    {
        return 0.0;
    }
    [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]
        .iter()
        .map(|f| (x - closest_point_on_triangle(x, &p[f[0]], &p[f[1]], &p[f[2]])).norm())
        .fold(f64::INFINITY, f64::min)
}

/// Closest point of triangle abc to x (Ericson, Real-Time Collision
/// Detection, 5.1.5): classify x against the Voronoi regions of the
/// vertices, edges and face.
fn closest_point_on_triangle(x: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> Vector3<f64> {
    let (ab, ac, ax) = (b - a, c - a, x - a);
    let (d1, d2) = (ab.dot(&ax), ac.dot(&ax));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bx = x - b;
    let (d3, d4) = (ab.dot(&bx), ac.dot(&bx));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cx = x - c;
    let (d5, d6) = (ab.dot(&cx), ac.dot(&cx));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

fn min4(b: &[f64; 4]) -> f64 {
    b[0].min(b[1]).min(b[2]).min(b[3])
}

/// Locates `x` in `mesh` (which `index` must have been built from).
///
/// Panics if the mesh has no non-degenerate tet.
pub fn locate(mesh: &TetMesh, index: &TetIndex, x: &Vector3<f64>) -> Location {
    let mut best: Option<(usize, [f64; 4], f64)> = None;
    for t in index.candidates_point(x) {
        if let Some(b) = barycentric(&mesh.tet_points(t), x) {
            let m = min4(&b);
            if m >= -BARY_TOL && best.is_none_or(|(_, _, bm)| m > bm) {
                best = Some((t, b, m));
            }
        }
    }
    match best {
        Some((tet, bary, _)) => Location::Inside { tet, bary },
        None => nearest(mesh, index, x),
    }
}

/// The nearest tet to `x` by exact distance. Rings of cells (Chebyshev
/// distance r from x's cell) are searched outwards; the search stops once
/// the best distance found is <= the distance from x to every cell not yet
/// visited, so the result is exact. Among tets equally near (within
/// `BARY_TOL` times the length scale, e.g. all tets around a vertex closest
/// to x) the one with the largest smallest barycentric coordinate wins.
fn nearest(mesh: &TetMesh, index: &TetIndex, x: &Vector3<f64>) -> Location {
    let tie = BARY_TOL * index.length_scale();
    let base = index.cell_of(x);
    let dims = index.dims();
    let mut best_d = f64::INFINITY;
    // Tets within `tie` of the best distance so far: (tet, distance, bary).
    let mut near: Vec<(usize, f64, [f64; 4])> = Vec::new();
    let mut visit = |c: [usize; 3], best_d: &mut f64| {
        if index.cell_distance(c, x) > *best_d + tie {
            return;
        }
        for &t in index.cell_tets(c) {
            let b = index.tet_box(t);
            if super::spatial::box_distance(&b.min, &b.max, x) > *best_d + tie {
                continue;
            }
            let p = mesh.tet_points(t);
            let Some(bary) = barycentric(&p, x) else { continue };
            let d = point_tet_distance(&p, x);
            if d <= *best_d + tie && !near.iter().any(|e| e.0 == t) {
                *best_d = best_d.min(d);
                near.push((t, d, bary));
                let cut = *best_d + tie;
                near.retain(|e| e.1 <= cut);
            }
        }
    };
    for r in 0usize.. {
        let lo = [0, 1, 2].map(|a| base[a].saturating_sub(r));
        let hi = [0, 1, 2].map(|a| (base[a] + r).min(dims[a] - 1));
        let on_shell = |a: usize, c: usize| c + r == base[a] || c == base[a] + r;
        for i in lo[0]..=hi[0] {
            for j in lo[1]..=hi[1] {
                if on_shell(0, i) || on_shell(1, j) {
                    for k in lo[2]..=hi[2] {
                        visit([i, j, k], &mut best_d);
                    }
                } else {
                    if base[2] >= r {
                        visit([i, j, base[2] - r], &mut best_d);
                    }
                    if r > 0 && base[2] + r < dims[2] {
                        visit([i, j, base[2] + r], &mut best_d);
                    }
                }
            }
        }
        match index.outside_lower_bound(lo, hi, x) {
            Some(bound) if best_d > bound => continue,
            _ => break,
        }
    }
    let (tet, distance, bary) = near
        .into_iter()
        .filter(|e| e.1 <= best_d + tie)
        .max_by(|a, b| min4(&a.2).total_cmp(&min4(&b.2)).then(b.0.cmp(&a.0)))
        .expect("locate: the mesh has no non-degenerate tet");
    Location::Outside { tet, bary, distance }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{BoundingBox, grid};
    use crate::transfer::test_util::{Rng, bbox, jitter_grid};

    fn check_inside(mesh: &TetMesh, loc: Location, x: &Vector3<f64>) {
        let Location::Inside { tet, bary } = loc else {
            panic!("{x:?} should be inside, got {loc:?}");
        };
        let sum: f64 = bary.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12, "bary sum {sum}");
        assert!(min4(&bary) >= -BARY_TOL);
        let p = mesh.tet_points(tet);
        let y: Vector3<f64> = (0..4).map(|a| p[a] * bary[a]).sum();
        assert!(
            (y - x).norm() <= 1e-12 * mesh.length_scale(),
            "{x:?} reproduced as {y:?}"
        );
    }

    #[test]
    fn vertices_edges_faces_and_interior_points_are_inside() {
        let cells = [4, 3, 5];
        let plain = grid(&bbox([0.0, 0.0, 0.0], [1.0, 0.75, 1.25]), cells);
        let jittered = jitter_grid(&plain, cells, 0.2, &mut Rng::new(3));
        for mesh in [plain, jittered] {
            let index = TetIndex::new(&mesh);
            let mut points = mesh.vertices.clone();
            for t in 0..mesh.num_tets() {
                let p = mesh.tet_points(t);
                for a in 0..4 {
                    for b in a + 1..4 {
                        points.push((p[a] + p[b]) / 2.0); // edge midpoints
                        for c in b + 1..4 {
                            points.push((p[a] + p[b] + p[c]) / 3.0); // face centroids
                        }
                    }
                }
                points.push(mesh.tet_centroid(t));
            }
            let mut rng = Rng::new(4);
            for _ in 0..3000 {
                // random points inside random tets
                let t = (rng.next_u64() % mesh.num_tets() as u64) as usize;
                let w: [f64; 4] = std::array::from_fn(|_| rng.uniform() + 1e-3);
                let s: f64 = w.iter().sum();
                let p = mesh.tet_points(t);
                points.push((0..4).map(|a| p[a] * (w[a] / s)).sum());
            }
            for x in &points {
                check_inside(&mesh, locate(&mesh, &index, x), x);
            }
        }
    }

    #[test]
    fn distance_to_unit_tet_matches_geometry() {
        let p = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
        ];
        let d = |x: [f64; 3]| point_tet_distance(&p, &Vector3::from(x));
        assert_eq!(d([0.1, 0.1, 0.1]), 0.0);
        assert!((d([0.2, 0.2, -0.5]) - 0.5).abs() < 1e-15); // below the base face
        assert!((d([1.0, 1.0, 1.0]) - (2.0 / 3.0f64.sqrt())).abs() < 1e-15); // beyond the slanted face
        assert!((d([-1.0, -1.0, 0.5]) - 2.0f64.sqrt()).abs() < 1e-15); // nearest the z edge
        assert!((d([2.0, -1.0, -1.0]) - 3.0f64.sqrt()).abs() < 1e-15); // nearest vertex 1
        assert!((d([0.5, 0.5, -1.0]) - 1.0).abs() < 1e-15); // nearest edge 1-2 from below
    }

    /// A grid with a notch cut out (non-convex domain), so that points in the
    /// notch are outside and their nearest tet is not the one the point's own
    /// grid cell suggests.
    fn notched() -> TetMesh {
        let cells = [6, 6, 6];
        let m = grid(&bbox([0.0; 3], [1.0; 3]), cells);
        let m = jitter_grid(&m, cells, 0.15, &mut Rng::new(11));
        let tets = (0..m.num_tets())
            .filter(|&t| {
                let c = m.tet_centroid(t);
                !(c.x > 0.3 && c.x < 0.7 && c.y > 0.5)
            })
            .map(|t| m.tets[t])
            .collect();
        TetMesh::new(m.vertices, tets)
    }

    #[test]
    fn outside_points_get_the_truly_nearest_tet() {
        for mesh in [grid(&bbox([0.0; 3], [1.0, 0.5, 2.0]), [3, 2, 8]), notched()] {
            let index = TetIndex::new(&mesh);
            let b = mesh.bounding_box();
            let big = BoundingBox {
                min: b.min - 0.5 * b.extent(),
                max: b.max + 0.5 * b.extent(),
            };
            let mut rng = Rng::new(5);
            let mut outside = 0;
            for _ in 0..3000 {
                let x = rng.in_box(&big);
                let loc = locate(&mesh, &index, &x);
                let brute = (0..mesh.num_tets())
                    .map(|t| point_tet_distance(&mesh.tet_points(t), &x))
                    .fold(f64::INFINITY, f64::min);
                let p = mesh.tet_points(loc.tet());
                let bary = loc.bary();
                let y: Vector3<f64> = (0..4).map(|a| p[a] * bary[a]).sum();
                assert!((y - x).norm() <= 1e-12 * b.diagonal(), "bary do not reproduce {x:?}");
                match loc {
                    Location::Inside { .. } => assert!(brute <= 1e-12 * b.diagonal()),
                    Location::Outside { distance, tet, .. } => {
                        outside += 1;
                        assert!(brute > 0.0, "{x:?} is in the mesh");
                        assert!(
                            (distance - brute).abs() <= 1e-12 * b.diagonal(),
                            "{distance} vs {brute}"
                        );
                        let own = point_tet_distance(&mesh.tet_points(tet), &x);
                        assert!((own - distance).abs() <= 1e-12 * b.diagonal());
                    }
                }
            }
            assert!(outside > 1000);
        }
    }

    #[test]
    fn points_just_outside_boundary_faces() {
        // A hair outside a boundary face: Outside, tiny distance, the face's tet.
        let mesh = grid(&bbox([0.0; 3], [1.0; 3]), [2, 2, 2]);
        let index = TetIndex::new(&mesh);
        let x = Vector3::new(0.3, 0.6, 1.0 + 1e-6);
        let loc = locate(&mesh, &index, &x);
        assert!(!loc.is_inside());
        assert!((loc.distance() - 1e-6).abs() < 1e-15);
        // On the face (up to rounding): Inside.
        assert!(locate(&mesh, &index, &Vector3::new(0.3, 0.6, 1.0)).is_inside());
        assert!(locate(&mesh, &index, &Vector3::new(1.0, 1.0, 1.0)).is_inside());
    }
}
