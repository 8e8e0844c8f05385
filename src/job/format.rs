//! Serde types of the job JSON, version 1. Every optional field has its
//! default documented here and in README.md.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::region::FixedBox;
use crate::fit::FitOptions;
pub use crate::fit::{Constraint, MethodName, Prior, Weighting};
use crate::formats::MeshFormat;
use crate::material::IsotropicMaterial;
use crate::modal::DEFAULT_MODES;

/// Default strain levels (`method.strain_levels`): each deformation is scaled
/// so that its largest fine-element strain equals each level (DESIGN.md).
pub const DEFAULT_STRAIN_LEVELS: [f64; 3] = [0.01, 0.1, 0.3];

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Job {
    pub fine_mesh: FineMesh,
    /// An explicit coarse mesh (give this or `coarse_grid`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coarse_mesh: Option<MeshSpec>,
    /// A grid over the fine mesh's bounding box (give this or `coarse_mesh`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coarse_grid: Option<CoarseGrid>,
    /// Fixed vertices; absent = free-floating.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixed: Option<FixedSpec>,
    #[serde(default)]
    pub method: Method,
    /// An optional load case for `homogenizer validate` (see `load_case`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<super::load_case::LoadCase>,
    /// The load case the model is made for, when it is not the validation
    /// one (same fields, probes not needed): `method.training_set`
    /// `scene` trains on it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<super::load_case::LoadCase>,
}

impl Job {
    /// The load case a scene-aware training set is built from: `scene`,
    /// else `validation`.
    pub fn scene_load_case(&self) -> Option<&super::load_case::LoadCase> {
        self.scene.as_ref().or(self.validation.as_ref())
    }
}

/// `method.target`: the accuracy a user needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Target {
    /// The largest relative frequency error of the fine model's first 10
    /// modes (MAC-paired; `homogenizer validate`'s freq_err max), in (0, 1]:
    /// 0.03 is every one of them within 3 %.
    pub freq_err: f64,
}

/// Which fine fields the modal methods train on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingSet {
    /// The lowest `modes` modes (or the band) and their derivatives, at
    /// `strain_levels`.
    #[default]
    Lowest,
    /// The job's load case decides: its linear static response joins the
    /// training fields, the modes are the ones it excites most among the
    /// lowest `modes` + 6 (all of a band), and the strain levels are its
    /// largest Green strain and fractions of it.
    Scene,
}

/// The fine mesh: explicit (`vertices`, `tets`) or a file's text (`format`,
/// `data`), which `load_job` imports into the explicit form before anything
/// else sees the job (see `job::resolve_imports` for the material rules).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FineMesh {
    /// Positions in metres. Absent when `format` is given.
    #[serde(default)]
    pub vertices: Vec<[f64; 3]>,
    /// 0-based vertex indices, positive orientation. Absent when `format` is given.
    #[serde(default)]
    pub tets: Vec<[usize; 4]>,
    /// Required unless a `.veg` supplies them.
    #[serde(default)]
    pub materials: Vec<IsotropicMaterial>,
    /// One index into `materials` per tet; may be omitted with one material.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub element_materials: Option<Vec<usize>>,
    /// The file format of `data`: `veg`, `msh` or `tetgen`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<MeshFormat>,
    /// The mesh file's text (`tetgen`: the `.node` file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<String>,
    /// Further files by name: what a `.veg` `*INCLUDE`s, or for `tetgen`
    /// the `.ele` text under the name `ele`. Never paths on the server.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub files: Option<BTreeMap<String, String>>,
    /// Group -> index into `materials`: a Gmsh physical group or TetGen
    /// region attribute (as a string, e.g. `"2"`) or a Vega material name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group_materials: Option<BTreeMap<String, usize>>,
}

/// A mesh without materials (the coarse mesh, a result's mesh): explicit,
/// or a file's text imported at load time like the fine mesh's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    #[serde(default)]
    pub vertices: Vec<[f64; 3]>,
    #[serde(default)]
    pub tets: Vec<[usize; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<MeshFormat>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub files: Option<BTreeMap<String, String>>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoarseGrid {
    /// Cells along x, y, z, each >= 1.
    pub cells: [usize; 3],
}

/// Exactly one of `vertices` or `box`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertices: Option<Vec<usize>>,
    /// Fixes every vertex inside (inclusive), on the fine and on the coarse mesh.
    #[serde(default, rename = "box", skip_serializing_if = "Option::is_none")]
    pub bbox: Option<FixedBox>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Method {
    /// Default `nonlinear-modal`.
    #[serde(default)]
    pub name: MethodName,
    /// Number of (non-rigid) modes, >= 1. Default 10. Ignored when
    /// `max_frequency_hz` is given.
    #[serde(default = "default_modes")]
    pub modes: usize,
    /// Every elastic mode up to this frequency (Hz), at most
    /// `modal::MAX_BAND_MODES`, instead of a count: a scene never excites
    /// the modes above the frequencies it is simulated at.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_frequency_hz: Option<f64>,
    /// An accuracy to meet instead of a configuration: the planner picks
    /// the cheapest coarse grid and mode count that reach it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<Target>,
    /// `lowest` (default) or `scene` (needs `scene` or `validation`).
    #[serde(default, skip_serializing_if = "is_lowest")]
    pub training_set: TrainingSet,
    /// Strain levels in (0, 1]. Default [0.01, 0.1, 0.3]; with
    /// `training_set` `scene`, the scene's own.
    #[serde(default = "default_strain_levels")]
    pub strain_levels: Vec<f64>,
    /// Default `spd`.
    #[serde(default)]
    pub constraint: Constraint,
    /// Modal-derivative pairs whose paper-eq.-3 weight λ1²/(λj λk) is below
    /// this are skipped. Default 1e-6 (`modal::DEFAULT_DERIVATIVE_CUTOFF`).
    #[serde(default = "default_derivative_cutoff")]
    pub derivative_cutoff: f64,
    /// Default `uniform` (measured; see `Weighting`). Residuals are always
    /// divided by the strain level squared, so every level counts alike.
    #[serde(default)]
    pub weighting: Weighting,
    /// The global dynamics-aware correction after the local fits; absent:
    /// the default of the method (see `Method::correction_or_default`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction: Option<CorrectionSpec>,
    /// `paper`: the paper as written (eq. 3 weights, its constraints, one
    /// strain level, no correction), overriding those fields.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<Preset>,
    /// The tensor each local fit is pulled toward, which decides the strain
    /// directions the training fields do not excite.
    #[serde(default)]
    pub prior: Prior,
    /// Weight of that pull relative to the mean diagonal of the element's
    /// normal matrix. Default `fit::TIKHONOV_RELATIVE`.
    #[serde(default = "default_tikhonov")]
    pub tikhonov: f64,
    /// Weight of KMOD09's 21 bilinear energy equations (six harmonic fields)
    /// in each element's fit, relative to the modal samples; 0: none.
    #[serde(default = "default_harmonic_weight")]
    pub harmonic_weight: f64,
    /// One coarse element per piece of the fine material inside it, on
    /// its own copies of the vertices (`transfer::split_by_material`): an
    /// embedded grid then no longer ties together parts of the body that
    /// pass through one element. The result's coarse mesh is the split one.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub virtual_nodes: bool,
}

/// Default weight of the harmonic equations (README's ablation table).
pub const DEFAULT_HARMONIC_WEIGHT: f64 = 10.0;

fn default_harmonic_weight() -> f64 {
    DEFAULT_HARMONIC_WEIGHT
}

fn default_tikhonov() -> f64 {
    crate::fit::TIKHONOV_RELATIVE
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    Paper,
}

/// The paper's single amplitude (it names none; 0.1 is the middle of our
/// default levels).
pub const PAPER_STRAIN_LEVEL: f64 = 0.1;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CorrectionKind {
    None,
    /// Match the coarse eigenvalues and the fine modes' Rayleigh quotients.
    #[default]
    Spectral,
}

/// `method.correction`: every field optional.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CorrectionSpec {
    #[serde(default)]
    pub kind: CorrectionKind,
    /// Fine modes matched (the lowest); default all of `method.modes`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modes: Option<usize>,
    /// Fine modes whose Rayleigh quotients the correction matches (the
    /// lowest, at least `modes`): those above `method.modes` are found by
    /// the modal analysis for this alone (`Method::fine_mode_count`; not
    /// with a band or a scene-aware set) and get a shape row, no
    /// eigenvalue row, so they need no coarse eigenpair. Default `modes`
    /// (all of `method.modes` unless `modes` is set): 16 on 16 scenes
    /// (eighth session, README "Shape-only modes") lowered bar-swing's
    /// traj_err 0.2555 -> 0.2398 but raised freq_err mean on every scene
    /// (bar-swing 0.29 -> 0.41 %, oblique layers 1.23 -> 1.72 %,
    /// beam3-2x10x1 1.23 -> 2.06 %) and most static errors, so it is a
    /// job's choice, not a default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape_modes: Option<usize>,
    /// `tensor` (21 unknowns per element) or `scale` (1).
    #[serde(default)]
    pub basis: crate::fit::CorrectionBasis,
    /// Weight of the pull toward the local fit. Default 1e-2.
    #[serde(default = "default_correction_regularization")]
    pub regularization: f64,
    /// Weight of the shape (Rayleigh-quotient) term; 0: eigenvalues only.
    #[serde(default = "default_one")]
    pub shape_weight: f64,
    /// Weight of the unit-gravity terms (compliance and energy of the fine
    /// response along x, y, z); 0: none.
    #[serde(default = "default_one")]
    pub static_weight: f64,
    /// Weight of the rows that compare where the coarse responses to unit
    /// gravity go (projected on the sampled fine modes); 0: none.
    #[serde(default = "default_response_weight")]
    pub response_weight: f64,
    /// Most Gauss-Newton iterations; the loop ends sooner once two steps in a
    /// row lower the objective by less than 0.1 % each. Default 100.
    #[serde(default = "default_correction_iterations")]
    pub max_iterations: usize,
}

fn default_correction_iterations() -> usize {
    crate::fit::DEFAULT_CORRECTION_ITERATIONS
}

fn default_correction_regularization() -> f64 {
    crate::fit::DEFAULT_REGULARIZATION
}

fn default_response_weight() -> f64 {
    crate::fit::DEFAULT_RESPONSE_WEIGHT
}

fn default_one() -> f64 {
    1.0
}

impl Default for CorrectionSpec {
    fn default() -> Self {
        Self {
            kind: CorrectionKind::default(),
            modes: None,
            shape_modes: None,
            basis: Default::default(),
            regularization: default_correction_regularization(),
            shape_weight: 1.0,
            static_weight: 1.0,
            response_weight: default_response_weight(),
            max_iterations: default_correction_iterations(),
        }
    }
}

impl CorrectionSpec {
    pub fn none() -> Self {
        Self {
            kind: CorrectionKind::None,
            ..Self::default()
        }
    }
}

impl Method {
    /// The fine modes the modal analysis computes with a mode count:
    /// `modes`, and past them the correction's shape-only modes
    /// (`CorrectionSpec::shape_modes`; none without a correction or its
    /// shape rows, with a band or with a scene-aware set, whose modes are
    /// chosen from a candidate pool). The fit trains on the first `modes`
    /// alone.
    pub fn fine_mode_count(&self) -> usize {
        let c = self.correction_or_default();
        if c.kind == CorrectionKind::None
            || c.shape_weight <= 0.0
            || self.max_frequency_hz.is_some()
            || self.training_set == TrainingSet::Scene
        {
            return self.modes;
        }
        c.shape_modes.unwrap_or(self.modes).max(self.modes)
    }

    /// The most modes this method may compute: `modes`, or with a
    /// frequency band the band's bound (the count is known only after the
    /// modal analysis).
    pub fn max_mode_count(&self) -> usize {
        match self.max_frequency_hz {
            Some(_) => crate::modal::MAX_BAND_MODES,
            None => self.modes,
        }
    }

    /// The correction this method runs: the explicit one, else `spectral`
    /// for the modal methods and none for the baselines (`average`,
    /// `kharevych` stay as published, for side-by-side measurement) and
    /// for the `paper` constraint (the correction keeps C SPD but not the
    /// paper's sign constraints).
    pub fn correction_or_default(&self) -> CorrectionSpec {
        if self.preset == Some(Preset::Paper) {
            return CorrectionSpec::none();
        }
        match (&self.correction, self.name) {
            (Some(c), _) => c.clone(),
            // the correction keeps C SPD, not the paper's sign constraints
            (None, _) if self.constraint == Constraint::Paper => CorrectionSpec::none(),
            (None, MethodName::NonlinearModal | MethodName::LinearModal) => CorrectionSpec::default(),
            (None, _) => CorrectionSpec::none(),
        }
    }

    /// What the per-element fit is asked to do: the method with its preset
    /// applied, in the fit's own terms (the one place the job's method
    /// becomes fit options).
    pub fn fit_options(&self) -> FitOptions {
        let m = self.effective();
        FitOptions {
            name: m.name,
            constraint: m.constraint,
            prior: m.prior,
            weighting: m.weighting,
            strain_levels: m.strain_levels,
            derivative_cutoff: m.derivative_cutoff,
            harmonic_weight: m.harmonic_weight,
            tikhonov: m.tikhonov,
        }
    }

    /// The method with its preset applied (what the fit actually uses).
    pub fn effective(&self) -> Method {
        let mut m = self.clone();
        if m.preset == Some(Preset::Paper) {
            m.weighting = Weighting::Paper;
            m.constraint = Constraint::Paper;
            m.strain_levels = vec![PAPER_STRAIN_LEVEL];
            m.correction = Some(CorrectionSpec::none());
            m.prior = Prior::Average;
            m.tikhonov = crate::fit::TIKHONOV_RELATIVE;
            m.harmonic_weight = 0.0;
            m.virtual_nodes = false;
        }
        m
    }
}

fn is_lowest(t: &TrainingSet) -> bool {
    *t == TrainingSet::Lowest
}

fn default_derivative_cutoff() -> f64 {
    crate::modal::DEFAULT_DERIVATIVE_CUTOFF
}

fn default_modes() -> usize {
    DEFAULT_MODES
}

fn default_strain_levels() -> Vec<f64> {
    DEFAULT_STRAIN_LEVELS.to_vec()
}

impl Default for Method {
    fn default() -> Self {
        Self {
            name: MethodName::default(),
            modes: DEFAULT_MODES,
            max_frequency_hz: None,
            training_set: TrainingSet::Lowest,
            target: None,
            strain_levels: default_strain_levels(),
            constraint: Constraint::default(),
            derivative_cutoff: default_derivative_cutoff(),
            weighting: Weighting::default(),
            correction: None,
            preset: None,
            prior: Prior::default(),
            tikhonov: default_tikhonov(),
            harmonic_weight: DEFAULT_HARMONIC_WEIGHT,
            virtual_nodes: false,
        }
    }
}
