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
    ///
    /// A face's tets are found through its first vertex's tets (a
    /// vertex-to-tet table: 8 bytes per tet corner), not through a hash map
    /// of every face (at 1M tets ~2 M faces, 0.2-0.3 GiB while it grew).
    pub fn boundary_faces(&self) -> Vec<([usize; 3], Vector3<f64>)> {
        const FACES: [[usize; 3]; 4] = [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]];
        let sorted = |tet: &[usize; 4], f: usize| {
            let mut key = FACES[f].map(|i| tet[i]);
            key.sort_unstable();
            key
        };
        // every vertex's tets (each once), CSR
        let nv = self.num_vertices();
        let distinct = |tet: &[usize; 4]| {
            (0..4)
                .filter(|&k| !tet[..k].contains(&tet[k]))
                .map(|k| tet[k])
                .collect::<Vec<_>>()
        };
        let mut start = vec![0usize; nv + 1];
        for tet in &self.tets {
            distinct(tet).into_iter().for_each(|v| start[v + 1] += 1);
        }
        for v in 0..nv {
            start[v + 1] += start[v];
        }
        let mut next = start.clone();
        let mut tets_of = vec![0usize; start[nv]];
        for (t, tet) in self.tets.iter().enumerate() {
            for v in distinct(tet) {
                tets_of[next[v]] = t;
                next[v] += 1;
            }
        }
        drop(next);
        // a face is on the boundary when no other (tet, face) has its vertices
        let on_boundary = |t: usize, f: usize| {
            let key = sorted(&self.tets[t], f);
            let mut count = 0;
            for &u in &tets_of[start[key[0]]..start[key[0] + 1]] {
                let other = &self.tets[u];
                if other.contains(&key[1]) && other.contains(&key[2]) {
                    count += (0..4).filter(|&g| sorted(other, g) == key).count();
                    if count > 1 {
                        return false;
                    }
                }
            }
            count == 1
        };
        let mut faces: Vec<([usize; 3], Vector3<f64>)> = (0..self.tets.len())
            .flat_map(|t| (0..4).map(move |f| (t, f)))
            .filter(|&(t, f)| on_boundary(t, f))
            .map(|(t, f)| {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::{BoundingBox, grid};

    /// The faces counted in a hash map of every face (the former way).
    fn counted(mesh: &TetMesh) -> Vec<(usize, usize)> {
        let mut count = std::collections::HashMap::new();
        for (t, tet) in mesh.tets.iter().enumerate() {
            for (f, local) in [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]].iter().enumerate() {
                let mut key: [usize; 3] = local.map(|i| tet[i]);
                key.sort_unstable();
                count.entry(key).or_insert_with(Vec::new).push((t, f));
            }
        }
        let mut once: Vec<(usize, usize)> = count.into_values().filter(|v| v.len() == 1).map(|v| v[0]).collect();
        once.sort_unstable();
        once
    }

    /// The boundary faces are the faces of one (tet, face) alone: on a grid,
    /// with a tet repeated (its faces interior), and with a tet whose
    /// vertex repeats (two of its faces on one triple).
    #[test]
    fn boundary_faces_are_the_faces_counted_once() {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(1.0, 2.0, 3.0),
        };
        let mut mesh = grid(&bbox, [2, 3, 2]);
        let faces = mesh.boundary_faces();
        assert_eq!(faces.len(), counted(&mesh).len());
        assert_eq!(faces.len(), 2 * 2 * (2 * 3 + 3 * 2 + 2 * 2));
        let area: Vector3<f64> = faces.iter().map(|f| f.1).sum();
        assert!(area.norm() < 1e-12, "closed surface");
        mesh.tets.push(mesh.tets[0]);
        let [a, b, c, _] = mesh.tets[5];
        mesh.tets.push([a, a, b, c]);
        let faces = mesh.boundary_faces();
        let tets = mesh.tets.clone();
        let want: Vec<[usize; 3]> = counted(&mesh)
            .into_iter()
            .map(|(t, f)| [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]][f].map(|i| tets[t][i]))
            .collect();
        let mut got: Vec<[usize; 3]> = faces.iter().map(|f| f.0).collect();
        let mut want = want;
        want.sort_unstable();
        got.sort_unstable();
        assert_eq!(got, want);
    }
}
