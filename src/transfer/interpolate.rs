//! Interpolation of a fine displacement field at arbitrary target points.
//!
//! The fine field is piecewise linear, so its value at a point is the
//! barycentric combination of the four vertex values of the tet containing the
//! point. The map (tet and weights per point) depends only on the geometry and
//! is built once; applying it to a DOF vector is then a cheap gather. Points
//! outside the fine mesh use the nearest fine tet's linear field extended
//! beyond the tet (weights may be negative or exceed 1), which keeps affine
//! fields exact everywhere: a homogeneous deformation of the fine mesh moves
//! every target point by the same affine map.

use nalgebra::Vector3;
use rayon::prelude::*;

use super::{Location, TetIndex, locate};
use crate::mesh::TetMesh;

/// Precomputed interpolation from fine vertices to target points.
#[derive(Clone, Debug)]
pub struct TransferMap {
    num_fine_vertices: usize,
    /// Fine tet used by each point.
    tets: Vec<usize>,
    /// The four fine vertices of that tet.
    vertices: Vec<[usize; 4]>,
    /// Barycentric weights of the point (extrapolated when outside).
    weights: Vec<[f64; 4]>,
    /// Distance to the fine mesh: 0 inside, > 0 outside.
    distance: Vec<f64>,
    outside: Vec<bool>,
}

impl TransferMap {
    /// Locates every point in `fine` (in parallel). Panics if `points` is
    /// non-empty and the fine mesh has no non-degenerate tet.
    pub fn new(fine: &TetMesh, points: &[Vector3<f64>]) -> Self {
        Self::with_index(fine, &TetIndex::new(fine), points)
    }

    /// As [`TransferMap::new`], reusing an index built from `fine`.
    pub fn with_index(fine: &TetMesh, index: &TetIndex, points: &[Vector3<f64>]) -> Self {
        let locs: Vec<Location> = points.par_iter().map(|x| locate(fine, index, x)).collect();
        Self::from_locations(fine, &locs)
    }

    /// The map of points already located in `fine` (one [`Location`] per
    /// point): the virtual nodes choose among coincident copies of a tet.
    pub fn from_locations(fine: &TetMesh, locs: &[Location]) -> Self {
        Self {
            num_fine_vertices: fine.num_vertices(),
            tets: locs.iter().map(Location::tet).collect(),
            vertices: locs.iter().map(|l| fine.tets[l.tet()]).collect(),
            weights: locs.iter().map(Location::bary).collect(),
            distance: locs.iter().map(Location::distance).collect(),
            outside: locs.iter().map(|l| !l.is_inside()).collect(),
        }
    }

    pub fn num_points(&self) -> usize {
        self.tets.len()
    }

    /// Maps a fine DOF vector (3 per fine vertex, index 3*v + axis) to the
    /// target DOFs (3 per point, index 3*i + axis). Panics on a wrong length.
    pub fn apply(&self, u_fine: &[f64]) -> Vec<f64> {
        assert_eq!(
            u_fine.len(),
            3 * self.num_fine_vertices,
            "TransferMap::apply: expected 3 DOFs per fine vertex"
        );
        let mut out = vec![0.0; 3 * self.num_points()];
        out.par_chunks_mut(3).enumerate().for_each(|(i, u)| {
            for (a, &v) in self.vertices[i].iter().enumerate() {
                let w = self.weights[i][a];
                for axis in 0..3 {
                    u[axis] += w * u_fine[3 * v + axis];
                }
            }
        });
        out
    }

    /// The transpose of [`TransferMap::apply`]: point DOF values (3 per
    /// point) scattered back to the mesh's vertices with the same weights,
    /// so that `dot(apply(u), y) == dot(u, apply_transposed(y))`.
    pub fn apply_transposed(&self, y_points: &[f64]) -> Vec<f64> {
        assert_eq!(
            y_points.len(),
            3 * self.num_points(),
            "TransferMap::apply_transposed: expected 3 DOFs per point"
        );
        let mut out = vec![0.0; 3 * self.num_fine_vertices];
        for (i, y) in y_points.chunks(3).enumerate() {
            for (a, &v) in self.vertices[i].iter().enumerate() {
                let w = self.weights[i][a];
                for axis in 0..3 {
                    out[3 * v + axis] += w * y[axis];
                }
            }
        }
        out
    }

    /// Number of points outside the fine mesh (extrapolated).
    pub fn outside_count(&self) -> usize {
        self.outside.iter().filter(|&&o| o).count()
    }

    pub fn is_outside(&self, i: usize) -> bool {
        self.outside[i]
    }

    /// Distance from point `i` to the fine mesh (0 inside).
    pub fn outside_distance(&self, i: usize) -> f64 {
        self.distance[i]
    }

    /// The fine tet used for point `i`.
    pub fn tet(&self, i: usize) -> usize {
        self.tets[i]
    }

    /// The weights of that tet's four vertices (in `fine.tets[tet]` order).
    pub fn weights(&self, i: usize) -> [f64; 4] {
        self.weights[i]
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Matrix3;

    use super::*;
    use crate::mesh::{BoundingBox, grid};
    use crate::transfer::test_util::{Rng, bbox, jitter_grid};

    #[test]
    fn affine_fields_are_reproduced_inside_and_outside() {
        let cells = [5, 4, 6];
        let b = bbox([0.1, -0.2, 0.0], [0.6, 0.2, 0.9]);
        let plain = grid(&b, cells);
        let mut rng = Rng::new(21);
        let jittered = jitter_grid(&plain, cells, 0.2, &mut rng);
        let big = BoundingBox {
            min: b.min - 0.5 * b.extent(),
            max: b.max + 0.5 * b.extent(),
        };
        for fine in [plain, jittered] {
            let mut points: Vec<Vector3<f64>> = (0..3000).map(|_| rng.in_box(&big)).collect();
            points.extend(fine.vertices.iter().copied());
            let map = TransferMap::new(&fine, &points);
            assert_eq!(map.num_points(), points.len());
            let expected_outside = points.iter().filter(|x| !b.contains(x, 1e-14)).count();
            assert_eq!(map.outside_count(), expected_outside);
            for trial in 0..5 {
                let a = Matrix3::from_fn(|_, _| rng.range(-2.0, 2.0));
                let c = rng.vector(-1.0, 1.0) * (trial as f64);
                let field = |x: &Vector3<f64>| a * x + c;
                let u: Vec<f64> = fine.vertices.iter().flat_map(|x| field(x).data.0[0]).collect();
                let out = map.apply(&u);
                let scale = a.norm() * big.max.abs().max() + c.norm();
                for (i, x) in points.iter().enumerate() {
                    let want = field(x);
                    let got = Vector3::new(out[3 * i], out[3 * i + 1], out[3 * i + 2]);
                    assert!(
                        (got - want).norm() <= 1e-12 * scale,
                        "point {i} (outside: {}): {got:?} vs {want:?}",
                        map.is_outside(i)
                    );
                    assert_eq!(map.is_outside(i), map.outside_distance(i) > 0.0);
                }
            }
        }
    }

    #[test]
    fn the_transposed_map_is_the_adjoint_of_the_map() {
        let b = bbox([0.0, 0.0, 0.0], [0.3, 0.2, 0.5]);
        let mesh = grid(&b, [2, 2, 3]);
        let mut rng = Rng::new(5);
        let big = BoundingBox {
            min: b.min - 0.2 * b.extent(),
            max: b.max + 0.2 * b.extent(),
        };
        let points: Vec<Vector3<f64>> = (0..200).map(|_| rng.in_box(&big)).collect();
        let map = TransferMap::new(&mesh, &points);
        let u: Vec<f64> = (0..3 * mesh.num_vertices()).map(|_| rng.range(-1.0, 1.0)).collect();
        let y: Vec<f64> = (0..3 * points.len()).map(|_| rng.range(-1.0, 1.0)).collect();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, z)| x * z).sum::<f64>();
        let (left, right) = (dot(&map.apply(&u), &y), dot(&u, &map.apply_transposed(&y)));
        assert!((left - right).abs() <= 1e-12 * left.abs().max(1.0), "{left} vs {right}");
    }

    #[test]
    fn weights_are_barycentric_for_vertices() {
        let fine = grid(&bbox([0.0; 3], [1.0; 3]), [2, 2, 2]);
        let map = TransferMap::new(&fine, &fine.vertices);
        assert_eq!(map.outside_count(), 0);
        for (i, _) in fine.vertices.iter().enumerate() {
            let tet = fine.tets[map.tet(i)];
            let w = map.weights(i);
            for a in 0..4 {
                let want = if tet[a] == i { 1.0 } else { 0.0 };
                assert!((w[a] - want).abs() < 1e-12);
            }
        }
    }

    #[test]
    #[should_panic(expected = "3 DOFs per fine vertex")]
    fn wrong_length_panics() {
        let fine = grid(&bbox([0.0; 3], [1.0; 3]), [1, 1, 1]);
        TransferMap::new(&fine, &[Vector3::zeros()]).apply(&[0.0; 5]);
    }
}
