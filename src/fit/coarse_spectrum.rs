//! The coarse model's linear dynamics for the global correction: its lowest
//! eigenpairs, the fine modes sampled at its nodes (degenerate clusters
//! rotated to a canonical basis), and the per-element small strains that
//! eigenvalue and Rayleigh-quotient derivatives are made of.

use nalgebra::{DMatrix, Matrix6, Vector6};

use crate::fem::{FemModel, SparseCholesky, element, sym_matvec};
use crate::material::{ElasticityTensor, StvkLaw, strain_to_voigt, strain_voigt_to_mandel};
use crate::mesh::{ShapeGradients, TetMesh};
use crate::modal::{FineSystem, ModalError, ModalOptions, modal_basis};

/// The coarse model at one set of tensors.
pub struct CoarseSpectrum {
    pub system: FineSystem,
    /// Ascending elastic eigenvalues and their M-orthonormal full-DOF modes.
    pub eigenvalues: Vec<f64>,
    pub modes: Vec<Vec<f64>>,
    /// Free-DOF rigid motions (M-orthonormal), empty when clamped.
    pub rigid: Vec<Vec<f64>>,
    /// The Cholesky factor of K itself when the modal analysis used no
    /// shift (a clamped model): the static responses reuse it.
    pub stiffness_factor: Option<SparseCholesky>,
}

/// The coarse mesh's DOFs, sparsity pattern, mass matrix and symbolic
/// factorisation: what does not change when only the tensors do (built once
/// per correction, not once per evaluation).
pub struct CoarseSystem {
    template: FineSystem,
}

impl CoarseSystem {
    pub fn new(
        mesh: &TetMesh,
        tensors: &[Matrix6<f64>],
        densities: &[f64],
        fixed: &[usize],
    ) -> Result<Self, ModalError> {
        let model =
            FemModel::new(mesh.clone(), laws(tensors), densities.to_vec()).map_err(|e| ModalError::Invalid {
                stage: "correction",
                reason: e.to_string(),
            })?;
        Ok(Self {
            template: FineSystem::new(model, fixed)?,
        })
    }

    /// The coarse model with Mandel tensors `tensors` and its lowest `count`
    /// elastic modes to relative residual `tol`.
    pub fn spectrum(&self, tensors: &[Matrix6<f64>], count: usize, tol: f64) -> Result<CoarseSpectrum, ModalError> {
        let elements = self.template.model.mesh.num_tets();
        if tensors.len() != elements {
            return Err(ModalError::Invalid {
                stage: "correction",
                reason: format!("{} tensors for {elements} coarse elements", tensors.len()),
            });
        }
        let mut system = self.template.clone();
        system.model.set_laws(&laws(tensors)).map_err(|e| ModalError::Invalid {
            stage: "correction",
            reason: e.to_string(),
        })?;
        system.stiffness = system
            .model
            .tangent_stiffness(&system.pattern, &vec![0.0; system.model.num_dofs()]);
        let available = system.dofs.num_free().saturating_sub(7).max(1);
        let options = ModalOptions {
            modes: count.min(available),
            tol,
        };
        let (basis, factor) = modal_basis(&system, &options)?;
        Ok(CoarseSpectrum {
            system,
            eigenvalues: basis.eigenvalues,
            modes: basis.modes,
            rigid: basis.rigid,
            stiffness_factor: (basis.shift == 0.0).then_some(factor),
        })
    }
}

fn laws(tensors: &[Matrix6<f64>]) -> Vec<StvkLaw> {
    tensors
        .iter()
        .map(|m| StvkLaw::Anisotropic(ElasticityTensor::from_mandel(m)))
        .collect()
}

/// Builds the coarse model with Mandel tensors `tensors` and computes its
/// lowest `count` elastic modes.
#[cfg(test)]
pub fn coarse_spectrum(
    mesh: &TetMesh,
    tensors: &[Matrix6<f64>],
    densities: &[f64],
    fixed: &[usize],
    count: usize,
) -> Result<CoarseSpectrum, ModalError> {
    CoarseSystem::new(mesh, tensors, densities, fixed)?.spectrum(tensors, count, super::correction::REPORT_TOL)
}

/// Mandel small strain sym(∇u) of every coarse element for a full-DOF field.
pub fn element_strains(shape: &[ShapeGradients], tets: &[[usize; 4]], u: &[f64]) -> Vec<Vector6<f64>> {
    shape
        .iter()
        .zip(tets)
        .map(|(sg, tet)| {
            let h = element::displacement_gradient(sg, &element::gather(u, tet));
            strain_voigt_to_mandel(&strain_to_voigt(&((h + h.transpose()) * 0.5)))
        })
        .collect()
}

/// uᵀ K u = Σ_p V_p ê_pᵀ Ĉ_p ê_p (the rest stiffness of StVK is linear
/// elasticity), from the element strains.
pub fn stiffness_form(shape: &[ShapeGradients], tensors: &[Matrix6<f64>], strains: &[Vector6<f64>]) -> f64 {
    shape
        .iter()
        .zip(tensors)
        .zip(strains)
        .map(|((sg, c), e)| sg.volume * e.dot(&(c * e)))
        .sum()
}

pub use crate::linalg::dot;

impl CoarseSpectrum {
    /// M x on the free DOFs of a full-DOF vector (result on free DOFs).
    pub fn mass_times(&self, full: &[f64]) -> Vec<f64> {
        let x = self.system.dofs.restrict(full);
        let mut y = vec![0.0; x.len()];
        sym_matvec(&self.system.mass, &x, &mut y);
        y
    }

    /// A full-DOF field with its fixed DOFs zeroed and its rigid part (in the
    /// coarse mass metric) removed: what the coarse model can represent of it.
    pub fn admissible(&self, full: &[f64]) -> Vec<f64> {
        let mut x = self.system.dofs.restrict(full);
        for r in &self.rigid {
            let mut mr = vec![0.0; r.len()];
            sym_matvec(&self.system.mass, r, &mut mr);
            let c = dot(&x, &mr);
            x.iter_mut().zip(r).for_each(|(xi, ri)| *xi -= c * ri);
        }
        self.system.dofs.extend(&x)
    }
}

/// The sampled fine modes of one cluster rotated to the eigenvectors of the
/// coarse pencil restricted to their span (Ψᵀ K Ψ y = μ Ψᵀ M Ψ y), so the
/// result does not depend on the basis the fine solver returned inside a
/// degenerate eigenspace. Each returned field is M-normalised on the coarse
/// mesh.
pub fn canonical_cluster(
    spectrum: &CoarseSpectrum,
    shape: &[ShapeGradients],
    tets: &[[usize; 4]],
    tensors: &[Matrix6<f64>],
    sampled: &[Vec<f64>],
) -> Vec<Vec<f64>> {
    let m = sampled.len();
    if m == 1 {
        let mm = dot(
            &spectrum.system.dofs.restrict(&sampled[0]),
            &spectrum.mass_times(&sampled[0]),
        );
        let s = if mm > 0.0 { 1.0 / mm.sqrt() } else { 1.0 };
        return vec![sampled[0].iter().map(|x| x * s).collect()];
    }
    let strains: Vec<Vec<Vector6<f64>>> = sampled.iter().map(|u| element_strains(shape, tets, u)).collect();
    let mass: Vec<Vec<f64>> = sampled.iter().map(|u| spectrum.mass_times(u)).collect();
    let restricted: Vec<Vec<f64>> = sampled.iter().map(|u| spectrum.system.dofs.restrict(u)).collect();
    let a = DMatrix::from_fn(m, m, |i, j| {
        shape
            .iter()
            .zip(tensors)
            .enumerate()
            .map(|(p, (sg, c))| sg.volume * strains[i][p].dot(&(c * strains[j][p])))
            .sum::<f64>()
    });
    let b = DMatrix::from_fn(m, m, |i, j| dot(&restricted[i], &mass[j]));
    let b = (&b + b.transpose()) * 0.5;
    let a = (&a + a.transpose()) * 0.5;
    // B = L Lᵀ; L⁻¹ A L⁻ᵀ z = μ z; y = L⁻ᵀ z is B-orthonormal.
    let Some(chol) = b.clone().cholesky() else {
        return sampled.to_vec();
    };
    let l_inv = match chol.l().try_inverse() {
        Some(l) => l,
        None => return sampled.to_vec(),
    };
    let reduced = &l_inv * a * l_inv.transpose();
    let eig = nalgebra::SymmetricEigen::new((&reduced + reduced.transpose()) * 0.5);
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let y = l_inv.transpose() * eig.eigenvectors;
    order
        .iter()
        .map(|&k| {
            let mut v = vec![0.0; sampled[0].len()];
            for (i, s) in sampled.iter().enumerate() {
                let c = y[(i, k)];
                v.iter_mut().zip(s).for_each(|(vi, si)| *vi += c * si);
            }
            v
        })
        .collect()
}

/// Squared MAC of two fields in the coarse mass metric (full-DOF vectors).
pub fn mac(spectrum: &CoarseSpectrum, a: &[f64], ma: &[f64], b: &[f64], mb: &[f64]) -> f64 {
    let (ra, rb) = (spectrum.system.dofs.restrict(a), spectrum.system.dofs.restrict(b));
    let (aa, bb, ab) = (dot(&ra, ma), dot(&rb, mb), dot(&ra, mb));
    if aa > 0.0 && bb > 0.0 { ab * ab / (aa * bb) } else { 0.0 }
}

/// Greedy one-to-one pairing by descending MAC (`mac[i][j]`: fine i, coarse
/// j): per fine mode, its coarse partner and their MAC.
pub fn pair_by_mac(mac: &[Vec<f64>]) -> Vec<(usize, f64)> {
    let nf = mac.len();
    let nc = mac.first().map_or(0, |r| r.len());
    let mut candidates: Vec<(f64, usize, usize)> = (0..nf)
        .flat_map(|i| (0..nc).map(move |j| (i, j)))
        .map(|(i, j)| (mac[i][j], i, j))
        .collect();
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = vec![(usize::MAX, 0.0); nf];
    let mut taken = vec![false; nc];
    for (m, i, j) in candidates {
        if out[i].0 == usize::MAX && !taken[j] {
            out[i] = (j, m);
            taken[j] = true;
        }
    }
    out
}
