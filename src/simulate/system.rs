//! The simulator of one model and fixed region: everything that is built
//! once per simulation.

use nalgebra::Vector3;

use super::SimError;
use super::psd::projected_stiffness;
use super::settings::SimSettings;
use crate::fem::{CholeskySymbolic, DofMap, FemModel, SparsePattern, SymmetricSparse, element, sym_matvec};
use crate::linalg::dot;

/// The unknowns of a solve: every vertex not in `constrained` (fixed or
/// held vertices, plus vertices no tet references), with its pattern and
/// the symbolic Cholesky analysis of that pattern, computed once.
pub(crate) struct Level {
    pub dofs: DofMap,
    pub pattern: SparsePattern,
    pub symbolic: CholeskySymbolic,
    /// Largest |coordinate| of the rest positions (m): the scale of the
    /// roundoff in forces computed from positions (Newton's residual floor).
    pub extent: f64,
}

impl Level {
    pub fn new(model: &FemModel, constrained: &[usize]) -> Result<Self, SimError> {
        let dofs = DofMap::for_mesh(&model.mesh, constrained);
        if dofs.num_free() == 0 {
            return Err(SimError::Invalid("every vertex is fixed".into()));
        }
        let pattern = model.pattern(&dofs);
        let symbolic = CholeskySymbolic::analyse(&pattern.zeros()).map_err(|e| SimError::Factorization {
            time: 0.0,
            reason: e.to_string(),
        })?;
        let extent = model
            .mesh
            .vertices
            .iter()
            .fold(0.0f64, |m, p| m.max(p.x.abs()).max(p.y.abs()).max(p.z.abs()));
        Ok(Self {
            dofs,
            pattern,
            symbolic,
            extent,
        })
    }

    pub fn free(&self) -> usize {
        self.dofs.num_free()
    }
}

/// A model with its fixed region, ready for static solves and time steps.
pub struct Simulator {
    pub(crate) model: FemModel,
    pub(crate) fixed: Vec<usize>,
    pub(crate) settings: SimSettings,
    pub(crate) level: Level,
    /// Consistent mass on the free DOFs.
    pub(crate) mass: SymmetricSparse,
    /// Full DOF vector of external loads: gravity plus any extra load.
    pub(crate) load: Vec<f64>,
    /// Whether each element's elasticity tensor is PSD (for the PSD test).
    pub(crate) material_psd: Vec<bool>,
}

impl Simulator {
    /// Builds the DOF map (all three DOFs of each fixed vertex removed), the
    /// pattern, the consistent mass, the symbolic analysis and the gravity load.
    pub fn new(model: FemModel, fixed_vertices: &[usize], settings: SimSettings) -> Result<Self, SimError> {
        if !(settings.dt > 0.0 && settings.dt.is_finite()) {
            return Err(SimError::Invalid(format!("time step {} is not positive", settings.dt)));
        }
        if let Some(&v) = fixed_vertices.iter().find(|&&v| v >= model.mesh.num_vertices()) {
            return Err(SimError::Invalid(format!("fixed vertex {v} does not exist")));
        }
        let level = Level::new(&model, fixed_vertices)?;
        let mass = model.mass_matrix(&level.pattern);
        let material_psd = model.laws().map(|l| l.min_eigenvalue() >= 0.0).collect();
        let mut sim = Self {
            load: Vec::new(),
            fixed: fixed_vertices.to_vec(),
            settings,
            level,
            mass,
            material_psd,
            model,
        };
        sim.load = sim.gravity_load();
        Ok(sim)
    }

    pub fn model(&self) -> &FemModel {
        &self.model
    }

    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }

    pub fn fixed_vertices(&self) -> &[usize] {
        &self.fixed
    }

    /// The DOF map of the dynamics (fixed region removed).
    pub fn dofs(&self) -> &DofMap {
        &self.level.dofs
    }

    /// The consistent mass matrix on the free DOFs of `dofs()`.
    pub fn mass(&self) -> &SymmetricSparse {
        &self.mass
    }

    /// The gravity load f_g = M_full g as a full DOF vector. For the
    /// consistent mass (ρV/20)(1 + δ_ab) and a uniform g, M_full g gives every
    /// node of a tet exactly ρV/4 g (Σ_b (1 + δ_ab)/20 = 1/4), so it is
    /// assembled per element that way: consistent and lumped agree exactly.
    pub fn gravity_load(&self) -> Vec<f64> {
        let g = Vector3::from(self.settings.gravity);
        let mut f = vec![0.0; self.model.num_dofs()];
        for (e, tet) in self.model.mesh.tets.iter().enumerate() {
            let w = g * (self.model.densities[e] * self.model.shape[e].volume / 4.0);
            for &v in tet {
                for i in 0..3 {
                    f[3 * v + i] += w[i];
                }
            }
        }
        f
    }

    /// The external load (full DOF vector): gravity plus `extra`.
    pub fn external_load(&self) -> &[f64] {
        &self.load
    }

    /// Adds a constant load (full DOF vector, N) to gravity, e.g. a tip load.
    pub fn set_extra_load(&mut self, extra: &[f64]) -> Result<(), SimError> {
        if extra.len() != self.model.num_dofs() || extra.iter().any(|x| !x.is_finite()) {
            return Err(SimError::Invalid("extra load must be a finite full DOF vector".into()));
        }
        self.load = self.gravity_load();
        for (l, x) in self.load.iter_mut().zip(extra) {
            *l += x;
        }
        Ok(())
    }

    /// Kinetic energy ½ vᵀ M v (v full; fixed DOFs carry no velocity).
    pub fn kinetic_energy(&self, v: &[f64]) -> f64 {
        let vf = self.level.dofs.restrict(v);
        let mut mv = vec![0.0; vf.len()];
        sym_matvec(&self.mass, &vf, &mut mv);
        0.5 * dot(&vf, &mv)
    }

    /// Total mechanical energy ½ vᵀMv + W(u) − f_extᵀu (free DOFs' load work).
    pub fn total_energy(&self, u: &[f64], v: &[f64]) -> f64 {
        let work: f64 = (0..self.level.free())
            .map(|k| {
                let i = self.level.dofs.full_index(k);
                self.load[i] * u[i]
            })
            .sum();
        self.kinetic_energy(v) + self.model.energy(u) - work
    }

    /// Tangent stiffness at `u` on `level`'s pattern, optionally with every
    /// element's stiffness projected onto the PSD cone.
    pub(crate) fn stiffness_into(&self, level: &Level, u: &[f64], project: bool, out: &mut SymmetricSparse) {
        let m = &self.model;
        if project {
            level.pattern.assemble_into(out, |e| {
                projected_stiffness(
                    &m.shape[e],
                    m.law(e),
                    self.material_psd[e],
                    &element::gather(u, &m.mesh.tets[e]),
                )
            });
        } else {
            m.tangent_stiffness_into(&level.pattern, u, out);
        }
    }
}
