//! Every built-in scene by name: what `homogenizer example NAME`, `bench
//! --scene NAME` and `fidelity --scenes ...` accept.

use super::inclusions::Inclusions;
use super::layered::{DENSITY_SOFT, DENSITY_STIFF, ObliqueLayers, contrast_layers, density_layers};
use super::vega::{VegaMesh, VegaScene};
use super::{BAR_FINE_CELLS, Scene};
use crate::job::Job;

/// The scene names, in the order tables list them: BENCHMARKS.md's three,
/// then the held-out scenes of issue 12.
pub const SCENE_NAMES: [&str; 16] = [
    "bar-swing",
    "bar-twist",
    "bar-sag",
    "oblique-layers",
    "inclusions",
    "contrast-10",
    "contrast-100",
    "contrast-1000",
    "contrast-10000",
    "density-layers",
    "turtle-3x3x3",
    "turtle-5x5x5",
    "dragon-3x3x3",
    "dragon-5x5x5",
    "beam3-1x5x1",
    "beam3-2x10x1",
];

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown scene {0:?} (known: {known})", known = SCENE_NAMES.join(", "))]
pub struct UnknownScene(pub String);

/// The job of scene `name`. `fine_cells` replaces the fine grid of the
/// scenes on the bars' box (default 8x8x34); the Vega scenes ignore it.
pub fn scene_job(name: &str, fine_cells: Option<[usize; 3]>) -> Result<Job, UnknownScene> {
    let cells = fine_cells.unwrap_or(BAR_FINE_CELLS);
    let vega = |mesh, coarse_cells| VegaScene { mesh, coarse_cells }.job();
    Ok(match name {
        "bar-swing" => Scene::BarSwing.job_with_fine_cells(cells),
        "bar-twist" => Scene::BarTwist.job_with_fine_cells(cells),
        "bar-sag" => Scene::BarSag.job_with_fine_cells(cells),
        "oblique-layers" => ObliqueLayers {
            fine_cells: cells,
            ..ObliqueLayers::default()
        }
        .job(),
        "inclusions" => Inclusions {
            fine_cells: cells,
            ..Inclusions::default()
        }
        .job(),
        "contrast-10" => contrast_layers(1e1, cells),
        "contrast-100" => contrast_layers(1e2, cells),
        "contrast-1000" => contrast_layers(1e3, cells),
        "contrast-10000" => contrast_layers(1e4, cells),
        "density-layers" => density_layers(DENSITY_STIFF, DENSITY_SOFT, cells),
        "turtle-3x3x3" => vega(VegaMesh::Turtle, [3, 3, 3]),
        "turtle-5x5x5" => vega(VegaMesh::Turtle, [5, 5, 5]),
        "dragon-3x3x3" => vega(VegaMesh::Dragon, [3, 3, 3]),
        "dragon-5x5x5" => vega(VegaMesh::Dragon, [5, 5, 5]),
        "beam3-1x5x1" => vega(VegaMesh::Beam3, [1, 5, 1]),
        "beam3-2x10x1" => vega(VegaMesh::Beam3, [2, 10, 1]),
        _ => return Err(UnknownScene(name.to_string())),
    })
}
