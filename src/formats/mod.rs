//! Mesh files in and out: what asset pipelines produce (Vega `.veg` and
//! `.bou`, Gmsh `.msh` 4.1 / 2.2 ASCII, TetGen `.node` + `.ele`) and what
//! viewers read (VTK XML `.vtu`).
//!
//! Readers return an [`ImportedMesh`] (0-based, positively oriented tets,
//! one group per tet); the job layer maps groups to materials. Every reader
//! error is a [`FormatError`] naming the file and the 1-based line, because
//! the people who hit them are looking at a text file in an editor.

pub mod bou;
pub mod msh;
pub mod tetgen;
pub mod veg;
pub mod vtu;

mod lines;

use std::fmt;

use nalgebra::Vector3;

use crate::material::IsotropicMaterial;
use crate::mesh::signed_volume;

/// The file formats a job's mesh may be given in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MeshFormat {
    /// Vega FEM `.veg` (TET elements, materials, sets, regions).
    Veg,
    /// Gmsh `.msh`, version 4.1 or 2.2, ASCII.
    Msh,
    /// TetGen `.node` + `.ele`.
    Tetgen,
}

impl MeshFormat {
    /// The format a file name's extension implies.
    pub fn from_extension(path: &std::path::Path) -> Option<Self> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "veg" => Some(Self::Veg),
            "msh" => Some(Self::Msh),
            "node" | "ele" => Some(Self::Tetgen),
            _ => None,
        }
    }
}

/// A tet mesh as read from a file.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportedMesh {
    pub vertices: Vec<[f64; 3]>,
    /// 0-based, positive orientation (readers reorder negative tets).
    pub tets: Vec<[usize; 4]>,
    /// One group per tet: the Gmsh physical group, the TetGen region
    /// attribute (0 when the file has none), or for `.veg` the index into
    /// `materials`.
    pub groups: Vec<i64>,
    /// Only `.veg` carries materials; empty for the other formats.
    pub materials: Vec<IsotropicMaterial>,
    /// Names of `materials` (Vega material names), same length.
    pub material_names: Vec<String>,
    /// How many tets were negatively oriented in the file and had two
    /// vertices swapped.
    pub reoriented: usize,
}

impl ImportedMesh {
    /// A mesh of a format that carries only group numbers (Gmsh, TetGen):
    /// negatively oriented tets are reordered, no materials.
    pub(crate) fn from_groups(vertices: Vec<[f64; 3]>, mut tets: Vec<[usize; 4]>, groups: Vec<i64>) -> Self {
        let reoriented = orient_positive(&vertices, &mut tets);
        Self {
            vertices,
            tets,
            groups,
            materials: Vec::new(),
            material_names: Vec::new(),
            reoriented,
        }
    }
}

/// A malformed mesh file: where and what.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub struct FormatError {
    /// The file as the user named it (a path, or a job field such as
    /// `fine_mesh.data`).
    pub file: String,
    /// 1-based line; the line after the last one for a truncated file.
    pub line: usize,
    pub message: String,
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}, line {}: {}", self.file, self.line, self.message)
    }
}

impl FormatError {
    pub fn new(file: &str, line: usize, message: impl Into<String>) -> Self {
        Self {
            file: file.to_string(),
            line,
            message: message.into(),
        }
    }
}

/// Supplies the text of a file another file includes (Vega's `*INCLUDE`):
/// name as written -> (name to report in errors, text), or a message why not.
pub type IncludeFn<'a> = &'a dyn Fn(&str) -> Result<(String, String), String>;

/// Swaps the last two vertices of every negatively oriented tet, so that
/// every reader hands out the positive orientation the job format requires
/// whatever convention the file used. Returns how many were swapped.
/// Degenerate tets are left for validation to report.
pub(crate) fn orient_positive(vertices: &[[f64; 3]], tets: &mut [[usize; 4]]) -> usize {
    let mut swapped = 0;
    for t in tets.iter_mut() {
        if t.iter().any(|&v| v >= vertices.len()) {
            continue;
        }
        let p = t.map(|v| Vector3::from(vertices[v]));
        if signed_volume(&p[0], &p[1], &p[2], &p[3]) < 0.0 {
            t.swap(2, 3);
            swapped += 1;
        }
    }
    swapped
}
