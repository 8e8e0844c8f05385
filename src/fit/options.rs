//! What the per-element fit is asked to do. The enums are also the job's
//! wire format (`job` re-exports them: kebab-case names, extend, never
//! rename); the job maps its method onto [`FitOptions`] in one place,
//! `job::Method::fit_options`.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodName {
    /// Modes and modal derivatives (the paper, with DESIGN.md's extensions).
    #[default]
    NonlinearModal,
    /// Modes only.
    LinearModal,
    /// KMOD09 harmonic displacements, exact matching.
    Kharevych,
    /// Volume-weighted average of the fine tensors.
    Average,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Constraint {
    /// C ⪰ ε I with ε relative to the tensor's scale.
    #[default]
    Spd,
    /// The paper's: symmetric, entries >= 0, invertible.
    Paper,
    /// Unconstrained least squares.
    None,
}

/// How the training deformations are weighted in each element's fit.
/// Default `uniform`, by measurement: on bar-swing (sweep of 108 points,
/// README) uniform beat eq. 3 at every grid, mode count and strain-level
/// set, e.g. traj_err 0.51 vs 0.74 and freq_err 6.9 % vs 9.9 % at 3x3x13,
/// 10 modes; eq. 3 puts almost all weight on the first mode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weighting {
    /// Paper eq. 3: λ1/λj for modes, λ1²/(λj λk) for derivatives.
    Paper,
    /// Every deformation alike.
    #[default]
    Uniform,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prior {
    /// The volume-averaged fine tensor (Voigt bound).
    Average,
    /// The element's KMOD09 harmonic tensor where it is bounded by the
    /// Voigt average, else the average.
    #[default]
    Harmonic,
}

/// The fit's options (every field of the job's `method` the fit reads).
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    pub name: MethodName,
    pub constraint: Constraint,
    /// The tensor each local fit is pulled toward.
    pub prior: Prior,
    pub weighting: Weighting,
    /// Strain levels in (0, 1] the training deformations are scaled to.
    pub strain_levels: Vec<f64>,
    /// Modal-derivative pairs whose eq.-3 weight is below this are skipped.
    pub derivative_cutoff: f64,
    /// Weight of KMOD09's harmonic equations relative to the modal samples.
    pub harmonic_weight: f64,
    /// Weight of the pull toward the prior, relative to the mean diagonal
    /// of the element's normal matrix.
    pub tikhonov: f64,
}

impl FitOptions {
    /// Whether the fit reads KMOD09's six harmonic displacements: the
    /// `kharevych` baseline always, the modal methods for their harmonic
    /// prior or equations.
    pub fn needs_harmonic_fields(&self) -> bool {
        match self.name {
            MethodName::Kharevych => true,
            MethodName::Average => false,
            MethodName::NonlinearModal | MethodName::LinearModal => {
                self.prior == Prior::Harmonic || self.harmonic_weight > 0.0
            }
        }
    }
}
