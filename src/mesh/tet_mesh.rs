use nalgebra::Vector3;

use super::geometry::{BoundingBox, signed_volume};

/// A linear tetrahedral mesh: vertex positions (metres) and 0-based tets.
#[derive(Clone, Debug, PartialEq)]
pub struct TetMesh {
    pub vertices: Vec<Vector3<f64>>,
    pub tets: Vec<[usize; 4]>,
}

impl TetMesh {
    pub fn new(vertices: Vec<Vector3<f64>>, tets: Vec<[usize; 4]>) -> Self {
        Self { vertices, tets }
    }

    pub fn num_vertices(&self) -> usize {
        self.vertices.len()
    }

    pub fn num_tets(&self) -> usize {
        self.tets.len()
    }

    /// Degrees of freedom: 3 per vertex, index = 3 * vertex + axis.
    pub fn num_dofs(&self) -> usize {
        3 * self.vertices.len()
    }

    /// The four corner positions of tet `t`.
    pub fn tet_points(&self, t: usize) -> [Vector3<f64>; 4] {
        self.tets[t].map(|v| self.vertices[v])
    }

    pub fn tet_volume(&self, t: usize) -> f64 {
        let [a, b, c, d] = self.tet_points(t);
        signed_volume(&a, &b, &c, &d)
    }

    pub fn tet_centroid(&self, t: usize) -> Vector3<f64> {
        let p = self.tet_points(t);
        (p[0] + p[1] + p[2] + p[3]) / 4.0
    }

    pub fn volumes(&self) -> Vec<f64> {
        (0..self.tets.len()).map(|t| self.tet_volume(t)).collect()
    }

    pub fn total_volume(&self) -> f64 {
        self.volumes().iter().sum()
    }

    pub fn bounding_box(&self) -> BoundingBox {
        BoundingBox::of_points(&self.vertices)
    }

    /// A length that characterises the mesh: the median edge length over all
    /// tets (robust to a few slivers or huge elements), or the bounding-box
    /// diagonal when there are no tets. Used to make tolerances scale-free.
    pub fn length_scale(&self) -> f64 {
        let mut edges: Vec<f64> = (0..self.tets.len())
            .flat_map(|t| super::geometry::tet_edge_lengths(&self.tet_points(t)))
            .filter(|l| l.is_finite())
            .collect();
        super::geometry::median(&mut edges).unwrap_or_else(|| self.bounding_box().diagonal())
    }

    /// Vertices touched by at least one tet.
    pub fn referenced_vertices(&self) -> Vec<bool> {
        let mut used = vec![false; self.vertices.len()];
        for tet in &self.tets {
            for &v in tet {
                if v < used.len() {
                    used[v] = true;
                }
            }
        }
        used
    }

    /// Connected components of the tets (two tets are connected when they
    /// share a vertex). Returns the component index of every tet and the
    /// number of components.
    pub fn tet_components(&self) -> (Vec<usize>, usize) {
        let n = self.vertices.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(parent: &mut [usize], mut x: usize) -> usize {
            while parent[x] != x {
                parent[x] = parent[parent[x]];
                x = parent[x];
            }
            x
        }
        for tet in &self.tets {
            let r0 = find(&mut parent, tet[0]);
            for &v in &tet[1..] {
                let r = find(&mut parent, v);
                if r != r0 {
                    parent[r] = r0;
                }
            }
        }
        let mut label = vec![usize::MAX; n];
        let mut count = 0;
        let comps = self
            .tets
            .iter()
            .map(|tet| {
                let r = find(&mut parent, tet[0]);
                if label[r] == usize::MAX {
                    label[r] = count;
                    count += 1;
                }
                label[r]
            })
            .collect();
        (comps, count)
    }

    /// Faces that belong to exactly one tet, with their vertex triple and the
    /// outward area vector (area × unit normal).
    pub fn boundary_faces(&self) -> Vec<([usize; 3], Vector3<f64>)> {
        use std::collections::HashMap;
        const FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];
        let mut count: HashMap<[usize; 3], (usize, usize, usize)> = HashMap::new();
        for (t, tet) in self.tets.iter().enumerate() {
            for (f, local) in FACES.iter().enumerate() {
                let mut key = local.map(|i| tet[i]);
                key.sort_unstable();
                count.entry(key).and_modify(|e| e.0 += 1).or_insert((1, t, f));
            }
        }
        let mut faces: Vec<([usize; 3], Vector3<f64>)> = count
            .into_iter()
            .filter(|(_, (n, _, _))| *n == 1)
            .map(|(_, (_, t, f))| {
                let tet = self.tets[t];
                let [a, b, c] = FACES[f].map(|i| tet[i]);
                let opposite = self.vertices[tet[f]];
                let (pa, pb, pc) = (self.vertices[a], self.vertices[b], self.vertices[c]);
                let mut n = (pb - pa).cross(&(pc - pa)) * 0.5;
                if n.dot(&(opposite - pa)) > 0.0 {
                    n = -n;
                }
                ([a, b, c], n)
            })
            .collect();
        faces.sort_by_key(|f| f.0);
        faces
    }
}
