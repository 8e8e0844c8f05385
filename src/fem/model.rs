use nalgebra::Vector3;
use rayon::prelude::*;

use super::{DofMap, SparsePattern, SymmetricSparse, element};
use crate::material::StvkLaw;
use crate::mesh::{ShapeGradients, TetMesh, shape_gradients};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FemError {
    #[error("element {element}: {reason}")]
    InvalidElement { element: usize, reason: String },
    #[error("{field} has {got} entries, expected {expected} (one per tet)")]
    WrongLength {
        field: &'static str,
        got: usize,
        expected: usize,
    },
}

/// The patterns handed to a model's assembly come from `FemModel::pattern`
/// (or `SparsePattern::new`) of the same mesh: a programming error otherwise,
/// refused before anything is written.
const PATTERN_OF_THIS_MODEL: &str = "the sparse pattern was built from this model's mesh";

/// A mesh with its rest geometry and one StVK law and density per tet.
#[derive(Clone, Debug)]
pub struct FemModel {
    pub mesh: TetMesh,
    pub shape: Vec<ShapeGradients>,
    pub laws: Vec<StvkLaw>,
    pub densities: Vec<f64>,
}

impl FemModel {
    /// Precomputes shape gradients; refuses inverted or degenerate tets.
    pub fn new(mesh: TetMesh, laws: Vec<StvkLaw>, densities: Vec<f64>) -> Result<Self, FemError> {
        let n = mesh.num_tets();
        if laws.len() != n {
            return Err(FemError::WrongLength {
                field: "laws",
                got: laws.len(),
                expected: n,
            });
        }
        if densities.len() != n {
            return Err(FemError::WrongLength {
                field: "densities",
                got: densities.len(),
                expected: n,
            });
        }
        let shape = (0..n)
            .map(|t| match shape_gradients(&mesh.tet_points(t)) {
                Some(sg) if sg.volume > 0.0 && sg.grad.iter().all(|g| g.iter().all(|x| x.is_finite())) => Ok(sg),
                Some(sg) => Err(FemError::InvalidElement {
                    element: t,
                    reason: format!("volume {:e} is not positive", sg.volume),
                }),
                None => Err(FemError::InvalidElement {
                    element: t,
                    reason: "degenerate (zero volume)".into(),
                }),
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            mesh,
            shape,
            laws,
            densities,
        })
    }

    pub fn num_dofs(&self) -> usize {
        self.mesh.num_dofs()
    }

    pub fn total_mass(&self) -> f64 {
        self.shape
            .iter()
            .zip(&self.densities)
            .map(|(sg, rho)| sg.volume * rho)
            .sum()
    }

    /// M u for a full DOF vector, element by element with the consistent
    /// mass of [`FemModel::mass_matrix`] (no pattern needed; every DOF,
    /// fixed ones included, as a full-vector mass inner product needs).
    pub fn mass_times(&self, u: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; u.len()];
        for (e, tet) in self.mesh.tets.iter().enumerate() {
            let scale = self.densities[e] * self.shape[e].volume / 20.0;
            for axis in 0..3 {
                let sum: f64 = tet.iter().map(|&v| u[3 * v + axis]).sum();
                for &v in tet {
                    out[3 * v + axis] += scale * (u[3 * v + axis] + sum);
                }
            }
        }
        out
    }

    /// Total strain energy W(u) = Σ_e V_e Ψ_e. Summed in fixed chunks so the
    /// value does not depend on the thread count.
    pub fn energy(&self, u: &[f64]) -> f64 {
        let per_chunk: Vec<f64> = (0..self.mesh.num_tets())
            .collect::<Vec<_>>()
            .par_chunks(1024)
            .map(|chunk| chunk.iter().map(|&e| self.element_energy(e, u)).sum::<f64>())
            .collect();
        per_chunk.iter().sum()
    }

    pub fn element_energy(&self, e: usize, u: &[f64]) -> f64 {
        element::energy(&self.shape[e], &self.laws[e], &element::gather(u, &self.mesh.tets[e]))
    }

    /// Internal forces f(u) = dW/du, full DOF vector.
    pub fn internal_forces(&self, pattern: &SparsePattern, u: &[f64]) -> Vec<f64> {
        pattern
            .assemble_vector(&self.mesh, |e| {
                element::forces(&self.shape[e], &self.laws[e], &element::gather(u, &self.mesh.tets[e]))
            })
            .expect(PATTERN_OF_THIS_MODEL)
    }

    /// Tangent stiffness K(u) = ∂f/∂u on the pattern's free DOFs.
    pub fn tangent_stiffness_into(&self, pattern: &SparsePattern, u: &[f64], out: &mut SymmetricSparse) {
        pattern.assemble_into(out, |e| {
            element::stiffness(&self.shape[e], &self.laws[e], &element::gather(u, &self.mesh.tets[e]))
        });
    }

    pub fn tangent_stiffness(&self, pattern: &SparsePattern, u: &[f64]) -> SymmetricSparse {
        let mut k = pattern.zeros();
        self.tangent_stiffness_into(pattern, u, &mut k);
        k
    }

    /// Consistent mass matrix, (ρV/20)(1 + δ_ab) I₃ per node block (Vega FEM).
    pub fn mass_matrix(&self, pattern: &SparsePattern) -> SymmetricSparse {
        let mut m = pattern.zeros();
        pattern.assemble_into(&mut m, |e| {
            let scale = self.densities[e] * self.shape[e].volume / 20.0;
            element::Matrix12::from_fn(|r, c| {
                if r % 3 != c % 3 {
                    0.0
                } else if r / 3 == c / 3 {
                    2.0 * scale
                } else {
                    scale
                }
            })
        });
        m
    }

    /// d²f[a, b] at u, full DOF vector (see `element::second_derivative_forces`).
    pub fn second_derivative_forces(&self, pattern: &SparsePattern, u: &[f64], a: &[f64], b: &[f64]) -> Vec<f64> {
        pattern
            .assemble_vector(&self.mesh, |e| {
                let tet = &self.mesh.tets[e];
                element::second_derivative_forces(
                    &self.shape[e],
                    &self.laws[e],
                    &element::gather(u, tet),
                    &element::gather(a, tet),
                    &element::gather(b, tet),
                )
            })
            .expect(PATTERN_OF_THIS_MODEL)
    }

    /// A pattern over the free DOFs of `dofs`.
    pub fn pattern(&self, dofs: &DofMap) -> SparsePattern {
        SparsePattern::new(&self.mesh, dofs)
    }
}

/// Node positions after displacement u (full DOF vector).
pub fn deformed_positions(mesh: &TetMesh, u: &[f64]) -> Vec<Vector3<f64>> {
    mesh.vertices
        .iter()
        .enumerate()
        .map(|(v, x)| x + Vector3::new(u[3 * v], u[3 * v + 1], u[3 * v + 2]))
        .collect()
}
