//! Conjugate gradients on the complement of a singular stiffness' null
//! space (the free body's rigid motions), preconditioned by a
//! factorisation of a definite regularisation of it: the harmonic fields
//! and the derivatives of a free body.
//!
//! Several right-hand sides run side by side ([`solve_projected_block`]):
//! each keeps its own iteration (the same steps, scalars and stopping
//! rule as alone), but the preconditioner is applied to all of them in one
//! block solve. A fine factor's solve streams the whole factor however
//! many columns it carries (at 104k fine tets a block of 4 costs 2.3x a
//! single solve, not 4x), and the solves are most of a CG iteration.

use super::analysis::ModalError;
use super::free_body::{RigidMass, Stiffness};
use crate::fem::BlockSolve;
use crate::linalg::{dot, norm};

/// Relative residual a projected CG stops at.
const SOLVE_TOL: f64 = 1e-11;
const MAX_PCG_ITERATIONS: usize = 500;

/// When a projected CG ([`solve_projected`]) may stop before its
/// tolerance: its residual has not halved in `window` iterations (it sits
/// on its roundoff floor) and its least is at most `below` (relative), so
/// the stop never leaves a residual a caller would refuse.
#[derive(Clone, Copy, Debug)]
pub struct Stall {
    pub window: usize,
    pub below: f64,
}

/// Solves K0 x = b for a singular K0 (`stiffness`) with null space
/// `rigid` (M-orthonormal free-DOF vectors): b is first projected onto
/// range(K0), the solution is M-orthogonal to the null space. Conjugate
/// gradients preconditioned by `factor` = (K0 − σM)⁻¹, σ < 0 (or another
/// definite regularisation of K0). Returns x and ‖K0 x − Pᵀb‖ / ‖Pᵀb‖;
/// `cancelled` is polled at every iteration (`ModalError::Cancelled`).
/// With a `stall` rule it also stops early ([`Stall`]) and then returns
/// the iterate of the least residual.
pub fn solve_projected<S: Stiffness + ?Sized>(
    stiffness: &S,
    mass: RigidMass<'_>,
    factor: &dyn BlockSolve,
    rigid: &[Vec<f64>],
    b: &[f64],
    stall: Option<Stall>,
    cancelled: &dyn Fn() -> bool,
) -> Result<(Vec<f64>, f64), ModalError> {
    let mut out = solve_projected_block(stiffness, mass, factor, rigid, vec![b.to_vec()], stall, cancelled)?;
    Ok(out.pop().expect("one right-hand side, one solution"))
}

/// [`solve_projected`] for each of `rhs`, side by side: one block solve
/// of the preconditioner per iteration for the columns still running.
/// A column's iterates are those it would have alone but for the block
/// solve's roundoff; `cancelled` is polled once an iteration.
pub fn solve_projected_block<S: Stiffness + ?Sized>(
    stiffness: &S,
    mass: RigidMass<'_>,
    factor: &dyn BlockSolve,
    rigid: &[Vec<f64>],
    rhs: Vec<Vec<f64>>,
    stall: Option<Stall>,
    cancelled: &dyn Fn() -> bool,
) -> Result<Vec<(Vec<f64>, f64)>, ModalError> {
    let n = factor.dim();
    // each right-hand side projected in its own storage (at 1M fine tets a
    // vector is 4 MiB and the harmonic fields' six run beside the factor)
    let mut columns: Vec<Column> = rhs
        .into_iter()
        .map(|mut b| {
            project_rhs(mass, rigid, &mut b);
            Column::new(b)
        })
        .collect();
    // z = P A⁻¹ r for every running column, in one block solve, then
    // p = z + β p (β = 0 on the first pass); z lives in the block alone
    let mut first = true;
    let mut precondition = |columns: &mut [Column]| {
        let running: Vec<usize> = (0..columns.len()).filter(|&c| columns[c].running).collect();
        if running.is_empty() {
            return;
        }
        let mut block: Vec<f64> = running.iter().flat_map(|&c| columns[c].r.iter().copied()).collect();
        factor.solve_block_in_place(&mut block, running.len());
        for (&c, z) in running.iter().zip(block.chunks_mut(n)) {
            project_solution(mass, rigid, z);
            let column = &mut columns[c];
            let rz = dot(&column.r, z);
            if first {
                column.p = z.to_vec();
            } else {
                let beta = rz / column.rz;
                column
                    .p
                    .iter_mut()
                    .zip(z.iter())
                    .for_each(|(pi, zi)| *pi = zi + beta * *pi);
            }
            column.rz = rz;
        }
        first = false;
    };
    precondition(&mut columns);
    let mut kp = vec![0.0; n];
    for _ in 0..MAX_PCG_ITERATIONS {
        if !columns.iter().any(|c| c.running) {
            break;
        }
        if cancelled() {
            return Err(ModalError::Cancelled);
        }
        for column in columns.iter_mut().filter(|c| c.running) {
            stiffness.apply(&column.p, &mut kp);
            column.step(&kp, stall);
        }
        precondition(&mut columns);
    }
    drop(kp);
    Ok(columns
        .into_iter()
        .map(|mut column| {
            if column.bnorm == 0.0 {
                return (vec![0.0; n], 0.0);
            }
            if column.least < norm(&column.r) {
                column.x = std::mem::take(&mut column.least_x);
            }
            drop(std::mem::take(&mut column.r));
            drop(std::mem::take(&mut column.p));
            project_solution(mass, rigid, &mut column.x);
            let res = residual(stiffness, &column.x, &column.b);
            (column.x, res)
        })
        .collect())
}

/// One right-hand side's conjugate-gradient state.
struct Column {
    b: Vec<f64>,
    bnorm: f64,
    x: Vec<f64>,
    r: Vec<f64>,
    p: Vec<f64>,
    rz: f64,
    /// The least residual so far and its iterate (with a stall rule).
    least: f64,
    least_x: Vec<f64>,
    /// The residual at the last halving and the iterations since.
    mark: f64,
    since: usize,
    running: bool,
}

impl Column {
    fn new(b: Vec<f64>) -> Self {
        let n = b.len();
        let bnorm = norm(&b);
        Self {
            r: b.clone(),
            b,
            bnorm,
            x: vec![0.0; n],
            p: Vec::new(),
            rz: 0.0,
            least: f64::INFINITY,
            least_x: Vec::new(),
            mark: f64::INFINITY,
            since: 0,
            running: bnorm != 0.0,
        }
    }

    /// x += α p, r −= α K p, then whether to stop (tolerance, a
    /// breakdown, or the stall rule).
    fn step(&mut self, kp: &[f64], stall: Option<Stall>) {
        let pkp = dot(&self.p, kp);
        if !(pkp > 0.0) {
            self.running = false;
            return;
        }
        let alpha = self.rz / pkp;
        self.x.iter_mut().zip(&self.p).for_each(|(xi, pi)| *xi += alpha * pi);
        self.r.iter_mut().zip(kp).for_each(|(ri, ki)| *ri -= alpha * ki);
        let rnorm = norm(&self.r);
        if rnorm <= SOLVE_TOL * self.bnorm {
            self.least = f64::INFINITY;
            self.running = false;
            return;
        }
        if let Some(rule) = stall {
            if rnorm < self.least {
                self.least = rnorm;
                self.least_x.clone_from(&self.x);
            }
            if rnorm <= 0.5 * self.mark {
                (self.mark, self.since) = (rnorm, 0);
            } else {
                self.since += 1;
                if self.since >= rule.window && self.least <= rule.below * self.bnorm {
                    self.running = false;
                }
            }
        }
    }
}

/// ‖K0 x − b‖ / ‖b‖.
pub(super) fn residual<S: Stiffness + ?Sized>(stiffness: &S, x: &[f64], b: &[f64]) -> f64 {
    let mut kx = vec![0.0; x.len()];
    stiffness.apply(x, &mut kx);
    let r: Vec<f64> = kx.iter().zip(b).map(|(a, b)| a - b).collect();
    norm(&r) / norm(b).max(f64::MIN_POSITIVE)
}

/// b − M R Rᵀ b, in place: removes the components K0 x = b cannot
/// balance. Every coefficient is taken of the b given (as a copy's
/// projection would), not of the partly projected one.
fn project_rhs(mass: RigidMass<'_>, rigid: &[Vec<f64>], b: &mut [f64]) {
    let coeffs: Vec<f64> = rigid.iter().map(|r| dot(r, b)).collect();
    for (k, (r, c)) in rigid.iter().zip(coeffs).enumerate() {
        let mr = mass.times_rigid(k, r);
        b.iter_mut().zip(&mr).for_each(|(o, m)| *o -= c * m);
    }
}

/// x − R Rᵀ M x: the M-orthogonal projection off the rigid motions.
fn project_solution(mass: RigidMass<'_>, rigid: &[Vec<f64>], x: &mut [f64]) {
    let coeffs = mass.rigid_coefficients(rigid, x);
    for (r, c) in rigid.iter().zip(coeffs) {
        x.iter_mut().zip(r).for_each(|(xi, ri)| *xi -= c * ri);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fem::FemModel;
    use crate::material::{IsotropicMaterial, StvkLaw};
    use crate::mesh::{BoundingBox, grid};
    use crate::modal::FreeBody;
    use nalgebra::Vector3;

    /// A free 3x3x8 bar of layers at contrast 100.
    fn layered_bar() -> FemModel {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(0.03, 0.03, 0.08),
        };
        let mesh = grid(&bbox, [3, 3, 8]);
        let laws = (0..mesh.num_tets())
            .map(|q| {
                let z = mesh.tets[q].iter().map(|&v| mesh.vertices[v].z).sum::<f64>() / 4.0;
                let youngs_modulus = if ((z / 0.01) as usize).is_multiple_of(2) {
                    1e6
                } else {
                    1e8
                };
                let mat = IsotropicMaterial {
                    youngs_modulus,
                    poisson_ratio: 0.3,
                    density: 1000.0,
                };
                StvkLaw::Isotropic(mat.lame())
            })
            .collect();
        let densities = vec![1000.0; mesh.num_tets()];
        FemModel::new(mesh, laws, densities).expect("model")
    }

    /// Right-hand sides side by side give each one's own solution (to the
    /// block solve's roundoff), a zero one included, and stop each on its
    /// own rule: the columns' residuals are those of solving alone.
    #[test]
    fn side_by_side_solves_are_each_right_hand_sides_own() {
        let model = layered_bar();
        let (free, factor) = FreeBody::factored(&model, &|| false).expect("factor");
        let n = free.dofs.num_free();
        let rhs: Vec<Vec<f64>> = (0..4)
            .map(|c| {
                if c == 2 {
                    return vec![0.0; n];
                }
                (0..n)
                    .map(|i| (((i + 31 * c) * 7919) % 1000) as f64 / 500.0 - 1.0)
                    .collect()
            })
            .collect();
        let stall = Some(Stall {
            window: 10,
            below: 1e-6,
        });
        let together = solve_projected_block(
            &free.stiffness,
            free.rigid_mass(),
            &factor,
            &free.rigid,
            rhs.clone(),
            stall,
            &|| false,
        )
        .expect("solves");
        assert_eq!(together.len(), rhs.len());
        for (c, (b, (x, residual))) in rhs.iter().zip(&together).enumerate() {
            let (alone, alone_residual) = solve_projected(
                &free.stiffness,
                free.rigid_mass(),
                &factor,
                &free.rigid,
                b,
                stall,
                &|| false,
            )
            .expect("solve");
            if c == 2 {
                assert!(x.iter().all(|&v| v == 0.0) && *residual == 0.0);
                continue;
            }
            assert!(*residual <= 1e-8, "column {c}: residual {residual:e}");
            let size = norm(&alone);
            let off: f64 = x.iter().zip(&alone).map(|(p, q)| (p - q) * (p - q)).sum::<f64>().sqrt();
            assert!(
                off <= 1e-8 * size,
                "column {c}: off its own solution by {:e}",
                off / size
            );
            assert!(
                (residual.log10() - alone_residual.log10()).abs() <= 1.0,
                "column {c}: {residual:e} against {alone_residual:e}"
            );
            // M-orthogonal to the rigid motions, as alone
            let coeffs = free.rigid_mass().rigid_coefficients(&free.rigid, x);
            assert!(coeffs.iter().all(|c| c.abs() <= 1e-10 * size), "rigid part {coeffs:?}");
        }
    }
}
