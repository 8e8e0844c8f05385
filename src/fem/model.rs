use nalgebra::{Matrix3, Vector3};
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
///
/// The laws are kept as a table of the distinct ones and every tet's index
/// into it ([`FemModel::law`]): a fine mesh has a few materials, and a law
/// per tet was 296 B of it (0.28 GiB at 1M fine tets, alive beside the
/// fine factor).
#[derive(Clone, Debug)]
pub struct FemModel {
    pub mesh: TetMesh,
    pub shape: Vec<ShapeGradients>,
    /// The distinct laws, bit for bit, in order of first use.
    law_table: Vec<StvkLaw>,
    /// Every tet's law: an index into `law_table`.
    law_of: Vec<u32>,
    pub densities: Vec<f64>,
}

/// A law's bits: equal keys are the same law to the last bit (`==` would
/// merge 0.0 and -0.0 and keep every NaN apart). An isotropic law fills
/// the first two words.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct LawKey {
    anisotropic: bool,
    bits: [u64; 36],
}

impl LawKey {
    fn of(law: &StvkLaw) -> Self {
        let mut bits = [0; 36];
        let anisotropic = match law {
            StvkLaw::Isotropic(l) => {
                bits[..2].copy_from_slice(&[l.lambda.to_bits(), l.mu.to_bits()]);
                false
            }
            StvkLaw::Anisotropic(c) => {
                bits.iter_mut().zip(c.0.as_slice()).for_each(|(b, v)| *b = v.to_bits());
                true
            }
        };
        Self { anisotropic, bits }
    }
}

/// The distinct laws of `laws` (in order of first use) and every entry's
/// index into them.
fn law_table(laws: &[StvkLaw]) -> (Vec<StvkLaw>, Vec<u32>) {
    let mut table: Vec<StvkLaw> = Vec::new();
    let mut index: std::collections::HashMap<LawKey, u32> = std::collections::HashMap::new();
    let mut last: Option<(LawKey, u32)> = None;
    let law_of = laws
        .iter()
        .map(|law| {
            let key = LawKey::of(law);
            if let Some((k, i)) = &last
                && *k == key
            {
                return *i;
            }
            let i = *index.entry(key.clone()).or_insert_with(|| {
                table.push(*law);
                u32::try_from(table.len() - 1).expect("fewer than 2^32 distinct laws")
            });
            last = Some((key, i));
            i
        })
        .collect();
    (table, law_of)
}

impl FemModel {
    /// Precomputes shape gradients; refuses inverted or degenerate tets.
    /// `laws` has one law per tet (kept as a table of the distinct ones).
    pub fn new(mesh: TetMesh, laws: Vec<StvkLaw>, densities: Vec<f64>) -> Result<Self, FemError> {
        // (`with_law_table` refuses a count of laws other than of tets)
        let (table, law_of) = law_table(&laws);
        drop(laws);
        Self::with_law_table(mesh, table, law_of, densities)
    }

    /// [`FemModel::new`] with the laws given as a table and every tet's
    /// index into it (`law_of`, one per tet; no law per tet is made).
    pub fn with_law_table(
        mesh: TetMesh,
        table: Vec<StvkLaw>,
        law_of: Vec<u32>,
        densities: Vec<f64>,
    ) -> Result<Self, FemError> {
        let n = mesh.num_tets();
        if law_of.len() != n {
            return Err(FemError::WrongLength {
                field: "laws",
                got: law_of.len(),
                expected: n,
            });
        }
        if let Some(t) = law_of.iter().position(|&i| i as usize >= table.len()) {
            return Err(FemError::InvalidElement {
                element: t,
                reason: format!("law {} of a table of {}", law_of[t], table.len()),
            });
        }
        if densities.len() != n {
            return Err(FemError::WrongLength {
                field: "densities",
                got: densities.len(),
                expected: n,
            });
        }
        let shape = shape_of(&mesh)?;
        Ok(Self {
            mesh,
            shape,
            law_table: table,
            law_of,
            densities,
        })
    }

    /// The law of tet `t`.
    #[inline]
    pub fn law(&self, t: usize) -> &StvkLaw {
        &self.law_table[self.law_of[t] as usize]
    }

    /// The laws of the tets, in tet order (one per tet).
    pub fn laws(&self) -> impl ExactSizeIterator<Item = &StvkLaw> + '_ {
        self.law_of.iter().map(|&i| &self.law_table[i as usize])
    }

    /// The distinct laws (each tet's is one of them).
    pub fn law_table(&self) -> &[StvkLaw] {
        &self.law_table
    }

    /// Replaces every tet's law (`laws`: one per tet).
    pub fn set_laws(&mut self, laws: &[StvkLaw]) -> Result<(), FemError> {
        if laws.len() != self.mesh.num_tets() {
            return Err(FemError::WrongLength {
                field: "laws",
                got: laws.len(),
                expected: self.mesh.num_tets(),
            });
        }
        (self.law_table, self.law_of) = law_table(laws);
        Ok(())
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
        element::energy(&self.shape[e], self.law(e), &element::gather(u, &self.mesh.tets[e]))
    }

    /// Internal forces f(u) = dW/du, full DOF vector.
    pub fn internal_forces(&self, pattern: &SparsePattern, u: &[f64]) -> Vec<f64> {
        pattern
            .assemble_vector(&self.mesh, |e| {
                element::forces(&self.shape[e], self.law(e), &element::gather(u, &self.mesh.tets[e]))
            })
            .expect(PATTERN_OF_THIS_MODEL)
    }

    /// Tangent stiffness K(u) = ∂f/∂u on the pattern's free DOFs.
    pub fn tangent_stiffness_into(&self, pattern: &SparsePattern, u: &[f64], out: &mut SymmetricSparse) {
        pattern.assemble_into(out, |e| {
            element::stiffness(&self.shape[e], self.law(e), &element::gather(u, &self.mesh.tets[e]))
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
                    self.law(e),
                    &element::gather(u, tet),
                    &element::gather(a, tet),
                    &element::gather(b, tet),
                )
            })
            .expect(PATTERN_OF_THIS_MODEL)
    }

    /// d²f[ψ_j, ψ_k] at rest (u = 0) for every pair (j, k) of `pairs`,
    /// full DOF vectors: [`FemModel::second_derivative_forces`] of each
    /// pair at u = 0 to the last bit, in one pass over the elements that
    /// computes each field's gradient and stress once per element instead
    /// of once per pair (at 104k fine tets 55 pairs of 10 modes took 1.3 s
    /// one by one against 0.6 s for their solves).
    ///
    /// `cancelled` is polled before each colour's pass over the elements;
    /// `None` once it says so.
    pub fn second_derivative_forces_at_rest(
        &self,
        pattern: &SparsePattern,
        fields: &[Vec<f64>],
        pairs: &[(usize, usize)],
        cancelled: &(dyn Fn() -> bool + Sync),
    ) -> Option<Vec<Vec<f64>>> {
        // the fields the pairs use, each once
        let mut used: Vec<usize> = pairs.iter().flat_map(|&(j, k)| [j, k]).collect();
        used.sort_unstable();
        used.dedup();
        let slot = |f: usize| used.binary_search(&f).expect("a used field");
        pattern
            .assemble_vectors(
                &self.mesh,
                pairs.len(),
                |e, forces| {
                    let (tet, sg, law) = (&self.mesh.tets[e], &self.shape[e], self.law(e));
                    let per_field: Vec<(Matrix3<f64>, Matrix3<f64>)> = used
                        .iter()
                        .map(|&f| element::gradient_and_stress(sg, law, &element::gather(&fields[f], tet)))
                        .collect();
                    for (out, &(j, k)) in forces.iter_mut().zip(pairs) {
                        let ((a, sa), (b, sb)) = (&per_field[slot(j)], &per_field[slot(k)]);
                        *out = element::second_derivative_forces_at_rest(sg, law, (a, sa), (b, sb));
                    }
                },
                cancelled,
            )
            .expect(PATTERN_OF_THIS_MODEL)
    }

    /// A pattern over the free DOFs of `dofs`.
    /// Frees the shape gradients (at 1M fine tets 99 MiB) where nothing is
    /// assembled for a while (the fine stage's Lanczos run);
    /// [`FemModel::restore_shape`] computes them again, bit for bit. Until
    /// then every assembly panics (no gradient to index).
    pub fn release_shape(&mut self) {
        self.shape = Vec::new();
    }

    /// Undoes [`FemModel::release_shape`] (`new`'s computation again).
    pub fn restore_shape(&mut self) {
        if self.shape.is_empty() {
            self.shape = shape_of(&self.mesh).expect("the model's mesh was valid when it was built");
        }
    }

    pub fn pattern(&self, dofs: &DofMap) -> SparsePattern {
        SparsePattern::new(&self.mesh, dofs)
    }
}

/// Every tet's shape gradients; refuses inverted or degenerate tets.
fn shape_of(mesh: &TetMesh) -> Result<Vec<ShapeGradients>, FemError> {
    (0..mesh.num_tets())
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
        .collect()
}

/// Node positions after displacement u (full DOF vector).
pub fn deformed_positions(mesh: &TetMesh, u: &[f64]) -> Vec<Vector3<f64>> {
    mesh.vertices
        .iter()
        .enumerate()
        .map(|(v, x)| x + Vector3::new(u[3 * v], u[3 * v + 1], u[3 * v + 2]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::{ElasticityTensor, Lame};

    /// The table holds each law once, bit for bit (0.0 and -0.0 apart),
    /// and every tet reads its own law back.
    #[test]
    fn the_law_table_keeps_every_tets_law() {
        let iso = |lambda: f64, mu: f64| StvkLaw::Isotropic(Lame { lambda, mu });
        let aniso = StvkLaw::Anisotropic(ElasticityTensor(nalgebra::Matrix6::identity()));
        let laws = vec![
            iso(1.0, 2.0),
            iso(1.0, 2.0),
            aniso,
            iso(3.0, 4.0),
            iso(1.0, 2.0),
            iso(0.0, 1.0),
            iso(-0.0, 1.0),
            aniso,
        ];
        let (table, law_of) = law_table(&laws);
        assert_eq!(table.len(), 5);
        assert_eq!(law_of, vec![0, 0, 1, 2, 0, 3, 4, 1]);
        for (t, law) in laws.iter().enumerate() {
            assert_eq!(LawKey::of(&table[law_of[t] as usize]), LawKey::of(law));
        }
    }
}
