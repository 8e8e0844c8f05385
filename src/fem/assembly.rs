//! Global sparse assembly: a pattern built once per (mesh, DofMap), values
//! refilled from element kernels.
//!
//! Parallelism without locks or per-thread copies: elements are greedily
//! coloured so that no two elements of one colour share a vertex; the
//! elements of a colour then write disjoint entries and run in parallel,
//! colours run one after another. Every entry receives its contributions in
//! the same order whatever the thread count, so results are bit-identical
//! between serial and parallel runs.

use std::sync::OnceLock;

use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use rayon::prelude::*;

use super::{DofMap, element::Matrix12};
use crate::mesh::TetMesh;

/// Pattern of a symmetric matrix over the free DOFs of a mesh, with the
/// value slot of every element block and an element colouring.
#[derive(Clone, Debug)]
pub struct SparsePattern {
    /// The matrix structure, built on first use after
    /// [`SparsePattern::release_matrix`] (see there).
    matrix: OnceLock<MatrixStructure>,
    /// Every vertex's first free DOF, or `NONE`: what rebuilds `matrix`.
    vertex_free: Vec<u32>,
    /// Free DOFs and entries of the matrix structure.
    dim: usize,
    nnz: usize,
    /// Free DOF of node a's axis 0 for every element node, or `NONE`.
    node_free: Vec<[u32; 4]>,
    colors: Vec<Vec<u32>>,
    /// The element vertex lists and vertex count of the mesh the pattern
    /// was built from: the colouring is only disjoint for these, so vector
    /// assembly writes through them and nothing else (`TetMesh`'s fields
    /// are public; a caller's mesh may have changed since).
    tets: Vec<[usize; 4]>,
    num_vertices: usize,
    /// Set by [`SparsePattern::release`] until [`SparsePattern::restore`].
    released: bool,
}

/// What matrix assembly needs beyond the vectors' colouring.
#[derive(Clone, Debug)]
struct MatrixStructure {
    symbolic: SymbolicSparseColMat<usize>,
    /// For element e, node pair (a, b) and column axis j: the slot in the
    /// value array of row (a, axis 0) in column (b, j); the rows of axes 1
    /// and 2 follow contiguously. `NONE` when node a or b is fixed.
    slots: Vec<[u32; 48]>,
}

/// `assemble_vector` was handed a mesh other than the pattern's.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("the sparse pattern was built from another mesh: {0}")]
pub struct PatternMismatch(pub String);

const NONE: u32 = u32::MAX;

/// A symmetric sparse matrix (both triangles stored) on a `SparsePattern`.
pub type SymmetricSparse = SparseColMat<usize, f64>;

impl SparsePattern {
    /// Builds the pattern. Vertices must be fixed whole (all three DOFs),
    /// which `DofMap::with_fixed_vertices` guarantees.
    pub fn new(mesh: &TetMesh, dofs: &DofMap) -> Self {
        let nv = mesh.num_vertices();
        assert!(dofs.num_free() < NONE as usize, "sparse pattern exceeds u32 DOFs");
        let vertex_free: Vec<u32> = (0..nv)
            .map(|v| dofs.free_index(3 * v).map_or(NONE, |f| f as u32))
            .collect();
        let node_free: Vec<[u32; 4]> = mesh.tets.iter().map(|tet| tet.map(|v| vertex_free[v])).collect();
        let matrix = MatrixStructure::new(&mesh.tets, &vertex_free, &node_free, dofs.num_free());
        let nnz = matrix.symbolic.row_idx().len();
        Self {
            matrix: OnceLock::from(matrix),
            vertex_free,
            dim: dofs.num_free(),
            nnz,
            node_free,
            colors: color_elements(mesh),
            tets: mesh.tets.clone(),
            num_vertices: nv,
            released: false,
        }
    }

    /// Frees the matrix structure (the CSC pattern and the element slots:
    /// at 1M fine tets 0.36 GiB, beside the matrices' own copies of the
    /// structure) where no matrix is assembled for a while: the fine
    /// stage, whose vectors (the modal derivatives' forces) need only the
    /// colouring. The next matrix assembly or [`SparsePattern::zeros`]
    /// rebuilds it, the same to the last index.
    pub fn release_matrix(&mut self) {
        self.matrix = OnceLock::new();
    }

    /// Frees the vectors' colouring and the element lists as well
    /// ([`SparsePattern::release_matrix`]'s matrix structure with them: at
    /// 1M fine tets 52 MiB) where nothing is assembled for a while (the
    /// fine stage's Lanczos run); [`SparsePattern::restore`] rebuilds them
    /// from the same mesh, the same to the last index. Assembly on a
    /// released pattern panics.
    pub fn release(&mut self) {
        self.release_matrix();
        self.released = true;
        self.node_free = Vec::new();
        self.colors = Vec::new();
        self.tets = Vec::new();
    }

    /// Undoes [`SparsePattern::release`] with the mesh the pattern was
    /// built from (`new`'s colouring and lists of it again).
    pub fn restore(&mut self, mesh: &TetMesh) {
        if !self.released {
            return;
        }
        assert_eq!(mesh.num_vertices(), self.num_vertices, "not the pattern's mesh");
        self.node_free = mesh.tets.iter().map(|tet| tet.map(|v| self.vertex_free[v])).collect();
        self.colors = color_elements(mesh);
        self.tets = mesh.tets.clone();
        self.released = false;
    }

    fn matrix(&self) -> &MatrixStructure {
        assert!(!self.released, "assembly on a released pattern");
        self.matrix
            .get_or_init(|| MatrixStructure::new(&self.tets, &self.vertex_free, &self.node_free, self.dim))
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    pub fn nnz(&self) -> usize {
        self.nnz
    }

    /// A matrix of zeros on this pattern.
    pub fn zeros(&self) -> SymmetricSparse {
        SparseColMat::new(self.matrix().symbolic.clone(), vec![0.0; self.nnz()])
    }

    /// Overwrites `out`'s values with Σ_e kernel(e), free rows/columns only.
    pub fn assemble_into<K>(&self, out: &mut SymmetricSparse, kernel: K)
    where
        K: Fn(usize) -> Matrix12 + Sync,
    {
        assert_eq!(out.val().len(), self.nnz(), "matrix is not on this pattern");
        let matrix = self.matrix();
        let values = out.val_mut();
        values.fill(0.0);
        let shared = SharedSlice(values.as_mut_ptr());
        for color in &self.colors {
            color.par_iter().for_each(|&e| {
                let e = e as usize;
                let ke = kernel(e);
                let slots = &matrix.slots[e];
                for a in 0..4 {
                    for b in 0..4 {
                        for j in 0..3 {
                            let s = slots[12 * a + 3 * b + j];
                            if s == NONE {
                                continue;
                            }
                            for i in 0..3 {
                                // SAFETY: elements of one colour share no
                                // vertex, so no two of them touch the same
                                // slot; slots are < nnz by construction.
                                unsafe { shared.add(s as usize + i, ke[(3 * a + i, 3 * b + j)]) };
                            }
                        }
                    }
                }
            });
        }
    }

    /// That the pattern is live and of `mesh` (its vertices and tets).
    fn assemble_vector_checks(&self, mesh: &TetMesh) -> Result<(), PatternMismatch> {
        assert!(!self.released, "assembly on a released pattern");
        if mesh.num_vertices() != self.num_vertices {
            return Err(PatternMismatch(format!(
                "{} vertices, the pattern's mesh has {}",
                mesh.num_vertices(),
                self.num_vertices
            )));
        }
        if mesh.tets != self.tets {
            let first = mesh.tets.iter().zip(&self.tets).position(|(a, b)| a != b);
            return Err(PatternMismatch(match first {
                Some(e) => format!("tet {e} is {:?}, the pattern's is {:?}", mesh.tets[e], self.tets[e]),
                None => format!("{} tets, the pattern's mesh has {}", mesh.tets.len(), self.tets.len()),
            }));
        }
        Ok(())
    }

    /// Σ_e kernel(e) into a full DOF vector (3 per vertex, fixed included).
    /// `mesh` must be the mesh the pattern was built from (same vertex
    /// count and tets), else nothing is assembled.
    pub fn assemble_vector<K>(&self, mesh: &TetMesh, kernel: K) -> Result<Vec<f64>, PatternMismatch>
    where
        K: Fn(usize) -> [nalgebra::Vector3<f64>; 4] + Sync,
    {
        self.assemble_vector_checks(mesh)?;
        let mut out = vec![0.0; 3 * self.num_vertices];
        let shared = SharedSlice(out.as_mut_ptr());
        for color in &self.colors {
            color.par_iter().for_each(|&e| {
                let e = e as usize;
                let fe = kernel(e);
                for (a, &v) in self.tets[e].iter().enumerate() {
                    for i in 0..3 {
                        // SAFETY: elements of one colour share no vertex of
                        // `self.tets` (the lists the colouring was built
                        // from), so no two tasks touch one entry; every v
                        // indexed the adjacency in `new`, so v < nv and
                        // 3 v + i < 3 nv = out.len().
                        unsafe { shared.add(3 * v + i, fe[a][i]) };
                    }
                }
            });
        }
        Ok(out)
    }

    /// [`SparsePattern::assemble_vector`] for `count` vectors at once:
    /// `kernel(e, forces)` writes element e's nodal forces of every vector
    /// into `forces` (`count` entries, zeroed before each call). Each
    /// vector's entries are added in the order `assemble_vector` adds
    /// them (colour by colour), so each equals its own assembly to the
    /// last bit; one pass over the elements serves them all (a kernel can
    /// share its per-element work between the vectors).
    ///
    /// `cancelled` is polled before each colour's pass (a few dozen per
    /// assembly); `Ok(None)` once it says so.
    pub fn assemble_vectors<K>(
        &self,
        mesh: &TetMesh,
        count: usize,
        kernel: K,
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Result<Option<Vec<Vec<f64>>>, PatternMismatch>
    where
        K: Fn(usize, &mut [[nalgebra::Vector3<f64>; 4]]) + Sync,
    {
        self.assemble_vector_checks(mesh)?;
        // the vectors interleaved while they are summed (vertex v's entries
        // of all of them side by side: one element's scatter touches a few
        // cache lines instead of `count` apart), split at the end
        let n = 3 * self.num_vertices;
        let mut interleaved = vec![0.0; n * count];
        let shared = SharedSlice(interleaved.as_mut_ptr());
        let zero = [nalgebra::Vector3::zeros(); 4];
        for color in &self.colors {
            if cancelled() {
                return Ok(None);
            }
            color.par_iter().for_each_init(
                || vec![zero; count],
                |forces, &e| {
                    let e = e as usize;
                    forces.iter_mut().for_each(|f| *f = zero);
                    kernel(e, forces);
                    for (a, &v) in self.tets[e].iter().enumerate() {
                        for i in 0..3 {
                            for (p, fe) in forces.iter().enumerate() {
                                // SAFETY: as in `assemble_vector`: elements of
                                // one colour share no vertex, and
                                // (3 v + i) count + p < 3 nv count
                                unsafe { shared.add((3 * v + i) * count + p, fe[a][i]) };
                            }
                        }
                    }
                },
            );
        }
        Ok(Some(
            (0..count)
                .map(|p| (0..n).map(|j| interleaved[j * count + p]).collect())
                .collect(),
        ))
    }

    /// Whether element node `a` of element `e` is free.
    pub fn node_is_free(&self, e: usize, a: usize) -> bool {
        self.node_free[e][a] != NONE
    }
}

impl MatrixStructure {
    /// The CSC pattern (free columns in vertex order, three per free
    /// vertex; rows sorted) and every element's slots.
    fn new(tets: &[[usize; 4]], vertex_free: &[u32], node_free: &[[u32; 4]], n: usize) -> Self {
        let nv = vertex_free.len();
        let free = |v: usize| (vertex_free[v] != NONE).then_some(vertex_free[v] as usize);
        // vertex adjacency (including itself), sorted
        let mut adjacency: Vec<Vec<usize>> = vec![Vec::new(); nv];
        for tet in tets {
            for &a in tet {
                for &b in tet {
                    adjacency[a].push(b);
                }
            }
        }
        for list in &mut adjacency {
            list.sort_unstable();
            list.dedup();
        }
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for v in 0..nv {
            if free(v).is_none() {
                continue;
            }
            for _axis in 0..3 {
                for &w in &adjacency[v] {
                    if let Some(r) = free(w) {
                        row_idx.extend([r, r + 1, r + 2]);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        drop(adjacency);
        assert!(row_idx.len() < NONE as usize, "sparse pattern exceeds u32 slots");
        let slots = node_free
            .iter()
            .map(|nf| {
                let mut s = [NONE; 48];
                for a in 0..4 {
                    for b in 0..4 {
                        if nf[a] == NONE || nf[b] == NONE {
                            continue;
                        }
                        for j in 0..3 {
                            let col = nf[b] as usize + j;
                            let rows = &row_idx[col_ptr[col]..col_ptr[col + 1]];
                            let pos = rows.binary_search(&(nf[a] as usize)).expect("row in pattern");
                            s[12 * a + 3 * b + j] = (col_ptr[col] + pos) as u32;
                        }
                    }
                }
                s
            })
            .collect();
        let symbolic = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        Self { symbolic, slots }
    }
}

/// A raw pointer that rayon tasks may share; see the SAFETY notes.
#[derive(Clone, Copy)]
struct SharedSlice(*mut f64);
unsafe impl Send for SharedSlice {}
unsafe impl Sync for SharedSlice {}
impl SharedSlice {
    /// # Safety
    /// `i` is in bounds and no other task touches entry `i` concurrently.
    unsafe fn add(&self, i: usize, x: f64) {
        unsafe { *self.0.add(i) += x };
    }
}

/// Greedy colouring: each element takes the smallest colour none of its
/// vertices has seen yet. Elements stay in input order within a colour.
/// The colours a vertex has seen are a bit set, so an element costs
/// O(colours / 64): with lists searched colour by colour, N elements on one
/// vertex (N copies of a tet, a fan of slivers) cost O(N³).
fn color_elements(mesh: &TetMesh) -> Vec<Vec<u32>> {
    let mut seen: Vec<Vec<u64>> = vec![Vec::new(); mesh.num_vertices()];
    let mut colors: Vec<Vec<u32>> = Vec::new();
    for (e, tet) in mesh.tets.iter().enumerate() {
        let words = tet.iter().map(|&v| seen[v].len()).max().unwrap_or(0);
        let c = (0..=words)
            .find_map(|w| {
                let taken = tet
                    .iter()
                    .fold(0u64, |acc, &v| acc | seen[v].get(w).copied().unwrap_or(0));
                (taken != u64::MAX).then(|| 64 * w + taken.trailing_ones() as usize)
            })
            .expect("the word past the last has a free bit");
        for &v in tet {
            let bits = &mut seen[v];
            if bits.len() <= c / 64 {
                bits.resize(c / 64 + 1, 0);
            }
            bits[c / 64] |= 1 << (c % 64);
        }
        if colors.len() <= c {
            colors.resize(c + 1, Vec::new());
        }
        colors[c].push(e as u32);
    }
    colors
}

/// `a` without its off-diagonal entries that are exactly +0.0 (their own
/// structure: row indices and values of the rest alone). A consistent mass
/// matrix on a stiffness pattern is two thirds such zeros (it couples no
/// two axes): at 1M fine tets 0.23 GiB of the fine stage's floor.
/// [`sym_matvec`] and every product that adds `a`'s entries column by
/// column give the same result to the last bit with either (the dropped
/// terms add ±0.0 to sums that start at +0.0, which never turn -0.0).
pub fn without_zeros(a: &SymmetricSparse) -> SymmetricSparse {
    let (col_ptr, rows, values) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
    let keep = |j: usize, p: usize| rows[p] == j || values[p].to_bits() != 0;
    let n = a.ncols();
    let kept = (0..n)
        .map(|j| (col_ptr[j]..col_ptr[j + 1]).filter(|&p| keep(j, p)).count())
        .sum();
    let (mut ptr, mut kept_rows, mut kept_values) = (Vec::with_capacity(n + 1), Vec::new(), Vec::new());
    kept_rows.reserve_exact(kept);
    kept_values.reserve_exact(kept);
    ptr.push(0);
    for j in 0..n {
        for p in (col_ptr[j]..col_ptr[j + 1]).filter(|&p| keep(j, p)) {
            kept_rows.push(rows[p]);
            kept_values.push(values[p]);
        }
        ptr.push(kept_rows.len());
    }
    SparseColMat::new(
        SymbolicSparseColMat::new_checked(a.nrows(), n, ptr, None, kept_rows),
        kept_values,
    )
}

/// `a -= s b` where `b`'s entries are some of `a`'s (each column's rows in
/// the same order, as [`without_zeros`] leaves them): every entry of `a`
/// less `s` times `b`'s there, or `s` times 0.0 where `b` has none, as on
/// one pattern. Panics where `b` has an entry `a` lacks.
pub fn subtract_scaled_subset(a: &mut SymmetricSparse, s: f64, b: &SymmetricSparse) {
    assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()), "matrices of one size");
    let (b_ptr, b_rows, b_values) = (b.symbolic().col_ptr(), b.symbolic().row_idx(), b.val());
    let (structure, values) = a.parts_mut();
    let (col_ptr, rows) = (structure.col_ptr(), structure.row_idx());
    for j in 0..col_ptr.len() - 1 {
        let mut q = b_ptr[j];
        for p in col_ptr[j]..col_ptr[j + 1] {
            let bv = if q < b_ptr[j + 1] && b_rows[q] == rows[p] {
                q += 1;
                b_values[q - 1]
            } else {
                0.0
            };
            values[p] -= s * bv;
        }
        assert_eq!(q, b_ptr[j + 1], "column {j}: an entry off the first matrix's pattern");
    }
}

/// y = A x for a matrix on a pattern (both triangles stored).
pub fn sym_matvec(a: &SymmetricSparse, x: &[f64], y: &mut [f64]) {
    matvec_of(a, x, y);
}

/// [`sym_matvec`] for any index type (the same terms in the same order).
///
/// The matrix is symmetric, so row i of A x is column i's entries against
/// x: each `y[i]` is a sum of its own (a gather, one column per output),
/// which rayon splits by columns from [`PARALLEL_MATVEC_ENTRIES`] entries
/// on. Where the stored values are symmetric to the last bit (assembled
/// stiffness and mass are), the terms are A_ij x_j in ascending j, as the
/// scatter `y[row] += A_ij x_j` over columns j in order would add them:
/// the same sum to the last bit.
pub(super) fn matvec_of<I: faer::Index>(a: &SparseColMat<I, f64>, x: &[f64], y: &mut [f64]) {
    let col_ptr = a.symbolic().col_ptr();
    let row_idx = a.symbolic().row_idx();
    let val = a.val();
    let column = |i: usize| {
        let mut sum = 0.0;
        for k in col_ptr[i].zx()..col_ptr[i + 1].zx() {
            sum += val[k] * x[row_idx[k].zx()];
        }
        sum
    };
    if val.len() >= PARALLEL_MATVEC_ENTRIES {
        y.par_iter_mut()
            .enumerate()
            .with_min_len(4096)
            .for_each(|(i, yi)| *yi = column(i));
    } else {
        y.iter_mut().enumerate().for_each(|(i, yi)| *yi = column(i));
    }
}

/// Entries from which [`matvec_of`] runs on rayon's threads (below, a
/// product takes well under a millisecond and the split would cost more).
const PARALLEL_MATVEC_ENTRIES: usize = 200_000;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fem::FemModel;
    use crate::material::{IsotropicMaterial, StvkLaw};
    use crate::mesh::{BoundingBox, grid};
    use nalgebra::Vector3;

    /// A 3x2x5 grid of one material, `density(t)` the density of tet t.
    fn small_model(density: impl Fn(usize) -> f64) -> FemModel {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(0.03, 0.02, 0.05),
        };
        let mesh = grid(&bbox, [3, 2, 5]);
        let law = StvkLaw::Isotropic(
            IsotropicMaterial {
                youngs_modulus: 1e6,
                poisson_ratio: 0.3,
                density: 1000.0,
            }
            .lame(),
        );
        let n_tets = mesh.num_tets();
        FemModel::new(mesh, vec![law; n_tets], (0..n_tets).map(density).collect()).expect("model")
    }

    /// A released matrix structure is rebuilt to the last index: the
    /// matrices assembled after it are those of before, bit for bit.
    #[test]
    fn a_released_structure_assembles_the_same_matrices() {
        let model = small_model(|_| 1000.0);
        let fixed: Vec<usize> = (0..model.mesh.num_vertices())
            .filter(|&v| model.mesh.vertices[v].z.abs() < 1e-12)
            .collect();
        let dofs = DofMap::for_mesh(&model.mesh, &fixed);
        let u: Vec<f64> = (0..model.num_dofs()).map(|i| 1e-3 * ((i * 13) % 7) as f64).collect();
        let pattern = model.pattern(&dofs);
        let (k, m) = (model.tangent_stiffness(&pattern, &u), model.mass_matrix(&pattern));
        let mut released = pattern.clone();
        released.release_matrix();
        assert!(released.matrix.get().is_none());
        assert_eq!((released.dim(), released.nnz()), (pattern.dim(), pattern.nnz()));
        let (k2, m2) = (model.tangent_stiffness(&released, &u), model.mass_matrix(&released));
        for (a, b) in [(&k, &k2), (&m, &m2)] {
            assert_eq!(a.symbolic().col_ptr(), b.symbolic().col_ptr());
            assert_eq!(a.symbolic().row_idx(), b.symbolic().row_idx());
            assert_eq!(a.val(), b.val());
        }
        let f = model.internal_forces(&released, &u);
        assert_eq!(f, model.internal_forces(&pattern, &u));
    }

    /// M without its zeros multiplies, and is subtracted from K, as M on
    /// K's pattern, to the last bit; it keeps a third of the entries.
    #[test]
    fn the_mass_without_zeros_acts_as_the_mass() {
        let model = small_model(|t| 500.0 + 37.0 * (t % 5) as f64);
        let dofs = DofMap::for_mesh(&model.mesh, &[0, 1, 2]);
        let pattern = model.pattern(&dofs);
        let (k, m) = (
            model.tangent_stiffness(&pattern, &vec![0.0; model.num_dofs()]),
            model.mass_matrix(&pattern),
        );
        let lean = without_zeros(&m);
        assert_eq!(3 * lean.val().len(), m.val().len());
        let x: Vec<f64> = (0..m.nrows())
            .map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0)
            .collect();
        let (mut want, mut got) = (vec![0.0; m.nrows()], vec![1.0; m.nrows()]);
        sym_matvec(&m, &x, &mut want);
        sym_matvec(&lean, &x, &mut got);
        assert_eq!(want, got);
        let shift = -1.7e3;
        let mut whole = k.clone();
        whole
            .val_mut()
            .iter_mut()
            .zip(m.val())
            .for_each(|(v, mv)| *v -= shift * mv);
        let mut subset = k.clone();
        subtract_scaled_subset(&mut subset, shift, &lean);
        assert_eq!(
            whole.val().iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            subset.val().iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    /// The assembled K (at a deformed state) and M are symmetric to the
    /// last bit, so the gathering product is the scattering one bit for
    /// bit, on one thread and on rayon's.
    #[test]
    fn the_gathering_product_adds_the_scattering_ones_terms_in_order() {
        let model = small_model(|t| 500.0 + 37.0 * (t % 5) as f64);
        let dofs = DofMap::for_mesh(&model.mesh, &[0, 1, 2]);
        let pattern = model.pattern(&dofs);
        let u: Vec<f64> = (0..model.num_dofs()).map(|i| 1e-3 * ((i * 13) % 7) as f64).collect();
        let x: Vec<f64> = (0..dofs.num_free())
            .map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0)
            .collect();
        for a in [model.tangent_stiffness(&pattern, &u), model.mass_matrix(&pattern)] {
            let dense = a.to_dense();
            for i in 0..a.nrows() {
                for j in 0..i {
                    assert_eq!(dense[(i, j)].to_bits(), dense[(j, i)].to_bits(), "entry ({i}, {j})");
                }
            }
            let (col_ptr, rows, val) = (a.symbolic().col_ptr(), a.symbolic().row_idx(), a.val());
            let mut scattered = vec![0.0; a.nrows()];
            for j in 0..a.ncols() {
                for k in col_ptr[j]..col_ptr[j + 1] {
                    scattered[rows[k]] += val[k] * x[j];
                }
            }
            let mut gathered = vec![f64::NAN; a.nrows()];
            sym_matvec(&a, &x, &mut gathered);
            assert_eq!(bits(&gathered), bits(&scattered));
            // the same on rayon's threads: the matrix replicated past the
            // parallel threshold, block-diagonally
            let copies = PARALLEL_MATVEC_ENTRIES / val.len() + 1;
            let n = a.nrows();
            let triplets: Vec<faer::sparse::Triplet<usize, usize, f64>> = (0..copies)
                .flat_map(|c| {
                    (0..n).flat_map(move |j| {
                        (col_ptr[j]..col_ptr[j + 1])
                            .map(move |k| faer::sparse::Triplet::new(c * n + rows[k], c * n + j, val[k]))
                    })
                })
                .collect();
            let big = SymmetricSparse::try_new_from_triplets(copies * n, copies * n, &triplets).expect("matrix");
            let big_x: Vec<f64> = (0..copies).flat_map(|_| x.iter().copied()).collect();
            let mut big_y = vec![f64::NAN; copies * n];
            sym_matvec(&big, &big_x, &mut big_y);
            for c in 0..copies {
                assert_eq!(bits(&big_y[c * n..(c + 1) * n]), bits(&scattered), "copy {c}");
            }
        }
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }
}
