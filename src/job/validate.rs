//! Validation a user can act on: every problem names its field, the element
//! or vertex index and the offending value; all problems are reported (up to
//! `MAX_PROBLEMS`), not only the first.

use std::fmt;

use nalgebra::Vector3;
use serde::Serialize;

use super::format::{CorrectionSpec, Job, MeshSpec, Method, MethodName};
use crate::material::IsotropicMaterial;
use crate::mesh::{TetMesh, signed_volume, tet_edge_lengths};

/// At most this many errors are listed; the rest are counted.
pub const MAX_PROBLEMS: usize = 100;

/// Largest coarse grid accepted (tets), to refuse absurd requests early.
const MAX_GRID_TETS: usize = 20_000_000;

/// A tet is degenerate when 6V <= this × (longest edge)³: a shape measure,
/// independent of the mesh's scale. Slivers of aspect ratio 1e4 pass.
const DEGENERATE_SHAPE: f64 = 1e-12;
/// ... or when its longest edge is below this × the mesh's median edge.
const DEGENERATE_SIZE: f64 = 1e-9;

/// Accepted Young's moduli (Pa): from soft gels (~1e2) to beyond diamond
/// (1.2e12) with margin; outside, the job is a typo or an attack (5e-324).
const YOUNGS_MODULUS_RANGE: (f64, f64) = (1e-3, 1e15);
/// Accepted densities (kg/m³): aerogels (~1) to beyond osmium (2.3e4).
const DENSITY_RANGE: (f64, f64) = (1e-6, 1e6);
/// Each correction iteration costs a few coarse eigensolves: 1000 of them
/// on a large coarse mesh is already hours.
const MAX_CORRECTION_ITERATIONS: usize = 1000;

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Problem {
    /// JSON path of the field, e.g. `fine_mesh.tets[12]`.
    pub field: String,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Report {
    pub errors: Vec<Problem>,
    pub warnings: Vec<Problem>,
}

/// Collects problems, keeping the first `MAX_PROBLEMS` and counting the rest.
#[derive(Default)]
struct Collector {
    report: Report,
    dropped: usize,
}

impl Collector {
    fn error(&mut self, field: impl Into<String>, message: impl Into<String>) {
        if self.report.errors.len() < MAX_PROBLEMS {
            self.report.errors.push(Problem {
                field: field.into(),
                message: message.into(),
            });
        } else {
            self.dropped += 1;
        }
    }

    fn warning(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.report.warnings.push(Problem {
            field: field.into(),
            message: message.into(),
        });
    }

    fn finish(mut self) -> Report {
        if self.dropped > 0 {
            self.report.errors.push(Problem {
                field: "job".into(),
                message: format!("{} more problems not listed", self.dropped),
            });
        }
        self.report
    }
}

/// Checks a parsed job. An empty `errors` means the job can run.
pub fn validate(job: &Job) -> Report {
    let mut c = Collector::default();
    let fine = &job.fine_mesh;
    if fine.format.is_some() || job.coarse_mesh.as_ref().is_some_and(|m| m.format.is_some()) {
        c.error(
            if fine.format.is_some() {
                "fine_mesh.format"
            } else {
                "coarse_mesh.format"
            },
            "mesh file not imported: a job is validated after its mesh files are imported into vertices/tets",
        );
    }
    let fine_ok = check_mesh(&mut c, "fine_mesh", &fine.vertices, &fine.tets);
    check_materials(&mut c, job);
    match (&job.coarse_mesh, &job.coarse_grid) {
        (Some(_), Some(_)) => c.error("coarse_mesh", "give either coarse_mesh or coarse_grid, not both"),
        (None, None) => c.error("coarse_mesh", "missing: give coarse_mesh or coarse_grid"),
        _ => {}
    }
    if let Some(MeshSpec { vertices, tets, .. }) = &job.coarse_mesh {
        check_mesh(&mut c, "coarse_mesh", vertices, tets);
    }
    if let Some(grid) = &job.coarse_grid {
        for (axis, &n) in grid.cells.iter().enumerate() {
            if n < 1 {
                c.error(format!("coarse_grid.cells[{axis}]"), format!("must be >= 1, got {n}"));
            }
        }
        let tets = grid.cells.iter().try_fold(6usize, |acc, &n| acc.checked_mul(n));
        if tets.is_none_or(|t| t > MAX_GRID_TETS) {
            c.error(
                "coarse_grid.cells",
                format!("{:?} gives more than {MAX_GRID_TETS} tets", grid.cells),
            );
        }
    }
    check_fixed(&mut c, job, fine_ok);
    check_method(&mut c, job);
    // only for a mesh and method that are otherwise valid
    if fine_ok && c.report.errors.is_empty() {
        check_modes_fit(&mut c, job);
    }
    if let Some(case) = &job.validation {
        check_load_case(&mut c, job, case, "validation");
        if case.probes.is_empty() {
            c.error("validation.probes", "give at least one probe point");
        }
    }
    if let Some(case) = &job.scene {
        check_load_case(&mut c, job, case, "scene");
    }
    if job.method.training_set == super::format::TrainingSet::Scene {
        if job.scene_load_case().is_none() {
            c.error(
                "method.training_set",
                "scene needs the job's load case: give a scene (or validation) section",
            );
        }
        if !matches!(job.method.name, MethodName::NonlinearModal | MethodName::LinearModal) {
            c.error(
                "method.training_set",
                format!("scene is for the modal methods, not {:?}", job.method.name),
            );
        }
    }
    c.finish()
}

/// Returns whether the mesh is usable for geometric checks that follow
/// (indices in range). The checks in order: counts, coordinates and
/// indices; the tets' shapes; coincident tets; unused vertices and
/// disconnected parts (warnings).
fn check_mesh(c: &mut Collector, name: &str, vertices: &[[f64; 3]], tets: &[[usize; 4]]) -> bool {
    let indices_ok = check_indices(c, name, vertices, tets);
    if vertices.iter().any(|p| p.iter().any(|x| !x.is_finite())) {
        return false;
    }
    let reported = check_shapes(c, name, vertices, tets);
    check_coincident(c, name, vertices, tets, &reported);
    if !indices_ok {
        return false;
    }
    check_connectivity(c, name, vertices, tets);
    true
}

/// Empty meshes, non-finite coordinates, vertex indices out of range and
/// repeated in a tet; returns whether every index is in range.
fn check_indices(c: &mut Collector, name: &str, vertices: &[[f64; 3]], tets: &[[usize; 4]]) -> bool {
    if vertices.is_empty() {
        c.error(format!("{name}.vertices"), "the mesh has no vertices");
    }
    if tets.is_empty() {
        c.error(format!("{name}.tets"), "the mesh has no tets");
    }
    for (v, p) in vertices.iter().enumerate() {
        if p.iter().any(|x| !x.is_finite()) {
            c.error(format!("{name}.vertices[{v}]"), format!("non-finite coordinate {p:?}"));
        }
    }
    let nv = vertices.len();
    let mut indices_ok = true;
    for (t, tet) in tets.iter().enumerate() {
        for (k, &v) in tet.iter().enumerate() {
            if v >= nv {
                indices_ok = false;
                c.error(
                    format!("{name}.tets[{t}][{k}]"),
                    format!("vertex index {v} out of range (the mesh has {nv} vertices)"),
                );
            }
        }
        for a in 0..4 {
            for b in a + 1..4 {
                if tet[a] == tet[b] {
                    c.error(
                        format!("{name}.tets[{t}]"),
                        format!("vertex {} appears twice in {tet:?}", tet[a]),
                    );
                }
            }
        }
    }
    indices_ok
}

/// Degenerate and inverted tets among those whose indices are usable;
/// returns which tets have an error already (those unusable included).
fn check_shapes(c: &mut Collector, name: &str, vertices: &[[f64; 3]], tets: &[[usize; 4]]) -> Vec<bool> {
    let nv = vertices.len();
    // Geometry of every tet whose indices are usable, so that one bad index
    // does not hide the inverted tets elsewhere.
    let usable = |tet: &[usize; 4]| tet.iter().all(|&v| v < nv) && (0..4).all(|a| (a + 1..4).all(|b| tet[a] != tet[b]));
    let points = |tet: &[usize; 4]| tet.map(|v| Vector3::from(vertices[v]));
    let mut edges: Vec<f64> = tets
        .iter()
        .filter(|t| usable(t))
        .flat_map(|t| tet_edge_lengths(&points(t)))
        .collect();
    let scale = crate::mesh::median(&mut edges).unwrap_or(0.0);
    let mut reported = vec![false; tets.len()];
    for (t, tet) in tets.iter().enumerate() {
        if !usable(tet) {
            reported[t] = true;
            continue; // already reported
        }
        let p = points(tet);
        let volume = signed_volume(&p[0], &p[1], &p[2], &p[3]);
        let longest = tet_edge_lengths(&p).into_iter().fold(0.0, f64::max);
        if 6.0 * volume.abs() <= DEGENERATE_SHAPE * longest.powi(3) || longest <= DEGENERATE_SIZE * scale {
            reported[t] = true;
            c.error(
                format!("{name}.tets[{t}]"),
                format!("degenerate tet {tet:?}: volume {volume:e} m³, longest edge {longest:e} m"),
            );
        } else if volume < 0.0 {
            reported[t] = true;
            c.error(
                format!("{name}.tets[{t}]"),
                format!("inverted tet {tet:?}: volume {volume:e} m³ is negative (swap two vertices for positive orientation)"),
            );
        }
    }
    reported
}

/// Warnings of a mesh whose indices are in range: unreferenced vertices,
/// disconnected components.
fn check_connectivity(c: &mut Collector, name: &str, vertices: &[[f64; 3]], tets: &[[usize; 4]]) {
    let nv = vertices.len();
    let mesh = TetMesh::new(vertices.iter().map(|p| Vector3::from(*p)).collect(), tets.to_vec());
    let used = mesh.referenced_vertices();
    let unused: Vec<usize> = (0..nv).filter(|&v| !used[v]).collect();
    if !unused.is_empty() {
        c.warning(
            format!("{name}.vertices"),
            format!(
                "{} unreferenced vertices (first: {:?}); they are ignored",
                unused.len(),
                &unused[..unused.len().min(10)]
            ),
        );
    }
    if !tets.is_empty() {
        let (comp, count) = mesh.tet_components();
        if count > 1 {
            let mut sizes = vec![0usize; count];
            for k in comp {
                sizes[k] += 1;
            }
            c.warning(
                format!("{name}.tets"),
                format!(
                    "{count} disconnected components (tets per component: {:?})",
                    &sizes[..count.min(10)]
                ),
            );
        }
    }
}

/// Tets with the same four vertices, or with four vertices at the same
/// four positions (`reported`: tets with an error already), are an error: they double the material there, and N
/// copies of one tet make the later stages grow like N³.
fn check_coincident(c: &mut Collector, name: &str, vertices: &[[f64; 3]], tets: &[[usize; 4]], reported: &[bool]) {
    use std::collections::HashMap;
    // every vertex to the first vertex at its position (-0.0 + 0.0 = 0.0)
    let mut at: HashMap<[u64; 3], usize> = HashMap::with_capacity(vertices.len());
    let canonical: Vec<usize> = vertices
        .iter()
        .enumerate()
        .map(|(v, p)| *at.entry(p.map(|x| (x + 0.0).to_bits())).or_insert(v))
        .collect();
    let mut first: HashMap<[usize; 4], usize> = HashMap::with_capacity(tets.len());
    // one error per tet: those already reported (bad index, degenerate, inverted) are left out
    for (t, tet) in tets.iter().enumerate() {
        if reported[t] {
            continue;
        }
        let mut same = *tet;
        same.sort_unstable();
        let mut key = tet.map(|v| canonical[v]);
        key.sort_unstable();
        if let Some(&s) = first.get(&key) {
            let mut other = tets[s];
            other.sort_unstable();
            let how = if other == same {
                "has the same vertices"
            } else {
                "has its vertices at the same positions"
            };
            c.error(
                format!("{name}.tets[{t}]"),
                format!(
                    "duplicate tet {tet:?}: {how} as {name}.tets[{s}] {:?} (remove one)",
                    tets[s]
                ),
            );
        } else {
            first.insert(key, t);
        }
    }
}

fn check_material(c: &mut Collector, i: usize, m: &IsotropicMaterial) {
    let field = |f: &str| format!("fine_mesh.materials[{i}].{f}");
    let (e_min, e_max) = YOUNGS_MODULUS_RANGE;
    if !(m.youngs_modulus.is_finite() && m.youngs_modulus >= e_min && m.youngs_modulus <= e_max) {
        c.error(
            field("youngs_modulus"),
            format!(
                "must lie in [{e_min:e}, {e_max:e}] Pa (finite, > 0), got {:e}",
                m.youngs_modulus
            ),
        );
    }
    if !(m.poisson_ratio.is_finite() && m.poisson_ratio > -1.0 && m.poisson_ratio < 0.5) {
        c.error(
            field("poisson_ratio"),
            format!("must lie in (-1, 0.5), got {}", m.poisson_ratio),
        );
    }
    let (rho_min, rho_max) = DENSITY_RANGE;
    if !(m.density.is_finite() && m.density >= rho_min && m.density <= rho_max) {
        c.error(
            field("density"),
            format!(
                "must lie in [{rho_min:e}, {rho_max:e}] kg/m³ (finite, > 0), got {:e}",
                m.density
            ),
        );
    }
}

fn check_materials(c: &mut Collector, job: &Job) {
    let fine = &job.fine_mesh;
    if fine.materials.is_empty() {
        c.error("fine_mesh.materials", "no materials given");
    }
    for (i, m) in fine.materials.iter().enumerate() {
        check_material(c, i, m);
    }
    match &fine.element_materials {
        None if fine.materials.len() > 1 => c.error(
            "fine_mesh.element_materials",
            format!("missing: required when there are {} materials", fine.materials.len()),
        ),
        None => {}
        Some(em) => {
            if em.len() != fine.tets.len() {
                c.error(
                    "fine_mesh.element_materials",
                    format!("has {} entries, expected {} (one per tet)", em.len(), fine.tets.len()),
                );
            }
            for (t, &m) in em.iter().enumerate() {
                if m >= fine.materials.len() {
                    c.error(
                        format!("fine_mesh.element_materials[{t}]"),
                        format!("material index {m} out of range ({} materials)", fine.materials.len()),
                    );
                }
            }
        }
    }
}

fn check_fixed(c: &mut Collector, job: &Job, fine_ok: bool) {
    let Some(fixed) = &job.fixed else { return };
    let nv = job.fine_mesh.vertices.len();
    match (&fixed.vertices, &fixed.bbox) {
        (Some(_), Some(_)) => c.error("fixed", "give either vertices or box, not both"),
        (None, None) => c.error("fixed", "give vertices or box (or omit fixed for a free-floating body)"),
        (Some(list), None) => {
            if list.is_empty() {
                c.error("fixed.vertices", "empty list (omit fixed for a free-floating body)");
            }
            for (k, &v) in list.iter().enumerate() {
                if v >= nv {
                    c.error(
                        format!("fixed.vertices[{k}]"),
                        format!("vertex index {v} out of range (the fine mesh has {nv} vertices)"),
                    );
                }
            }
        }
        (None, Some(b)) => {
            let finite = b.min.iter().chain(&b.max).all(|x| x.is_finite());
            if !finite {
                c.error(
                    "fixed.box",
                    format!("non-finite bound in min {:?} / max {:?}", b.min, b.max),
                );
            } else if (0..3).any(|i| b.min[i] > b.max[i]) {
                c.error("fixed.box", format!("min {:?} exceeds max {:?}", b.min, b.max));
            } else if fine_ok && !job.fine_mesh.vertices.iter().any(|p| b.contains(p)) {
                c.error(
                    "fixed.box",
                    format!("contains no vertex of the fine mesh (min {:?}, max {:?})", b.min, b.max),
                );
            }
        }
    }
}

fn nonnegative(c: &mut Collector, field: &str, v: f64) {
    if !(v.is_finite() && v >= 0.0) {
        c.error(field, format!("must be finite and >= 0, got {v}"));
    }
}

/// `method.correction`'s numbers (the spec exists: given, or the method's default).
fn check_correction(c: &mut Collector, m: &Method, k: &CorrectionSpec) {
    if !(k.regularization.is_finite() && k.regularization > 0.0) {
        c.error(
            "method.correction.regularization",
            format!("must be finite and > 0, got {}", k.regularization),
        );
    }
    nonnegative(c, "method.correction.shape_weight", k.shape_weight);
    nonnegative(c, "method.correction.static_weight", k.static_weight);
    nonnegative(c, "method.correction.response_weight", k.response_weight);
    if !(1..=MAX_CORRECTION_ITERATIONS).contains(&k.max_iterations) {
        c.error(
            "method.correction.max_iterations",
            format!("must be in 1..={MAX_CORRECTION_ITERATIONS}, got {}", k.max_iterations),
        );
    }
    if let Some(n) = k.modes
        && !(1..=m.max_mode_count()).contains(&n)
    {
        let most = match m.max_frequency_hz {
            Some(_) => "the most modes a band may hold",
            None => "method.modes",
        };
        let why = format!("must be in 1..={} ({most}), got {n}", m.max_mode_count());
        c.error("method.correction.modes", why);
    }
    let most = crate::modal::MAX_BAND_MODES.max(m.modes);
    if let Some(n) = k.shape_modes.filter(|&n| n == 0 || n > most) {
        c.error(
            "method.correction.shape_modes",
            format!("must be in 1..={most}, got {n}"),
        );
    }
}

fn check_method(c: &mut Collector, job: &Job) {
    let m = &job.method;
    nonnegative(c, "method.tikhonov", m.tikhonov);
    nonnegative(c, "method.harmonic_weight", m.harmonic_weight);
    if let Some(k) = &m.correction {
        check_correction(c, m, k);
    }
    if let Some(hz) = m.max_frequency_hz
        && !(hz.is_finite() && hz > 0.0)
    {
        c.error(
            "method.max_frequency_hz",
            format!("must be finite and > 0 Hz, got {hz}"),
        );
    }
    if m.max_frequency_hz.is_some() && !matches!(m.name, MethodName::NonlinearModal | MethodName::LinearModal) {
        c.error(
            "method.max_frequency_hz",
            format!(
                "only for the modal methods (nonlinear-modal, linear-modal), not {:?}",
                m.name
            ),
        );
    }
    if let Some(t) = &m.target {
        if !(t.freq_err.is_finite() && t.freq_err > 0.0 && t.freq_err <= 1.0) {
            c.error(
                "method.target.freq_err",
                format!("must lie in (0, 1], got {}", t.freq_err),
            );
        }
        if job.coarse_grid.is_none() {
            c.error(
                "method.target",
                "needs coarse_grid: the planner chooses the grid (an explicit coarse_mesh cannot be refined)",
            );
        }
        if !matches!(m.name, MethodName::NonlinearModal | MethodName::LinearModal) {
            c.error(
                "method.target",
                format!(
                    "only for the modal methods (nonlinear-modal, linear-modal), not {:?}",
                    m.name
                ),
            );
        }
    }
    if m.modes < 1 {
        c.error("method.modes", format!("must be >= 1, got {}", m.modes));
    }
    if m.strain_levels.is_empty() {
        c.error("method.strain_levels", "must list at least one strain level");
    }
    if !(m.derivative_cutoff.is_finite() && m.derivative_cutoff >= 0.0) {
        c.error(
            "method.derivative_cutoff",
            format!("must be finite and >= 0, got {}", m.derivative_cutoff),
        );
    }
    for (i, &s) in m.strain_levels.iter().enumerate() {
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            c.error(
                format!("method.strain_levels[{i}]"),
                format!("must lie in (0, 1], got {s}"),
            );
        }
    }
}

/// The modal methods need `modes` non-rigid modes of the fine model: at
/// most its free degrees of freedom less the rigid ones.
fn check_modes_fit(c: &mut Collector, job: &Job) {
    let m = &job.method;
    // a band's count is known only after the modal analysis (EmptyBand /
    // BandTooWide name the field then)
    if !matches!(m.name, MethodName::NonlinearModal | MethodName::LinearModal)
        || m.modes < 1
        || m.max_frequency_hz.is_some()
    {
        return;
    }
    let fine = &job.fine_mesh;
    let mut referenced = vec![false; fine.vertices.len()];
    for tet in &fine.tets {
        for &v in tet {
            referenced[v] = true;
        }
    }
    let mut fixed = vec![false; fine.vertices.len()];
    let rigid = match &job.fixed {
        None => 6,
        Some(spec) => {
            if let Some(list) = &spec.vertices {
                let nv = fixed.len();
                for &v in list.iter().filter(|&&v| v < nv) {
                    fixed[v] = true;
                }
            } else if let Some(b) = &spec.bbox {
                for (v, p) in fine.vertices.iter().enumerate() {
                    fixed[v] = b.contains(p);
                }
            }
            0
        }
    };
    let free = 3 * (0..referenced.len()).filter(|&v| referenced[v] && !fixed[v]).count();
    let available = free.saturating_sub(rigid);
    if m.modes > available {
        c.error(
            "method.modes",
            format!(
                "{} modes asked, but the fine model has {free} free degrees of freedom{}: at most {available}",
                m.modes,
                if rigid > 0 { " less 6 rigid modes" } else { "" }
            ),
        );
    }
}

fn check_load_case(c: &mut Collector, job: &Job, case: &super::LoadCase, section: &str) {
    if case.gravity.iter().any(|g| !g.is_finite()) {
        c.error(
            format!("{section}.gravity"),
            format!("non-finite component in {:?}", case.gravity),
        );
    }
    // No upper bound in seconds: a kilometre-sized or very soft body's
    // period is minutes long, so the work is bounded by the step count below.
    if !(case.duration_s.is_finite() && case.duration_s >= 0.0) {
        c.error(
            format!("{section}.duration_s"),
            format!("must be finite and >= 0 s, got {}", case.duration_s),
        );
    }
    if !(case.time_step_s.is_finite() && case.time_step_s > 0.0) {
        c.error(
            format!("{section}.time_step_s"),
            format!("must be > 0, got {}", case.time_step_s),
        );
    } else if case.duration_s > 0.0 && case.duration_s / case.time_step_s > 1e6 {
        c.error(
            format!("{section}.time_step_s"),
            format!(
                "{} s over {} s is more than 1e6 steps",
                case.time_step_s, case.duration_s
            ),
        );
    }
    for (name, v) in [("mass", case.rayleigh.mass), ("stiffness", case.rayleigh.stiffness)] {
        if !(v.is_finite() && v >= 0.0) {
            c.error(
                format!("{section}.rayleigh.{name}"),
                format!("must be finite and >= 0, got {v}"),
            );
        }
    }
    for (i, p) in case.probes.iter().enumerate() {
        if p.iter().any(|x| !x.is_finite()) {
            c.error(format!("{section}.probes[{i}]"), format!("non-finite coordinate {p:?}"));
        }
    }
    if let Some(hold) = &case.hold {
        let b = &hold.bbox;
        if b.min
            .iter()
            .chain(&b.max)
            .chain(&hold.translation)
            .any(|x| !x.is_finite())
        {
            c.error(format!("{section}.hold"), "non-finite bound or translation");
        } else if !job.fine_mesh.vertices.iter().any(|p| b.contains(p)) {
            c.error(
                format!("{section}.hold.box"),
                format!("contains no vertex of the fine mesh (min {:?}, max {:?})", b.min, b.max),
            );
        }
        if let Some(r) = &hold.rotation {
            let n = r.axis.iter().map(|a| a * a).sum::<f64>().sqrt();
            if !(n.is_finite() && n > 0.0 && r.angle_deg.is_finite()) || r.point.iter().any(|x| !x.is_finite()) {
                c.error(
                    format!("{section}.hold.rotation"),
                    format!("axis must be non-zero and finite, angle finite: {r:?}"),
                );
            }
        }
    }
}
