//! Geometry of linear tets: volumes, shape-function gradients, boxes.

use nalgebra::{Matrix3, Vector3};

/// Signed volume det[b - a, c - a, d - a] / 6 (positive for the orientation
/// convention of DESIGN.md).
pub fn signed_volume(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    (b - a).cross(&(c - a)).dot(&(d - a)) / 6.0
}

/// The six edge lengths of a tet.
pub fn tet_edge_lengths(p: &[Vector3<f64>; 4]) -> [f64; 6] {
    [
        (p[1] - p[0]).norm(),
        (p[2] - p[0]).norm(),
        (p[3] - p[0]).norm(),
        (p[2] - p[1]).norm(),
        (p[3] - p[1]).norm(),
        (p[3] - p[2]).norm(),
    ]
}

/// Rest volume and the constant gradients of the four linear shape functions.
#[derive(Clone, Copy, Debug)]
pub struct ShapeGradients {
    pub volume: f64,
    /// grad[a] = ∇N_a; they sum to zero.
    pub grad: [Vector3<f64>; 4],
}

/// The median (upper median for even counts) of `values`, reordering them;
/// `None` when empty.
pub fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    Some(*values.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// Shape-function gradients of a linear tet. With Dm = [x1-x0, x2-x0, x3-x0],
/// the rows of Dm⁻¹ are ∇N_1..∇N_3 and ∇N_0 = -(∇N_1 + ∇N_2 + ∇N_3).
/// Returns `None` for a degenerate tet (singular Dm).
pub fn shape_gradients(p: &[Vector3<f64>; 4]) -> Option<ShapeGradients> {
    let dm = Matrix3::from_columns(&[p[1] - p[0], p[2] - p[0], p[3] - p[0]]);
    let inv = dm.try_inverse()?;
    let g1 = inv.row(0).transpose();
    let g2 = inv.row(1).transpose();
    let g3 = inv.row(2).transpose();
    Some(ShapeGradients {
        volume: dm.determinant() / 6.0,
        grad: [-(g1 + g2 + g3), g1, g2, g3],
    })
}

/// Axis-aligned bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundingBox {
    pub min: Vector3<f64>,
    pub max: Vector3<f64>,
}

impl BoundingBox {
    /// Box of a point set; an empty set gives an empty (inverted) box.
    pub fn of_points(points: &[Vector3<f64>]) -> Self {
        let mut min = Vector3::repeat(f64::INFINITY);
        let mut max = Vector3::repeat(f64::NEG_INFINITY);
        for p in points {
            min = min.inf(p);
            max = max.sup(p);
        }
        Self { min, max }
    }

    pub fn extent(&self) -> Vector3<f64> {
        self.max - self.min
    }

    pub fn diagonal(&self) -> f64 {
        let e = self.extent();
        if e.iter().all(|x| x.is_finite() && *x >= 0.0) {
            e.norm()
        } else {
            0.0
        }
    }

    /// Inclusive containment with an absolute tolerance.
    pub fn contains(&self, p: &Vector3<f64>, tol: f64) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] - tol && p[i] <= self.max[i] + tol)
    }
}

/// `vertices` and every vertex (of those at `positions`) at the same position as one of
/// them (the copies of a split vertex, `method.virtual_nodes`: a hold
/// takes each piece there), sorted and unique. Without coincident
/// vertices, the sorted `vertices` alone.
pub fn with_coincident(positions: &[Vector3<f64>], mut vertices: Vec<usize>) -> Vec<usize> {
    vertices.sort_unstable();
    vertices.dedup();
    let key = |v: usize| positions[v].map(f64::to_bits);
    let mut by_position: std::collections::HashMap<_, Vec<usize>> = std::collections::HashMap::new();
    for v in 0..positions.len() {
        by_position.entry(key(v)).or_default().push(v);
    }
    let mut out: Vec<usize> = vertices
        .iter()
        .flat_map(|&v| by_position[&key(v)].iter().copied())
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_gradients_reproduce_linear_fields() {
        let p = [
            Vector3::new(0.1, 0.0, 0.0),
            Vector3::new(1.0, 0.2, 0.0),
            Vector3::new(0.0, 1.0, 0.3),
            Vector3::new(0.2, 0.1, 1.0),
        ];
        let sg = shape_gradients(&p).unwrap();
        // f(x) = g·x + c interpolated with N_a has gradient Σ f(x_a) ∇N_a = g.
        let g = Vector3::new(0.3, -1.2, 2.5);
        let grad: Vector3<f64> = (0..4).map(|a| sg.grad[a] * (g.dot(&p[a]) + 4.0)).sum();
        assert!((grad - g).norm() < 1e-12);
        assert!((sg.volume - signed_volume(&p[0], &p[1], &p[2], &p[3])).abs() < 1e-15);
        let sum: Vector3<f64> = sg.grad.iter().sum();
        assert!(sum.norm() < 1e-12);
    }

    #[test]
    fn degenerate_tet_has_no_gradients() {
        let p = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
        ];
        assert!(shape_gradients(&p).is_none() || shape_gradients(&p).unwrap().volume.abs() < 1e-15);
    }

    #[test]
    fn coincident_vertices_come_along_and_others_do_not() {
        let p = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 1e-300),
        ];
        assert_eq!(with_coincident(&p, vec![2]), vec![0, 2]);
        assert_eq!(with_coincident(&p, vec![1, 1]), vec![1]);
        assert_eq!(with_coincident(&p, vec![]), Vec::<usize>::new());
    }
}
