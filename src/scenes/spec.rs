//! Scene names with parameters, so a layout, contrast, grid or load the
//! built-in scenes do not contain is one argument away (`homogenizer
//! example`, `bench --scene`, `fidelity --scenes`):
//!
//! ```text
//! oblique-layers/normal=3:-1:2/contrast=3000/coarse=4x4x17
//! inclusions/seed=7/contrast=1000/fraction=0.3
//! contrast-30000          dragon-4x6x4          bar-swing/poisson=0.49
//! bar-sag/load=bar-twist  (bar-sag's layers under bar-twist's load case)
//! ```
//!
//! `base[/key=value]...`: the base is a built-in scene name, `contrast-N`
//! (any N > 0) or a Vega mesh with any grid (`turtle-`, `dragon-`,
//! `beam3-` + `NXxNYxNZ`). Keys of every scene: `coarse` (the coarse grid),
//! `poisson` (every material's ν), `jitter` (the coarse grid's vertices
//! moved by up to that fraction of a cell, at most 0.2) and, on the bars' box, `load` (another
//! bar scene's load case). `oblique-layers` takes `normal`, `contrast`,
//! `thickness`; `inclusions` `seed`, `contrast`, `fraction`, `radius`;
//! `density-layers` `rho` (stiff:soft, kg/m³). A key a scene does not take
//! is an error naming the keys it does.

use super::inclusions::Inclusions;
use super::layered::{DENSITY_SOFT, DENSITY_STIFF, ObliqueLayers, contrast_layers, density_layers};
use super::slotted::{SLOT_GAP, SLOT_LENGTH, slotted_bar};
use super::vega::{VegaMesh, VegaScene};
use super::{BAR_COARSE_CELLS, BAR_FINE_CELLS, Scene};
use crate::job::{CoarseGrid, Job, MeshSpec};
use crate::mesh::jitter_grid;

/// Why a scene name does not name a scene.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SceneError {
    #[error("unknown scene {name:?} (known: {known}; `contrast-N`, `turtle-`/`dragon-`/`beam3-NXxNYxNZ`)", known = super::SCENE_NAMES.join(", "))]
    Unknown { name: String },
    #[error("scene {scene:?}: {why}")]
    Parameter { scene: String, why: String },
}

/// A parsed `base/key=value/...`.
struct Spec<'a> {
    name: &'a str,
    base: &'a str,
    params: Vec<(&'a str, &'a str)>,
}

impl<'a> Spec<'a> {
    fn parse(name: &'a str) -> Result<Self, SceneError> {
        let mut parts = name.split('/');
        let base = parts.next().unwrap_or_default();
        let mut params = Vec::new();
        for p in parts {
            let (k, v) = p.split_once('=').ok_or_else(|| SceneError::Parameter {
                scene: name.to_string(),
                why: format!("expected key=value, got {p:?}"),
            })?;
            if params.iter().any(|(seen, _)| *seen == k) {
                return Err(SceneError::Parameter {
                    scene: name.to_string(),
                    why: format!("key {k:?} given twice"),
                });
            }
            params.push((k, v));
        }
        Ok(Self { name, base, params })
    }

    fn error(&self, why: String) -> SceneError {
        SceneError::Parameter {
            scene: self.name.to_string(),
            why,
        }
    }

    /// The value of `key` parsed by `parse`, or None when absent.
    fn get<T>(&self, key: &str, parse: impl Fn(&str) -> Result<T, String>) -> Result<Option<T>, SceneError> {
        self.params
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, v)| parse(v).map_err(|why| self.error(format!("{key}: {why}"))))
            .transpose()
    }

    /// Errors on a key outside `own` and the keys every scene takes.
    fn only(&self, own: &[&str], on_bar_box: bool) -> Result<(), SceneError> {
        let mut keys: Vec<&str> = own.to_vec();
        keys.extend(["coarse", "poisson", "jitter"]);
        if on_bar_box {
            keys.push("load");
        }
        match self.params.iter().find(|(k, _)| !keys.contains(k)) {
            Some((k, _)) => Err(self.error(format!("unknown key {k:?} (this scene takes: {})", keys.join(", ")))),
            None => Ok(()),
        }
    }
}

/// The job of a scene name, built-in or with parameters (module doc).
/// `fine_cells` replaces the fine grid of the scenes on the bars' box
/// (default 8x8x34); the Vega scenes ignore it.
pub fn scene_job(name: &str, fine_cells: Option<[usize; 3]>) -> Result<Job, SceneError> {
    let spec = Spec::parse(name)?;
    let cells = fine_cells.unwrap_or(BAR_FINE_CELLS);
    let coarse = spec.get("coarse", parse_cells)?;
    let (mut job, on_bar_box) = base_job(&spec, cells, coarse)?;
    if let Some(c) = coarse {
        job.coarse_mesh = None;
        job.coarse_grid = Some(CoarseGrid { cells: c });
    }
    if let Some(fraction) = spec.get("jitter", |v| number(v, 0.0, 0.2))? {
        jitter_coarse_grid(&mut job, fraction).map_err(|why| spec.error(why))?;
    }
    if let Some(nu) = spec.get("poisson", |v| number(v, -0.999, 0.4999))? {
        for m in &mut job.fine_mesh.materials {
            m.poisson_ratio = nu;
        }
    }
    if on_bar_box && let Some(other) = spec.get("load", bar_scene)? {
        job.validation = Some(other.load_case());
    }
    Ok(job)
}

fn base_job(spec: &Spec, cells: [usize; 3], coarse: Option<[usize; 3]>) -> Result<(Job, bool), SceneError> {
    let base = spec.base;
    let coarse_cells = coarse.unwrap_or(BAR_COARSE_CELLS);
    let job = match base {
        "bar-swing" | "bar-twist" | "bar-sag" => {
            spec.only(&[], true)?;
            bar_scene(base).expect("a bar scene").job_with_fine_cells(cells)
        }
        "oblique-layers" => {
            spec.only(&["normal", "contrast", "thickness"], true)?;
            let d = ObliqueLayers::default();
            let layers = ObliqueLayers {
                normal: spec.get("normal", triple)?.unwrap_or(d.normal),
                contrast: spec.get("contrast", |v| number(v, 1e-6, 1e9))?.unwrap_or(d.contrast),
                thickness: spec.get("thickness", |v| number(v, 1e-4, 1.0))?.unwrap_or(d.thickness),
                fine_cells: cells,
                coarse_cells,
            };
            if layers.normal.iter().all(|&x| x == 0.0) {
                return Err(spec.error("normal: must not be zero".into()));
            }
            layers.job()
        }
        "inclusions" => {
            spec.only(&["seed", "contrast", "fraction", "radius"], true)?;
            let d = Inclusions::default();
            Inclusions {
                seed: spec
                    .get("seed", |v| v.parse::<u64>().map_err(|e| e.to_string()))?
                    .unwrap_or(d.seed),
                contrast: spec.get("contrast", |v| number(v, 1e-6, 1e9))?.unwrap_or(d.contrast),
                volume_fraction: spec
                    .get("fraction", |v| number(v, 0.0, 0.6))?
                    .unwrap_or(d.volume_fraction),
                radius: spec.get("radius", |v| number(v, 1e-3, 0.04))?.unwrap_or(d.radius),
                fine_cells: cells,
                coarse_cells,
            }
            .job()
        }
        "slotted-bar" => {
            spec.only(&["gap", "length"], true)?;
            let gap = spec.get("gap", |v| number(v, 1e-3, 0.07))?.unwrap_or(SLOT_GAP);
            let length = spec.get("length", |v| number(v, 1e-3, 0.33))?.unwrap_or(SLOT_LENGTH);
            slotted_bar(gap, length, cells)
        }
        "density-layers" => {
            spec.only(&["rho"], true)?;
            let [stiff, soft] = spec.get("rho", pair)?.unwrap_or([DENSITY_STIFF, DENSITY_SOFT]);
            density_layers(stiff, soft, cells)
        }
        _ => {
            if let Some(c) = base.strip_prefix("contrast-") {
                spec.only(&[], true)?;
                let contrast = number(c, 1e-6, 1e9).map_err(|why| spec.error(format!("contrast: {why}")))?;
                return Ok((contrast_layers(contrast, cells), true));
            }
            let vega = [
                ("turtle-", VegaMesh::Turtle),
                ("dragon-", VegaMesh::Dragon),
                ("beam3-", VegaMesh::Beam3),
            ];
            let Some((mesh, grid)) = vega.iter().find_map(|(p, m)| base.strip_prefix(p).map(|g| (*m, g))) else {
                return Err(SceneError::Unknown {
                    name: spec.name.to_string(),
                });
            };
            spec.only(&[], false)?;
            let coarse_cells = parse_cells(grid).map_err(|why| spec.error(why))?;
            return Ok((VegaScene { mesh, coarse_cells }.job(), false));
        }
    };
    Ok((job, true))
}

/// Replaces the job's coarse grid by the same grid with its vertices
/// moved ([`jitter_grid`], a fixed seed): a coarse mesh that is not a grid,
/// whose faces follow neither the fine layout's planes nor the axes.
fn jitter_coarse_grid(job: &mut Job, fraction: f64) -> Result<(), String> {
    let Some(grid) = job.coarse_grid.take() else {
        return Err("jitter: the scene has no coarse grid to move".into());
    };
    let fine_box = crate::job::fine_mesh(job).bounding_box();
    let mut coarse = crate::mesh::grid(&fine_box, grid.cells);
    let mut rng = crate::rng::Rng::new(JITTER_SEED);
    jitter_grid(&mut coarse, &fine_box, grid.cells, fraction, &mut || rng.signed());
    job.coarse_mesh = Some(MeshSpec {
        vertices: coarse.vertices.iter().map(|p| [p.x, p.y, p.z]).collect(),
        tets: coarse.tets,
        ..MeshSpec::default()
    });
    Ok(())
}

/// The seed of every jittered coarse grid (a scene name is one scene).
const JITTER_SEED: u64 = 0x6a69_7474_6572;

fn bar_scene(name: &str) -> Result<Scene, String> {
    [Scene::BarSwing, Scene::BarTwist, Scene::BarSag]
        .into_iter()
        .find(|s| s.name() == name)
        .ok_or_else(|| format!("expected bar-swing, bar-twist or bar-sag, got {name:?}"))
}

/// `NXxNYxNZ`, each a positive integer.
pub fn parse_cells(text: &str) -> Result<[usize; 3], String> {
    let parts: Vec<&str> = text.split(['x', 'X']).collect();
    let bad = || format!("expected NXxNYxNZ with positive integers, got {text:?}");
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut cells = [0; 3];
    for (c, p) in cells.iter_mut().zip(parts) {
        *c = p.trim().parse().map_err(|_| bad())?;
        if *c == 0 {
            return Err(bad());
        }
    }
    Ok(cells)
}

/// A finite number in [lo, hi].
fn number(text: &str, lo: f64, hi: f64) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && (lo..=hi).contains(&x) => Ok(x),
        _ => Err(format!("expected a number in [{lo}, {hi}], got {text:?}")),
    }
}

fn triple(text: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = text
        .split(':')
        .map(|p| number(p, -1e3, 1e3))
        .collect::<Result<_, _>>()?;
    v.try_into().map_err(|_| format!("expected a:b:c, got {text:?}"))
}

fn pair(text: &str) -> Result<[f64; 2], String> {
    let v: Vec<f64> = text.split(':').map(|p| number(p, 1.0, 1e5)).collect::<Result<_, _>>()?;
    v.try_into().map_err(|_| format!("expected stiff:soft, got {text:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenes::SCENE_NAMES;

    const QUICK: Option<[usize; 3]> = Some([2, 2, 8]);

    fn materials_of(job: &Job) -> Vec<usize> {
        job.fine_mesh.element_materials.clone().unwrap_or_default()
    }

    #[test]
    fn every_built_in_name_is_a_scene() {
        for name in SCENE_NAMES {
            let job = scene_job(name, QUICK).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(job.validation.is_some() && job.fixed.is_some(), "{name}");
        }
    }

    #[test]
    fn parameters_change_what_they_name_and_nothing_else() {
        let base = scene_job("oblique-layers", QUICK).unwrap();
        let turned = scene_job("oblique-layers/normal=3:-1:2", QUICK).unwrap();
        assert_ne!(
            materials_of(&base),
            materials_of(&turned),
            "another normal, other layers"
        );
        assert_eq!(base.fine_mesh.vertices, turned.fine_mesh.vertices);
        let stiff = scene_job("oblique-layers/contrast=3000", QUICK).unwrap();
        let e = |j: &Job| j.fine_mesh.materials[0].youngs_modulus / j.fine_mesh.materials[1].youngs_modulus;
        assert!((e(&stiff) / 3000.0 - 1.0).abs() < 1e-12 && (e(&base) / 300.0 - 1.0).abs() < 1e-12);
        assert_eq!(materials_of(&stiff), materials_of(&base));

        let grid = scene_job("bar-swing/coarse=4x4x17/poisson=0.49", QUICK).unwrap();
        assert_eq!(grid.coarse_grid.unwrap().cells, [4, 4, 17]);
        assert!(grid.fine_mesh.materials.iter().all(|m| m.poisson_ratio == 0.49));
        let twisted = scene_job("bar-sag/load=bar-twist", QUICK).unwrap();
        assert_eq!(twisted.validation, Some(Scene::BarTwist.load_case()));
        assert_eq!(twisted.fine_mesh, scene_job("bar-sag", QUICK).unwrap().fine_mesh);

        let seeds = [1, 7].map(|s| materials_of(&scene_job(&format!("inclusions/seed={s}"), QUICK).unwrap()));
        assert_ne!(seeds[0], seeds[1]);
        let c = scene_job("contrast-30000", QUICK).unwrap();
        assert!((e(&c) / 30000.0 - 1.0).abs() < 1e-12);
        let dragon = scene_job("dragon-4x6x4", None).unwrap();
        assert_eq!(dragon.coarse_grid.unwrap().cells, [4, 6, 4]);
        let rho = scene_job("density-layers/rho=8000:500", QUICK).unwrap();
        assert_eq!(
            rho.fine_mesh.materials.iter().map(|m| m.density).collect::<Vec<_>>(),
            [8000.0, 500.0]
        );
        let jittered = scene_job("turtle-4x4x4/jitter=0.2", QUICK).unwrap();
        let straight = scene_job("turtle-4x4x4", QUICK).unwrap();
        let mesh = jittered.coarse_mesh.expect("the grid becomes an explicit mesh");
        assert!(jittered.coarse_grid.is_none());
        assert_eq!(mesh.tets.len(), 6 * 64);
        assert_eq!(jittered.fine_mesh, straight.fine_mesh);
        let fine_box = crate::job::fine_mesh(&straight).bounding_box();
        let grid = crate::mesh::grid(&fine_box, [4, 4, 4]);
        let moved = grid
            .vertices
            .iter()
            .zip(&mesh.vertices)
            .filter(|(a, b)| (**a - nalgebra::Vector3::from(**b)).norm() > 0.0)
            .count();
        assert_eq!(moved, grid.vertices.len() - 8, "all but the box's corners move");
    }

    #[test]
    fn a_bad_name_says_what_is_wrong() {
        let err = |name: &str| scene_job(name, QUICK).unwrap_err().to_string();
        assert!(
            err("bar-swim").contains("unknown scene \"bar-swim\""),
            "{}",
            err("bar-swim")
        );
        let e = err("inclusions/normal=1:2:3");
        assert!(
            e.contains("unknown key \"normal\"") && e.contains("seed, contrast, fraction, radius"),
            "{e}"
        );
        assert!(err("oblique-layers/contrast=-3").contains("contrast: expected a number"));
        assert!(err("oblique-layers/normal=0:0:0").contains("must not be zero"));
        assert!(err("oblique-layers/normal=1:2").contains("expected a:b:c"));
        assert!(err("bar-swing/coarse=3x3").contains("NXxNYxNZ"));
        assert!(err("bar-swing/poisson=0.5").contains("poisson"));
        assert!(err("bar-swing/coarse").contains("key=value"));
        assert!(err("bar-swing/poisson=0.3/poisson=0.4").contains("twice"));
        assert!(err("dragon-3x3x3/load=bar-swing").contains("unknown key \"load\""));
        assert!(err("contrast-x").contains("contrast: expected a number"));
        assert!(err("bar-sag/load=bar-sway").contains("expected bar-swing, bar-twist or bar-sag"));
    }
}
