//! Transfer between a fine tetrahedral mesh and coarse elements.
//!
//! Two operations are needed by the homogenization pipeline:
//!
//! * moving a fine displacement field to arbitrary points (the coarse mesh's
//!   vertices or quadrature points): [`TransferMap`], built on point location
//!   ([`locate`]) which is built on a uniform-grid index ([`TetIndex`]);
//! * volume-weighted averaging of fine quantities over coarse tets: the exact
//!   fine/coarse intersection volumes of [`overlap_volumes`], computed by
//!   convex clipping ([`tet_intersection_volume`]).
//!
//! All tolerances are relative to the size of the tets involved, so results do
//! not depend on the unit of length.

mod interpolate;
mod locate;
mod overlap;
mod pieces;
mod spatial;
mod virtual_nodes;

pub use interpolate::TransferMap;
pub use locate::{BARY_TOL, Location, barycentric, locate, point_tet_distance};
pub use overlap::{
    OVERLAP_EPS_REL, OverlapTable, overlap_volumes, overlap_volumes_cancellable, overlap_volumes_with_index,
    tet_intersection_volume,
};
pub use pieces::{MIN_PIECE_SHARE, MaterialPieces, WARN_DETACHED_SHARE, material_pieces, material_pieces_per_element};
pub use spatial::TetIndex;
pub use virtual_nodes::{
    SplitMesh, VirtualNodeReport, coarse_at_points, coarse_vertex_transfer, merge_copies, split_by_material,
};

/// Helpers shared by the test modules: a seeded RNG (no `rand` crate) and mesh
/// generators.
#[cfg(test)]
pub(crate) mod test_util {
    use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

    use crate::mesh::{BoundingBox, TetMesh};

    pub use crate::rng::Rng;

    /// Test geometry from the crate's one RNG.
    impl Rng {
        pub fn vector(&mut self, lo: f64, hi: f64) -> Vector3<f64> {
            Vector3::new(self.range(lo, hi), self.range(lo, hi), self.range(lo, hi))
        }

        /// A point uniformly distributed in `b`.
        pub fn in_box(&mut self, b: &BoundingBox) -> Vector3<f64> {
            let e = b.extent();
            b.min + Vector3::new(self.uniform() * e.x, self.uniform() * e.y, self.uniform() * e.z)
        }

        /// A uniformly random rotation (normalised Gaussian-free quaternion by
        /// rejection sampling in the unit 4-ball).
        pub fn rotation(&mut self) -> Matrix3<f64> {
            loop {
                let q = Quaternion::new(
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                    self.range(-1.0, 1.0),
                );
                let n = q.norm();
                if n > 0.1 && n <= 1.0 {
                    return *UnitQuaternion::from_quaternion(q).to_rotation_matrix().matrix();
                }
            }
        }
    }

    pub fn bbox(min: [f64; 3], max: [f64; 3]) -> BoundingBox {
        BoundingBox {
            min: Vector3::from(min),
            max: Vector3::from(max),
        }
    }

    /// Moves every vertex of a `grid(bbox, cells)` mesh by up to `amount`
    /// cells along each axis in which it is not on the box boundary, so the
    /// domain stays exactly the box (boundary vertices slide within their
    /// face). Panics if a tet loses positive volume.
    pub fn jitter_grid(mesh: &TetMesh, cells: [usize; 3], amount: f64, rng: &mut Rng) -> TetMesh {
        let b = mesh.bounding_box();
        let h = b
            .extent()
            .component_div(&Vector3::new(cells[0] as f64, cells[1] as f64, cells[2] as f64));
        let mut m = mesh.clone();
        for (v, x) in m.vertices.iter_mut().enumerate() {
            let i = v % (cells[0] + 1);
            let j = (v / (cells[0] + 1)) % (cells[1] + 1);
            let k = v / ((cells[0] + 1) * (cells[1] + 1));
            for (a, c) in [i, j, k].into_iter().enumerate() {
                if c > 0 && c < cells[a] {
                    x[a] += rng.range(-amount, amount) * h[a];
                }
            }
        }
        assert!(m.volumes().iter().all(|&v| v > 0.0), "jitter inverted a tet");
        m
    }

    /// |a - b| <= tol * max(|scale|, tiny), with a message.
    pub fn assert_close(a: f64, b: f64, scale: f64, tol: f64, what: &str) {
        let err = (a - b).abs();
        assert!(
            err <= tol * scale.abs().max(f64::MIN_POSITIVE),
            "{what}: {a:e} vs {b:e} (rel error {:e})",
            err / scale.abs()
        );
    }
}
