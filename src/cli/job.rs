//! `homogenizer job --fine FILE ... > job.json`: a job from the mesh files
//! an asset pipeline produces, printed with the mesh in explicit form so the
//! server never reads files: `*INCLUDE`s are read here, relative to the
//! including file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{Failure, write_json};
use crate::formats::{ImportedMesh, MeshFormat, bou};
use crate::job::{
    CoarseGrid, FineMesh, FixedBox, FixedSpec, Job, MeshSpec, Method, TETGEN_ELE, apply_materials, import_mesh,
    validate,
};
use crate::material::IsotropicMaterial;

/// Default coarse grid when neither `--coarse-grid` nor `--coarse` is given.
pub const DEFAULT_COARSE_GRID: [usize; 3] = [3, 3, 3];

#[derive(clap::Args, Debug)]
pub struct JobArgs {
    /// Fine mesh: .veg, .msh, or TetGen .node/.ele (the other one is read from beside it).
    #[arg(long)]
    pub fine: PathBuf,
    /// Fixed vertices: a Vega .bou file (1-based vertex numbers).
    #[arg(long, conflicts_with = "fixed_box")]
    pub fixed: Option<PathBuf>,
    /// Fixed box MINX,MINY,MINZ,MAXX,MAXY,MAXZ (inclusive).
    #[arg(long, value_delimiter = ',', num_args = 6, allow_hyphen_values = true)]
    pub fixed_box: Option<Vec<f64>>,
    /// Coarse grid NXxNYxNZ over the fine mesh's bounding box (default 3x3x3).
    #[arg(long, conflicts_with = "coarse")]
    pub coarse_grid: Option<String>,
    /// Coarse mesh file (.veg, .msh, TetGen).
    #[arg(long)]
    pub coarse: Option<PathBuf>,
    /// JSON `{"materials": [...], "group_materials": {"1": 0, ...}}`.
    #[arg(long)]
    pub materials: Option<PathBuf>,
    /// Number of modes (method.modes).
    #[arg(long)]
    pub modes: Option<usize>,
}

/// The `--materials` file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialMap {
    #[serde(default)]
    materials: Vec<IsotropicMaterial>,
    #[serde(default)]
    group_materials: Option<BTreeMap<String, usize>>,
}

fn read(path: &Path) -> Result<String, Failure> {
    std::fs::read_to_string(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))
}

/// Reads a mesh file of the format its extension names; includes (and a
/// TetGen .ele / .node pair) come from the file's directory.
pub fn read_mesh(path: &Path) -> Result<(MeshFormat, ImportedMesh), Failure> {
    let format = MeshFormat::from_extension(path).ok_or_else(|| {
        Failure::Input(format!(
            "{}: unknown mesh format (expected .veg, .msh, .node or .ele)",
            path.display()
        ))
    })?;
    let main = if format == MeshFormat::Tetgen {
        path.with_extension("node")
    } else {
        path.to_path_buf()
    };
    let dir = main.parent().map(Path::to_path_buf).unwrap_or_default();
    let includes = |name: &str| -> Result<(String, String), String> {
        let p = if format == MeshFormat::Tetgen && name == TETGEN_ELE {
            main.with_extension("ele")
        } else {
            dir.join(name)
        };
        std::fs::read_to_string(&p)
            .map(|t| (p.display().to_string(), t))
            .map_err(|e| format!("{}: {e}", p.display()))
    };
    let text = read(&main)?;
    let mesh = import_mesh(format, &main.display().to_string(), &text, &includes)
        .map_err(|e| Failure::Input(e.to_string()))?;
    if mesh.reoriented > 0 {
        eprintln!(
            "note: {}: {} negatively oriented tets had two vertices swapped",
            main.display(),
            mesh.reoriented
        );
    }
    Ok((format, mesh))
}

fn parse_grid(s: &str) -> Result<[usize; 3], Failure> {
    let parts: Vec<&str> = s.split(['x', 'X']).collect();
    let bad = || Failure::Input(format!("--coarse-grid {s:?}: expected NXxNYxNZ, e.g. 4x2x8"));
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut out = [0usize; 3];
    for k in 0..3 {
        out[k] = parts[k].trim().parse().map_err(|_| bad())?;
    }
    Ok(out)
}

pub fn run(args: &JobArgs) -> Result<(), Failure> {
    let (format, imported) = read_mesh(&args.fine)?;
    let num_vertices = imported.vertices.len();
    let mut fine = FineMesh::default();
    if let Some(path) = &args.materials {
        let map: MaterialMap =
            serde_json::from_str(&read(path)?).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
        fine.materials = map.materials;
        fine.group_materials = map.group_materials;
    }
    apply_materials(&mut fine, imported, format)
        .map_err(|p| Failure::Input(format!("{}: {p}", args.fine.display())))?;
    let fixed = match (&args.fixed, &args.fixed_box) {
        (Some(path), _) => {
            let list = bou::read(&path.display().to_string(), &read(path)?, Some(num_vertices))
                .map_err(|e| Failure::Input(e.to_string()))?;
            Some(FixedSpec {
                vertices: Some(list),
                bbox: None,
            })
        }
        (None, Some(b)) => Some(FixedSpec {
            vertices: None,
            bbox: Some(FixedBox {
                min: [b[0], b[1], b[2]],
                max: [b[3], b[4], b[5]],
            }),
        }),
        (None, None) => None,
    };
    let (coarse_mesh, coarse_grid) = match (&args.coarse, &args.coarse_grid) {
        (Some(path), _) => {
            let (_, m) = read_mesh(path)?;
            (
                Some(MeshSpec {
                    vertices: m.vertices,
                    tets: m.tets,
                    ..MeshSpec::default()
                }),
                None,
            )
        }
        (None, Some(g)) => (None, Some(CoarseGrid { cells: parse_grid(g)? })),
        (None, None) => (
            None,
            Some(CoarseGrid {
                cells: DEFAULT_COARSE_GRID,
            }),
        ),
    };
    let mut method = Method::default();
    if let Some(m) = args.modes {
        method.modes = m;
    }
    let job = Job {
        fine_mesh: fine,
        coarse_mesh,
        coarse_grid,
        fixed,
        method,
        validation: None,
        scene: None,
    };
    let report = validate(&job);
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    for e in &report.errors {
        eprintln!("error: {e}");
    }
    if !report.errors.is_empty() {
        return Err(Failure::Input(format!(
            "the job is invalid ({} problems)",
            report.errors.len()
        )));
    }
    write_json(&job, None)
}
