//! Vega FEM's real meshes (tests/data/vega/, compiled in so the scenes need
//! no files) with a coarse grid embedded over their bounding box: the
//! turtle (hard shell over a soft body), the asian dragon and beam3, each
//! fixed by its own `.bou` and loaded by static gravity.

use nalgebra::Vector3;

use super::probes::far_vertices;
use crate::formats::{MeshFormat, bou};
use crate::job::{CoarseGrid, FineMesh, FixedSpec, Job, LoadCase, Method, Rayleigh, apply_materials, import_mesh};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VegaMesh {
    /// turtle-volumetric-heterogeneous: 347 vertices, 1185 tets, shell E 2.5e7 over body E 2.5e5.
    Turtle,
    /// asianDragon: 959 vertices, 2591 tets, E 1e7, pinned at three vertices.
    Dragon,
    /// beam3_tet: 208 vertices, 450 tets, E 1e7, a cantilever along y.
    Beam3,
}

struct Files {
    veg_name: &'static str,
    veg: &'static str,
    bou: &'static str,
    includes: &'static [(&'static str, &'static str)],
}

impl VegaMesh {
    fn files(self) -> Files {
        match self {
            VegaMesh::Turtle => Files {
                veg_name: "turtle-volumetric-heterogeneous.veg",
                veg: include_str!("../../tests/data/vega/turtle/turtle-volumetric-heterogeneous.veg"),
                bou: include_str!("../../tests/data/vega/turtle/turtle-volumetric.bou"),
                includes: &[
                    (
                        "shellElementList.txt",
                        include_str!("../../tests/data/vega/turtle/shellElementList.txt"),
                    ),
                    (
                        "nonShellElementList.txt",
                        include_str!("../../tests/data/vega/turtle/nonShellElementList.txt"),
                    ),
                ],
            },
            VegaMesh::Dragon => Files {
                veg_name: "asianDragon.veg",
                veg: include_str!("../../tests/data/vega/asianDragon/asianDragon.veg"),
                bou: include_str!("../../tests/data/vega/asianDragon/asianDragon.bou"),
                includes: &[],
            },
            VegaMesh::Beam3 => Files {
                veg_name: "beam3_tet.veg",
                veg: include_str!("../../tests/data/vega/beam3/beam3_tet.veg"),
                bou: include_str!("../../tests/data/vega/beam3/beam3.bou"),
                includes: &[],
            },
        }
    }

    /// The static load case's gravity: along the mesh's "down", scaled so
    /// the fine model's largest displacement under it, and under the same
    /// magnitude along any axis, stays a few percent of its size (under
    /// full gravity the soft 7 m turtle folds over (6 m sideways at g/10),
    /// the dragon's tail sags 2.5 m of 10 m, the 1 m cantilever 0.3 m).
    /// Turtle g/300, dragon and beam3 g/10.
    pub fn gravity(self) -> [f64; 3] {
        match self {
            VegaMesh::Turtle => [0.0, -9.81 / 300.0, 0.0],
            VegaMesh::Dragon => [0.0, -0.981, 0.0],
            VegaMesh::Beam3 => [0.0, 0.0, -0.981],
        }
    }
}

/// A Vega mesh with a coarse grid over its bounding box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VegaScene {
    pub mesh: VegaMesh,
    pub coarse_cells: [usize; 3],
}

/// Probes per Vega scene: vertices far from the fixed ones.
pub const VEGA_PROBES: usize = 6;

impl VegaScene {
    /// The mesh with the `.veg`'s own materials, fixed by its `.bou`, the
    /// static gravity load case, probes at vertices far from the fixed ones.
    pub fn job(&self) -> Job {
        let files = self.mesh.files();
        let includes = |name: &str| -> Result<(String, String), String> {
            files
                .includes
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(n, t)| (n.to_string(), t.to_string()))
                .ok_or_else(|| format!("no include {name}"))
        };
        let imported = import_mesh(MeshFormat::Veg, files.veg_name, files.veg, &includes).expect("bundled .veg reads");
        let n = imported.vertices.len();
        let fixed = bou::read("bundled .bou", files.bou, Some(n)).expect("bundled .bou reads");
        let mut fine = FineMesh::default();
        apply_materials(&mut fine, imported, MeshFormat::Veg).expect("bundled .veg has materials");
        let points: Vec<Vector3<f64>> = fine.vertices.iter().map(|p| Vector3::from(*p)).collect();
        let probes = far_vertices(&points, &fixed, VEGA_PROBES, 0.5)
            .into_iter()
            .map(|v| fine.vertices[v])
            .collect();
        Job {
            fine_mesh: fine,
            coarse_mesh: None,
            coarse_grid: Some(CoarseGrid {
                cells: self.coarse_cells,
            }),
            fixed: Some(FixedSpec {
                vertices: Some(fixed),
                bbox: None,
            }),
            method: Method::default(),
            validation: Some(LoadCase {
                gravity: self.mesh.gravity(),
                hold: None,
                duration_s: 0.0,
                time_step_s: 1e-3,
                rayleigh: Rayleigh {
                    mass: 0.0,
                    stiffness: 0.001,
                },
                probes,
            }),
            scene: None,
        }
    }
}
