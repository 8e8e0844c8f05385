//! The correction's residuals and their Jacobian: the coarse spectrum
//! MAC-paired to the fine modes, the eigenvalue and Rayleigh-quotient rows,
//! the unit-gravity rows; each row a bilinear form of two coarse fields, so
//! its derivative is one per element.

use nalgebra::{DMatrix, Matrix6, Vector6};
use rayon::prelude::*;

use super::super::coarse_spectrum::{
    CoarseSpectrum, CoarseSystem, canonical_cluster, element_strains, mac, pair_by_mac, stiffness_form,
};
use super::{
    CorrectionBasis, CorrectionError, CorrectionOptions, CorrectionProblem, REPORT_TOL, SampledGravity, TRIAL_TOL,
    coords, unknowns,
};

/// A residual that is a bilinear form of two coarse fields:
/// r = scale · aᵀ K b + const, so dr/dX_p = scale · V_p sym((S ê_a)(S ê_b)ᵀ).
pub(super) struct BilinearRow {
    pub(super) a: usize,
    pub(super) b: usize,
    pub(super) scale: f64,
}

/// One evaluation: the residuals, the objective's parts, and what the
/// Jacobian is made of (it is built only for accepted points, [`jacobian_transposed`]).
pub(super) struct Evaluation {
    pub(super) residuals: Vec<f64>,
    /// Full-DOF coarse fields the rows refer to.
    pub(super) fields: Vec<Vec<f64>>,
    pub(super) rows: Vec<BilinearRow>,
    pub(super) frequency_error: Vec<f64>,
    pub(super) mac: Vec<f64>,
    pub(super) shape_error: Vec<f64>,
    pub(super) compliance_error: Vec<f64>,
    /// RMS over the three load combinations of the response rows' gaps
    /// (unweighted), when the rows are on.
    pub(super) response_error: Option<f64>,
    /// Per fine mode, the index of the coarse mode its rows use.
    pub(super) partners: Vec<usize>,
    /// The same point with the MAC pairing of its own spectrum, where the
    /// rows above use partners held from another point (see [`evaluate`]).
    pub(super) repaired: Option<Box<Evaluation>>,
}

impl Evaluation {
    /// Per fine mode, its partner where the pair is under `WEAK_MAC` (what
    /// the trial steps from this point hold, see [`evaluate`]).
    pub(super) fn weak_partners(&self) -> Vec<Option<usize>> {
        self.partners
            .iter()
            .zip(&self.mac)
            .map(|(&j, &m)| (m < WEAK_MAC).then_some(j))
            .collect()
    }
}

/// The residuals being built, with the fields their rows refer to.
#[derive(Default)]
struct Rows {
    residuals: Vec<f64>,
    fields: Vec<Vec<f64>>,
    rows: Vec<BilinearRow>,
}

impl Rows {
    /// Adds a field; returns its index.
    fn field(&mut self, u: &[f64]) -> usize {
        self.fields.push(u.to_vec());
        self.fields.len() - 1
    }
}

/// The coarse spectrum at `tensors` with the fine modes MAC-paired to it:
/// the spectrum, the targets (fine cluster means), the sampled fine modes in
/// canonical form with their M-products, and per fine mode its partner and MAC.
struct Paired {
    spectrum: CoarseSpectrum,
    target: Vec<f64>,
    sampled: Vec<Vec<f64>>,
    sampled_mass: Vec<Vec<f64>>,
    /// MAC of every fine mode (rows) with every coarse mode.
    macs: Vec<Vec<f64>>,
    pairs: Vec<(usize, f64)>,
}

fn paired_spectrum(
    problem: &CorrectionProblem,
    system: &CoarseSystem,
    tensors: &[Matrix6<f64>],
    count: usize,
    tol: f64,
) -> Result<Paired, CorrectionError> {
    let n_train = problem.sampled_modes.len();
    let nf = problem.frequency_modes;
    let spectrum = system.spectrum(tensors, count, tol)?;
    if spectrum.eigenvalues.len() < nf {
        return Err(CorrectionError::Invalid(format!(
            "the coarse model has {} modes, fewer than the {nf} to match",
            spectrum.eigenvalues.len()
        )));
    }
    let tets = &problem.mesh.tets;
    // Fine targets: cluster means, and the sampled modes in canonical form.
    let mut target = problem.fine_eigenvalues.to_vec();
    let mut sampled = Vec::with_capacity(n_train);
    for range in crate::modal::cluster_ranges(problem.fine_eigenvalues) {
        let mean = problem.fine_eigenvalues[range.clone()].iter().sum::<f64>() / range.len() as f64;
        target[range.clone()].iter_mut().for_each(|t| *t = mean);
        let admissible: Vec<Vec<f64>> = problem.sampled_modes[range]
            .iter()
            .map(|u| spectrum.admissible(u))
            .collect();
        sampled.extend(canonical_cluster(&spectrum, problem.shape, tets, tensors, &admissible));
    }
    let sampled_mass: Vec<Vec<f64>> = sampled.iter().map(|u| spectrum.mass_times(u)).collect();
    let coarse_mass: Vec<Vec<f64>> = spectrum.modes.iter().map(|u| spectrum.mass_times(u)).collect();
    let macs: Vec<Vec<f64>> = (0..nf)
        .map(|i| {
            (0..spectrum.modes.len())
                .map(|j| {
                    mac(
                        &spectrum,
                        &sampled[i],
                        &sampled_mass[i],
                        &spectrum.modes[j],
                        &coarse_mass[j],
                    )
                })
                .collect()
        })
        .collect();
    let pairs = pair_by_mac(&macs);
    Ok(Paired {
        spectrum,
        target,
        sampled,
        sampled_mass,
        macs,
        pairs,
    })
}

/// A pair under this MAC does not say which coarse mode has the fine
/// mode's shape (the validation's `RELIABLE_MAC`, the same 0.5).
pub(super) const WEAK_MAC: f64 = 0.5;

/// Coarse modes the report's evaluations pair against: the fine modes may
/// pair with coarse modes far above their index before the correction.
fn report_count(n_train: usize) -> usize {
    2 * n_train + 4
}

/// ... and the trial evaluations first (the Lanczos run's cost grows with
/// the count): enough once the pairing is near the diagonal, and redone
/// with `report_count` when a fine mode pairs with one of the two highest
/// or under MAC 0.5.
fn trial_count(n_train: usize) -> usize {
    n_train + 6
}

/// The residuals at `tensors` and what their Jacobian is made of: the
/// coarse spectrum MAC-paired to the fine modes (at the trial or the
/// report's tolerance and mode count), the spectral rows, the gravity rows.
///
/// `held`: per fine mode, a coarse mode to keep as its partner (the
/// current point's weak pairs, for its trial steps), or None to pair it by
/// MAC. The MAC pairing is piecewise constant in the tensors. Where a pair
/// is good it follows its mode's shape across eigenvalue crossings, which
/// is what keeps its row smooth; but where fine modes that no coarse mode
/// resembles well share a few coarse modes of similar low MACs, which takes
/// which flips with any small step, each flip moves an eigenvalue row by
/// the gap between the partners, the objective jumps and the
/// Levenberg–Marquardt step stalls on the jump (soft inclusions,
/// `inclusions/seed=55/contrast=0.001/fraction=0.25`: fine modes 8-10 on
/// coarse modes 11-13 at MAC 0.2-0.6 in every permutation; the correction
/// stopped on the plateau at objective 0.13, freq_err max 11.6 %). With the
/// weak pairs held, a trial is judged on the rows of the point it left;
/// the trial's own MAC pairing comes along in `repaired`, and an accepted
/// step goes on from that. Where nothing is held or the pairing is the
/// same, nothing changes (`repaired` is None).
pub(super) fn evaluate(
    problem: &CorrectionProblem,
    system: &CoarseSystem,
    tensors: &[Matrix6<f64>],
    options: &CorrectionOptions,
    trial: bool,
    held: Option<&[Option<usize>]>,
) -> Result<Evaluation, CorrectionError> {
    let n_train = problem.frequency_modes;
    let mut paired = if trial {
        paired_spectrum(problem, system, tensors, trial_count(n_train), TRIAL_TOL)?
    } else {
        paired_spectrum(problem, system, tensors, report_count(n_train), REPORT_TOL)?
    };
    let computed = paired.spectrum.modes.len();
    let unreliable = paired
        .pairs
        .iter()
        .copied()
        .chain(held.unwrap_or_default().iter().flatten().map(|&j| (j, 1.0)))
        .any(|(j, m)| j.saturating_add(2) >= computed || m < WEAK_MAC);
    if trial && unreliable {
        paired = paired_spectrum(problem, system, tensors, report_count(n_train), TRIAL_TOL)?;
    }
    let greedy = paired.pairs.clone();
    let own = rows_for(problem, &paired, &greedy, tensors, options)?;
    let computed = paired.spectrum.modes.len();
    match held {
        Some(h) if h.len() == n_train && h.iter().flatten().all(|&j| j < computed) => {
            let pairs = pair_holding(&paired.macs, h);
            if pairs.iter().map(|p| p.0).eq(own.partners.iter().copied()) {
                return Ok(own);
            }
            let mut eval = rows_for(problem, &paired, &pairs, tensors, options)?;
            eval.repaired = Some(Box::new(own));
            Ok(eval)
        }
        _ => Ok(own),
    }
}

/// The MAC pairing with the `held` partners fixed first (each with its
/// MAC), the other fine modes paired by MAC among the coarse modes left.
fn pair_holding(macs: &[Vec<f64>], held: &[Option<usize>]) -> Vec<(usize, f64)> {
    let taken: Vec<usize> = held.iter().flatten().copied().collect();
    let forced: Vec<Vec<f64>> = macs
        .iter()
        .zip(held)
        .map(|(row, h)| {
            (0..row.len())
                .map(|j| match h {
                    // above every MAC, so the greedy pairing takes it first
                    Some(k) if *k == j => 2.0,
                    Some(_) => -1.0,
                    None if taken.contains(&j) => -1.0,
                    None => row[j],
                })
                .collect()
        })
        .collect();
    pair_by_mac(&forced)
        .into_iter()
        .enumerate()
        .map(|(i, (j, _))| (j, macs[i][j]))
        .collect()
}

/// The rows of `paired` with the fine modes on the coarse modes `pairs`.
fn rows_for(
    problem: &CorrectionProblem,
    paired: &Paired,
    pairs: &[(usize, f64)],
    tensors: &[Matrix6<f64>],
    options: &CorrectionOptions,
) -> Result<Evaluation, CorrectionError> {
    let gravity = problem
        .gravity
        .filter(|_| options.static_weight > 0.0 && paired.spectrum.rigid.is_empty());
    let mut out = Rows::default();
    let (frequency_error, mac, shape_error) =
        spectral_rows(problem, paired, pairs, tensors, options.shape_weight, &mut out);
    let (compliance_error, response_error) = match gravity {
        Some(gravity) => gravity_rows(
            problem,
            paired,
            tensors,
            gravity,
            (options.static_weight, options.response_weight),
            &mut out,
        )?,
        None => (Vec::new(), None),
    };
    Ok(Evaluation {
        residuals: out.residuals,
        fields: out.fields,
        rows: out.rows,
        frequency_error,
        mac,
        shape_error,
        compliance_error,
        response_error,
        partners: pairs.iter().map(|&(j, _)| j).collect(),
        repaired: None,
    })
}

/// The eigenvalue rows (λ_c/λ_f − 1 of each fine mode's MAC partner) and,
/// with a shape weight, the Rayleigh-quotient rows of the sampled fine
/// modes; returns the frequency errors, MACs and shape errors reported.
fn spectral_rows(
    problem: &CorrectionProblem,
    paired: &Paired,
    pairs: &[(usize, f64)],
    tensors: &[Matrix6<f64>],
    shape_weight: f64,
    out: &mut Rows,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n_train = problem.sampled_modes.len();
    let tets = &problem.mesh.tets;
    let Paired {
        spectrum,
        target,
        sampled,
        sampled_mass,
        ..
    } = paired;
    let mut frequency_error = Vec::with_capacity(n_train);
    let mut mac_after = Vec::with_capacity(n_train);
    for (i, &(j, m)) in pairs.iter().enumerate() {
        let lambda = spectrum.eigenvalues[j];
        out.residuals.push(lambda / target[i] - 1.0);
        let a = out.field(&spectrum.modes[j]);
        out.rows.push(BilinearRow {
            a,
            b: a,
            scale: 1.0 / target[i],
        });
        frequency_error.push(((lambda / target[i]).max(0.0).sqrt() - 1.0).abs());
        mac_after.push(m);
    }
    let sampled_strains: Vec<Vec<Vector6<f64>>> = sampled
        .par_iter()
        .map(|u| element_strains(problem.shape, tets, u))
        .collect();
    let mut shape_error = Vec::with_capacity(n_train);
    for i in 0..n_train {
        let mm = super::super::coarse_spectrum::dot(&spectrum.system.dofs.restrict(&sampled[i]), &sampled_mass[i]);
        let rq = stiffness_form(problem.shape, tensors, &sampled_strains[i]) / mm;
        shape_error.push((rq / target[i] - 1.0).abs());
        if shape_weight > 0.0 {
            let w = shape_weight.sqrt();
            out.residuals.push(w * (rq / target[i] - 1.0));
            let a = out.field(&sampled[i]);
            out.rows.push(BilinearRow {
                a,
                b: a,
                scale: w / (mm * target[i]),
            });
        }
    }
    (frequency_error, mac_after, shape_error)
}

/// Unit gravity in every direction, frame-independently: with the fine
/// compliance G_f and W = G_f^-½, the coarse compliance W G_c W (G_c =
/// Fᵀ K⁻¹ F, dG_c = −Uᵀ dK U) and the energy W Ũᵀ K Ũ W of the sampled
/// fine responses must both be I; they are when the coarse response is
/// the fine one. Residuals: the 6 coordinates of each symmetric matrix
/// minus I (off-diagonals times √2), so their norm does not depend on
/// the axes.
fn gravity_rows(
    problem: &CorrectionProblem,
    paired: &Paired,
    tensors: &[Matrix6<f64>],
    gravity: &SampledGravity,
    (static_weight, response_weight): (f64, f64),
    out: &mut Rows,
) -> Result<(Vec<f64>, Option<f64>), CorrectionError> {
    let spectrum = &paired.spectrum;
    let tets = &problem.mesh.tets;
    let solved;
    let factor = match &spectrum.stiffness_factor {
        Some(f) => f,
        None => {
            solved = spectrum
                .system
                .factor_shifted(0.0)
                .map_err(|e| CorrectionError::Invalid(format!("coarse stiffness is not positive definite: {e}")))?;
            &solved
        }
    };
    let w_root = static_weight.sqrt();
    let gf = (gravity.compliance + gravity.compliance.transpose()) * 0.5;
    let eig = nalgebra::SymmetricEigen::new(gf);
    if eig.eigenvalues.min() <= 0.0 {
        return Err(CorrectionError::Invalid(
            "fine gravity compliance is not positive definite".into(),
        ));
    }
    let w = eig.eigenvectors
        * nalgebra::Matrix3::from_diagonal(&eig.eigenvalues.map(|l| 1.0 / l.sqrt()))
        * eig.eigenvectors.transpose();
    let n_free = spectrum.system.dofs.num_free();
    let combine = |fields: &[Vec<f64>]| -> Vec<Vec<f64>> {
        (0..3)
            .map(|i| {
                let mut v = vec![0.0; fields[0].len()];
                for (a, f) in fields.iter().enumerate() {
                    v.iter_mut().zip(f).for_each(|(vi, fi)| *vi += w[(i, a)] * fi);
                }
                v
            })
            .collect()
    };
    // coarse responses to the combined loads W-combinations of M g_a
    let loads: Vec<Vec<f64>> = (0..3)
        .map(|a| {
            let mut g = vec![0.0; spectrum.system.model.num_dofs()];
            g.iter_mut().skip(a).step_by(3).for_each(|x| *x = 1.0);
            spectrum.mass_times(&g)
        })
        .collect();
    let mut block: Vec<f64> = loads.iter().flatten().copied().collect();
    factor.solve_block_in_place(&mut block, 3);
    let responses: Vec<Vec<f64>> = block.chunks(n_free).map(|u| spectrum.system.dofs.extend(u)).collect();
    let gc = nalgebra::Matrix3::from_fn(|a, b| {
        super::super::coarse_spectrum::dot(&loads[a], &spectrum.system.dofs.restrict(&responses[b]))
    });
    let ubar = combine(&responses);
    let sampled: Vec<Vec<f64>> = gravity
        .sampled
        .iter()
        .map(|u| spectrum.system.dofs.extend(&spectrum.system.dofs.restrict(u)))
        .collect();
    let sbar = combine(&sampled);
    let strains: Vec<Vec<Vector6<f64>>> = sbar.iter().map(|u| element_strains(problem.shape, tets, u)).collect();
    let energy = nalgebra::Matrix3::from_fn(|i, j| {
        problem
            .shape
            .iter()
            .zip(tensors)
            .enumerate()
            .map(|(p, (sg, c))| sg.volume * strains[i][p].dot(&(c * strains[j][p])))
            .sum::<f64>()
    });
    let relative = w * gc * w;
    let ubar_at: Vec<usize> = ubar.iter().map(|u| out.field(u)).collect();
    let sbar_at: Vec<usize> = sbar.iter().map(|u| out.field(u)).collect();
    for (matrix, at, sign) in [(relative, &ubar_at, -1.0), (energy, &sbar_at, 1.0)] {
        for i in 0..3 {
            for j in i..3 {
                let f = if i == j { 1.0 } else { std::f64::consts::SQRT_2 };
                let target = if i == j { 1.0 } else { 0.0 };
                out.residuals.push(w_root * f * (matrix[(i, j)] - target));
                out.rows.push(BilinearRow {
                    a: at[i],
                    b: at[j],
                    scale: sign * w_root * f,
                });
            }
        }
    }
    let response_error = (response_weight > 0.0)
        .then(|| response_rows(spectrum, factor, &gravity.projections, &responses, response_weight, out))
        .flatten();
    // reported: |gᵀG_c g / gᵀG_f g − 1| along x, y, z
    let compliance_error = (0..3).map(|a| (gc[(a, a)] / gf[(a, a)] - 1.0).abs()).collect();
    Ok((compliance_error, response_error))
}

/// Where the coarse responses go: r_ik = q_kᵀ ũ_i − φ_kᵀ M_f u_i for the
/// fine modes φ_k (q_k = Pᵀ M_f φ_k, [`super::ModeProjections`]) and
/// three combinations of the unit-gravity loads whose fine responses u_i
/// are M_f-orthonormal (ũ_i the coarse responses to the same loads). The
/// compliance and energy rows match scalars of each load pair, which a
/// response that goes the wrong way can still satisfy: on a homogeneous
/// bar the correction unlocks the coarse tets' bending with a pattern of
/// tensors that also bends the bar under an axial load (README). Projected
/// on the fine modes, that sideways part is a row of its own, relative to
/// the size of the fine response to the same load. Everything is taken on
/// the fine mesh: the first version sampled the fine responses and modes
/// at the coarse vertices, where an embedded grid's outside vertices carry
/// extrapolated values that no coarse model reproduces (they cost the
/// embedded dragon its frequencies). The orthonormal combinations (V =
/// H^-½, H the responses' mass Gram) and the fine modes as they are keep
/// the sum of squares unchanged when a rotated frame mixes the loads or a
/// solver mixes a degenerate cluster. Derivative by the adjoint: d(q_kᵀũ)
/// = −λ_kᵀ dK ũ with λ_k = K⁻¹ q_k, one block solve for all modes.
fn response_rows(
    spectrum: &CoarseSpectrum,
    factor: &crate::fem::SparseCholesky,
    projections: &super::ModeProjections,
    coarse_responses: &[Vec<f64>],
    weight: f64,
    out: &mut Rows,
) -> Option<f64> {
    use super::super::coarse_spectrum::dot;
    let dofs = &spectrum.system.dofs;
    let n_free = dofs.num_free();
    let gram = projections.gram;
    let eig = nalgebra::SymmetricEigen::new((gram + gram.transpose()) * 0.5);
    if !(eig.eigenvalues.min() > 0.0) || projections.mode_loads.is_empty() {
        return None; // the fine responses span fewer than three directions
    }
    let v = eig.eigenvectors
        * nalgebra::Matrix3::from_diagonal(&eig.eigenvalues.map(|l| 1.0 / l.sqrt()))
        * eig.eigenvectors.transpose();
    let modes = projections.mode_loads.len();
    let loads: Vec<Vec<f64>> = projections.mode_loads.iter().map(|q| dofs.restrict(q)).collect();
    let mut block: Vec<f64> = loads.iter().flatten().copied().collect();
    factor.solve_block_in_place(&mut block, modes);
    let adjoint_at: Vec<usize> = block.chunks(n_free).map(|l| out.field(&dofs.extend(l))).collect();
    let root = weight.sqrt();
    let mut squares = 0.0;
    for i in 0..3 {
        // the i-th M_f-orthonormal combination of the three loads
        let mut coarse_full = vec![0.0; coarse_responses[0].len()];
        for (a, u) in coarse_responses.iter().enumerate() {
            coarse_full.iter_mut().zip(u).for_each(|(m, x)| *m += v[(a, i)] * x);
        }
        let coarse = dofs.restrict(&coarse_full);
        let coarse_at = out.field(&coarse_full);
        for k in 0..modes {
            let fine: f64 = (0..3).map(|a| v[(a, i)] * projections.fine[k][a]).sum();
            let gap = dot(&loads[k], &coarse) - fine;
            squares += gap * gap;
            out.residuals.push(root * gap);
            out.rows.push(BilinearRow {
                a: adjoint_at[k],
                b: coarse_at,
                scale: -root,
            });
        }
    }
    Some((squares / 3.0).sqrt())
}

/// The transposed Jacobian of `eval`'s residuals (rows: element-major
/// unknowns, columns: residuals) at the tensors with square roots `roots`.
pub(super) fn jacobian_transposed(
    problem: &CorrectionProblem,
    eval: &Evaluation,
    roots: &[Matrix6<f64>],
    basis: CorrectionBasis,
) -> DMatrix<f64> {
    let k = unknowns(basis);
    let ne = roots.len();
    // S ê of every field in every element
    let rooted: Vec<Vec<Vector6<f64>>> = eval
        .fields
        .par_iter()
        .map(|u| {
            element_strains(problem.shape, &problem.mesh.tets, u)
                .into_iter()
                .zip(roots)
                .map(|(e, s)| s * e)
                .collect()
        })
        .collect();
    let columns: Vec<Vec<f64>> = eval
        .rows
        .par_iter()
        .map(|row| {
            let mut column = vec![0.0; ne * k];
            for p in 0..ne {
                let (ga, gb) = (rooted[row.a][p], rooted[row.b][p]);
                let c = coords(basis, &((ga * gb.transpose() + gb * ga.transpose()) * 0.5));
                let scale = problem.shape[p].volume * row.scale;
                for (i, v) in c.into_iter().enumerate() {
                    column[p * k + i] = v * scale;
                }
            }
            column
        })
        .collect();
    DMatrix::from_iterator(ne * k, eval.rows.len(), columns.into_iter().flatten())
}
