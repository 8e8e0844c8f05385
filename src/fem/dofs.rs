use crate::mesh::TetMesh;

/// The reduction map between full DOFs (3 per vertex) and the free ones
/// that remain when some vertices are fixed. Fixed DOFs are removed from the
/// linear systems rather than penalised.
#[derive(Clone, Debug, PartialEq)]
pub struct DofMap {
    /// Free index of every full DOF, or `None` when it is fixed.
    free_of_full: Vec<Option<usize>>,
    /// Full DOF index of every free DOF, ascending.
    full_of_free: Vec<usize>,
}

impl DofMap {
    /// Every DOF free.
    pub fn all_free(num_vertices: usize) -> Self {
        Self::with_fixed_vertices(num_vertices, &[])
    }

    /// The unknowns of a solve on `mesh`: every vertex free except
    /// `constrained` (fixed or held) and the vertices no tet references
    /// (they carry no mass or stiffness, so they are held like fixed ones;
    /// their modes and displacements are zero).
    pub fn for_mesh(mesh: &TetMesh, constrained: &[usize]) -> Self {
        let referenced = mesh.referenced_vertices();
        let mut held = constrained.to_vec();
        held.extend((0..referenced.len()).filter(|&v| !referenced[v]));
        Self::with_fixed_vertices(mesh.num_vertices(), &held)
    }

    /// All three DOFs of each listed vertex fixed (duplicates allowed).
    pub fn with_fixed_vertices(num_vertices: usize, fixed: &[usize]) -> Self {
        let mut is_fixed = vec![false; num_vertices];
        for &v in fixed {
            is_fixed[v] = true;
        }
        let mut free_of_full = vec![None; 3 * num_vertices];
        let mut full_of_free = Vec::with_capacity(3 * num_vertices);
        for v in 0..num_vertices {
            if !is_fixed[v] {
                for axis in 0..3 {
                    free_of_full[3 * v + axis] = Some(full_of_free.len());
                    full_of_free.push(3 * v + axis);
                }
            }
        }
        Self {
            free_of_full,
            full_of_free,
        }
    }

    pub fn num_full(&self) -> usize {
        self.free_of_full.len()
    }

    pub fn num_free(&self) -> usize {
        self.full_of_free.len()
    }

    pub fn free_index(&self, full: usize) -> Option<usize> {
        self.free_of_full[full]
    }

    pub fn full_index(&self, free: usize) -> usize {
        self.full_of_free[free]
    }

    pub fn is_fixed_vertex(&self, v: usize) -> bool {
        self.free_of_full[3 * v].is_none()
    }

    /// The free vertices' positions in free-DOF order (free DOFs 3k..3k+2
    /// are vertex k's: vertices are fixed whole), as the nested-dissection
    /// ordering and the multigrid's rigid motions read them.
    pub fn free_vertex_positions(&self, mesh: &TetMesh) -> Vec<[f64; 3]> {
        (0..self.num_free() / 3)
            .map(|k| {
                let v = &mesh.vertices[self.full_index(3 * k) / 3];
                [v.x, v.y, v.z]
            })
            .collect()
    }

    /// The free entries of a full vector.
    pub fn restrict(&self, full: &[f64]) -> Vec<f64> {
        self.full_of_free.iter().map(|&i| full[i]).collect()
    }

    /// A full vector with zeros at the fixed DOFs.
    pub fn extend(&self, free: &[f64]) -> Vec<f64> {
        let mut full = vec![0.0; self.num_full()];
        for (k, &i) in self.full_of_free.iter().enumerate() {
            full[i] = free[k];
        }
        full
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn restrict_and_extend_are_inverse_on_free_dofs() {
        let map = DofMap::with_fixed_vertices(4, &[1, 1, 3]);
        assert_eq!(map.num_free(), 6);
        assert!(map.is_fixed_vertex(1) && !map.is_fixed_vertex(2));
        let full: Vec<f64> = (0..12).map(|i| i as f64).collect();
        let free = map.restrict(&full);
        assert_eq!(free, vec![0.0, 1.0, 2.0, 6.0, 7.0, 8.0]);
        let back = map.extend(&free);
        assert_eq!(back[3..6], [0.0; 3]);
        assert_eq!(map.restrict(&back), free);
    }
}
