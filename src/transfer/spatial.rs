//! Uniform-grid spatial index over the bounding boxes of a mesh's tets.
//!
//! Point location and fine/coarse overlap both need "which tets can touch
//! this point / box" without scanning every tet. A uniform grid is enough for
//! the meshes of this project (graded but not extremely so): the cell size is
//! about half the median edge, enlarged if needed so that there are at most
//! [`MAX_CELLS_PER_TET`] cells per tet, which bounds memory even for a mesh
//! whose bounding box is mostly empty.
//!
//! Every tet box is enlarged by a small absolute tolerance (a
//! [`INDEX_TOL_REL`] fraction of the length scale) before it is registered, so
//! that points on a tet's boundary, and boxes that only touch, are never
//! missed by rounding.

use nalgebra::Vector3;

use crate::mesh::{BoundingBox, TetMesh};

/// Tet boxes are enlarged by this fraction of the mesh's length scale.
pub const INDEX_TOL_REL: f64 = 1e-9;
/// Upper bound on the number of grid cells per tet.
pub const MAX_CELLS_PER_TET: usize = 2;

/// A uniform grid of cells, each listing the tets whose (enlarged) bounding
/// box overlaps it, stored CSR-style.
#[derive(Clone, Debug)]
pub struct TetIndex {
    origin: Vector3<f64>,
    cell_size: Vector3<f64>,
    dims: [usize; 3],
    cell_start: Vec<usize>,
    cell_tets: Vec<usize>,
    boxes: Vec<BoundingBox>,
    bounds: BoundingBox,
    length_scale: f64,
    tol: f64,
}

impl TetIndex {
    /// Builds the index; O(number of tets) time and memory.
    pub fn new(mesh: &TetMesh) -> Self {
        let nt = mesh.num_tets();
        let mut length_scale = mesh.length_scale();
        if !(length_scale.is_finite() && length_scale > 0.0) {
            length_scale = 1.0;
        }
        let tol = INDEX_TOL_REL * length_scale;
        let boxes: Vec<BoundingBox> = (0..nt)
            .map(|t| {
                let b = BoundingBox::of_points(&mesh.tet_points(t));
                BoundingBox {
                    min: b.min.add_scalar(-tol),
                    max: b.max.add_scalar(tol),
                }
            })
            .collect();
        let mut bounds = BoundingBox {
            min: Vector3::repeat(f64::INFINITY),
            max: Vector3::repeat(f64::NEG_INFINITY),
        };
        for b in &boxes {
            bounds.min = bounds.min.inf(&b.min);
            bounds.max = bounds.max.sup(&b.max);
        }
        if nt == 0 {
            bounds = BoundingBox {
                min: Vector3::zeros(),
                max: Vector3::repeat(1.0),
            };
        }
        let extent = bounds.extent();
        let limit = (MAX_CELLS_PER_TET * nt).max(1) as f64;
        let mut h = 0.5 * length_scale;
        let dims = loop {
            let d = [0, 1, 2].map(|a| ((extent[a] / h).ceil() as usize).max(1));
            let total = d[0] as f64 * d[1] as f64 * d[2] as f64;
            if total <= limit {
                break d;
            }
            h *= (total / limit).cbrt().max(1.01);
        };
        let cell_size = Vector3::from_fn(|a, _| extent[a] / dims[a] as f64);
        let mut index = Self {
            origin: bounds.min,
            cell_size,
            dims,
            cell_start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            cell_tets: Vec::new(),
            boxes,
            bounds,
            length_scale,
            tol,
        };
        // Counting sort: count, prefix-sum, fill (tets stay ascending per cell).
        for t in 0..nt {
            let (lo, hi) = index.cell_range(&index.boxes[t]);
            index.for_each_cell(lo, hi, |c, idx| idx.cell_start[c + 1] += 1);
        }
        for c in 0..index.cell_start.len() - 1 {
            index.cell_start[c + 1] += index.cell_start[c];
        }
        let mut fill = index.cell_start.clone();
        let mut cell_tets = vec![0; *index.cell_start.last().unwrap()];
        for t in 0..nt {
            let (lo, hi) = index.cell_range(&index.boxes[t]);
            index.for_each_cell(lo, hi, |c, _| {
                cell_tets[fill[c]] = t;
                fill[c] += 1;
            });
        }
        index.cell_tets = cell_tets;
        index
    }

    /// Number of grid cells along each axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    pub fn num_cells(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    /// Number of indexed tets.
    pub fn num_tets(&self) -> usize {
        self.boxes.len()
    }

    /// The mesh length scale the index was sized with (median edge length).
    pub fn length_scale(&self) -> f64 {
        self.length_scale
    }

    /// Absolute enlargement of every tet box.
    pub fn tolerance(&self) -> f64 {
        self.tol
    }

    /// The enlarged bounding box of tet `t`.
    pub fn tet_box(&self, t: usize) -> &BoundingBox {
        &self.boxes[t]
    }

    /// Tets whose enlarged bounding box contains `p`, ascending. Only the one
    /// grid cell containing `p` is inspected.
    pub fn candidates_point<'a>(&'a self, p: &Vector3<f64>) -> impl Iterator<Item = usize> + 'a {
        let p = *p;
        let inside = self.bounds.contains(&p, 0.0);
        let list: &[usize] = if inside { self.cell_tets(self.cell_of(&p)) } else { &[] };
        list.iter().copied().filter(move |&t| self.boxes[t].contains(&p, 0.0))
    }

    /// Tets whose enlarged bounding box overlaps `query` (closed boxes),
    /// ascending, each once. Duplicates are avoided without a set: a tet is
    /// reported only from the cell holding the lower corner of the
    /// intersection of its box with the query box.
    pub fn candidates_box(&self, query: &BoundingBox) -> Vec<usize> {
        let mut out = Vec::new();
        if !(0..3).all(|a| query.min[a] <= query.max[a]) || !boxes_overlap(query, &self.bounds) {
            return out;
        }
        let (lo, hi) = self.cell_range(query);
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                for i in lo[0]..=hi[0] {
                    let c = self.linear([i, j, k]);
                    for &t in self.cell(c) {
                        let b = &self.boxes[t];
                        if boxes_overlap(b, query) && self.cell_of(&b.min.sup(&query.min)) == [i, j, k] {
                            out.push(t);
                        }
                    }
                }
            }
        }
        out.sort_unstable();
        out
    }

    /// The cell containing `p`, clamped to the grid.
    pub(crate) fn cell_of(&self, p: &Vector3<f64>) -> [usize; 3] {
        [0, 1, 2].map(|a| {
            let f = ((p[a] - self.origin[a]) / self.cell_size[a]).floor();
            if f >= 0.0 {
                (f as usize).min(self.dims[a] - 1)
            } else {
                0
            }
        })
    }

    /// Tets registered in the cell with integer coordinates `c`.
    pub(crate) fn cell_tets(&self, c: [usize; 3]) -> &[usize] {
        self.cell(self.linear(c))
    }

    /// Euclidean distance from `p` to the closed box of cell `c`.
    pub(crate) fn cell_distance(&self, c: [usize; 3], p: &Vector3<f64>) -> f64 {
        let min = self.origin + Vector3::from_fn(|a, _| c[a] as f64 * self.cell_size[a]);
        box_distance(&min, &(min + self.cell_size), p)
    }

    /// A lower bound on the distance from `p` to any tet registered only in
    /// cells outside the index box `[lo, hi]`, or `None` when that box covers
    /// the whole grid. Unvisited tets lie in one of the slabs of the grid
    /// beyond `lo` or `hi` along some axis; the bound is the distance to the
    /// nearest such slab (minus the tolerance, to absorb rounding).
    pub(crate) fn outside_lower_bound(&self, lo: [usize; 3], hi: [usize; 3], p: &Vector3<f64>) -> Option<f64> {
        let gmin = self.bounds.min;
        let gmax = self.origin + Vector3::from_fn(|a, _| self.dims[a] as f64 * self.cell_size[a]);
        let mut best: Option<f64> = None;
        for a in 0..3 {
            if lo[a] > 0 {
                let mut smax = gmax;
                smax[a] = self.origin[a] + lo[a] as f64 * self.cell_size[a];
                let d = box_distance(&gmin, &smax, p);
                best = Some(best.map_or(d, |b| b.min(d)));
            }
            if hi[a] + 1 < self.dims[a] {
                let mut smin = gmin;
                smin[a] = self.origin[a] + (hi[a] + 1) as f64 * self.cell_size[a];
                let d = box_distance(&smin, &gmax, p);
                best = Some(best.map_or(d, |b| b.min(d)));
            }
        }
        best.map(|d| (d - self.tol).max(0.0))
    }

    fn linear(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    fn cell(&self, c: usize) -> &[usize] {
        &self.cell_tets[self.cell_start[c]..self.cell_start[c + 1]]
    }

    fn cell_range(&self, b: &BoundingBox) -> ([usize; 3], [usize; 3]) {
        (self.cell_of(&b.min), self.cell_of(&b.max))
    }

    fn for_each_cell(&mut self, lo: [usize; 3], hi: [usize; 3], mut f: impl FnMut(usize, &mut Self)) {
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                for i in lo[0]..=hi[0] {
                    let c = self.linear([i, j, k]);
                    f(c, self);
                }
            }
        }
    }
}

/// Closed boxes overlap (touching counts).
pub(crate) fn boxes_overlap(a: &BoundingBox, b: &BoundingBox) -> bool {
    (0..3).all(|i| a.min[i] <= b.max[i] && b.min[i] <= a.max[i])
}

/// Euclidean distance from `p` to the box `[min, max]` (0 inside).
pub(crate) fn box_distance(min: &Vector3<f64>, max: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    Vector3::from_fn(|a, _| (min[a] - p[a]).max(p[a] - max[a]).max(0.0)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::grid;
    use crate::transfer::test_util::{Rng, bbox, jitter_grid};

    fn jittered() -> TetMesh {
        let cells = [5, 4, 7];
        let m = grid(&bbox([0.0, -1.0, 2.0], [1.0, 0.5, 3.5]), cells);
        jitter_grid(&m, cells, 0.2, &mut Rng::new(7))
    }

    #[test]
    fn point_candidates_match_brute_force() {
        let mesh = jittered();
        let index = TetIndex::new(&mesh);
        let mut rng = Rng::new(1);
        let b = mesh.bounding_box();
        let big = BoundingBox {
            min: b.min - 0.1 * b.extent(),
            max: b.max + 0.1 * b.extent(),
        };
        let mut points: Vec<Vector3<f64>> = (0..2000).map(|_| rng.in_box(&big)).collect();
        points.extend(mesh.vertices.iter().copied());
        for p in &points {
            let got: Vec<usize> = index.candidates_point(p).collect();
            let want: Vec<usize> = (0..mesh.num_tets())
                .filter(|&t| index.tet_box(t).contains(p, 0.0))
                .collect();
            assert_eq!(got, want, "point {p:?}");
        }
        // Every vertex lies in (the box of) every tet that uses it.
        for (t, tet) in mesh.tets.iter().enumerate() {
            for &v in tet {
                assert!(index.candidates_point(&mesh.vertices[v]).any(|c| c == t));
            }
        }
    }

    #[test]
    fn box_candidates_match_brute_force_without_duplicates() {
        let mesh = jittered();
        let index = TetIndex::new(&mesh);
        let mut rng = Rng::new(2);
        let b = mesh.bounding_box();
        let big = BoundingBox {
            min: b.min - 0.3 * b.extent(),
            max: b.max + 0.3 * b.extent(),
        };
        for n in 0..500 {
            let (p, q) = (rng.in_box(&big), rng.in_box(&big));
            let mut query = BoundingBox {
                min: p.inf(&q),
                max: p.sup(&q),
            };
            if n % 3 == 0 {
                // small boxes, like a coarse tet's
                query.max = query.min + 0.2 * (query.max - query.min);
            }
            let got = index.candidates_box(&query);
            let want: Vec<usize> = (0..mesh.num_tets())
                .filter(|&t| boxes_overlap(index.tet_box(t), &query))
                .collect();
            assert_eq!(got, want);
        }
        // A box exactly equal to one tet's box finds that tet.
        for t in 0..mesh.num_tets() {
            let b = BoundingBox::of_points(&mesh.tet_points(t));
            assert!(index.candidates_box(&b).contains(&t));
        }
    }

    #[test]
    fn cell_count_is_bounded_and_cells_are_small() {
        let mesh = grid(&bbox([0.0; 3], [0.08, 0.08, 0.34]), [8, 8, 34]);
        let index = TetIndex::new(&mesh);
        assert!(index.num_cells() <= MAX_CELLS_PER_TET * mesh.num_tets());
        // Cells of about the tet size: few tets per cell on average.
        let per_cell = index.cell_tets.len() as f64 / index.num_cells() as f64;
        assert!(per_cell < 40.0, "{per_cell} tets per cell");
        // A mesh with a huge empty bounding box still has bounded cells.
        let mut two = grid(&bbox([0.0; 3], [1.0; 3]), [1, 1, 1]);
        let far = grid(&bbox([1e4; 3], [1e4 + 1.0; 3]), [1, 1, 1]);
        let off = two.vertices.len();
        two.vertices.extend(far.vertices);
        two.tets.extend(far.tets.iter().map(|t| t.map(|v| v + off)));
        let index = TetIndex::new(&two);
        assert!(index.num_cells() <= MAX_CELLS_PER_TET * two.num_tets());
        assert_eq!(index.candidates_point(&Vector3::repeat(1e4 + 0.5)).count(), 6);
    }

    #[test]
    fn empty_mesh_has_no_candidates() {
        let index = TetIndex::new(&TetMesh::new(vec![], vec![]));
        assert_eq!(index.candidates_point(&Vector3::zeros()).count(), 0);
        assert!(index.candidates_box(&bbox([-1.0; 3], [1.0; 3])).is_empty());
    }
}
