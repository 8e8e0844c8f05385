//! Import step between parsing and validation: a mesh given as a file's
//! text (`format` + `data`) becomes the explicit `vertices` / `tets` /
//! `materials` / `element_materials`, so validation, caching and the
//! pipeline never see file formats (and the same mesh from any format gives
//! the same job, hence the same cache key and result).
//!
//! Materials, in order of precedence:
//! 1. the job's `materials` with its `element_materials`, as given;
//! 2. the job's `materials` with `group_materials` (group -> material index;
//!    groups are Gmsh physical groups or TetGen region attributes written as
//!    strings, or Vega material names);
//! 3. the job's single material for every tet;
//! 4. no job `materials`: a `.veg`'s own `*MATERIAL`s and regions. Gmsh and
//!    TetGen files carry no materials, so they need 1-3.

use std::collections::BTreeMap;

use super::format::{FineMesh, Job, MeshSpec};
use super::validate::Problem;
use crate::formats::{self, FormatError, ImportedMesh, IncludeFn, MeshFormat};

/// The `files` member TetGen's `.ele` text goes under.
pub const TETGEN_ELE: &str = "ele";

fn problem(field: impl Into<String>, message: impl Into<String>) -> Problem {
    Problem {
        field: field.into(),
        message: message.into(),
    }
}

/// A reader error as a job problem: the field is the file (e.g.
/// `fine_mesh.data`, `fine_mesh.files["shell.txt"]`, or a path).
fn format_problem(e: FormatError) -> Problem {
    problem(e.file, format!("line {}: {}", e.line, e.message))
}

/// Imports every mesh of `job` given as text, in place. Includes and the
/// TetGen `.ele` come from the mesh's `files` map.
pub fn resolve_imports(job: &mut Job) -> Result<(), Vec<Problem>> {
    let mut problems = Vec::new();
    if let Err(p) = resolve_fine(&mut job.fine_mesh) {
        problems.push(p);
    }
    if let Some(coarse) = &mut job.coarse_mesh
        && let Err(p) = resolve_coarse(coarse)
    {
        problems.push(p);
    }
    if problems.is_empty() { Ok(()) } else { Err(problems) }
}

/// Looks `*INCLUDE` names up in a job's `files` map.
fn map_includes<'a>(
    prefix: &'a str,
    files: Option<&'a BTreeMap<String, String>>,
) -> impl Fn(&str) -> Result<(String, String), String> + 'a {
    move |name: &str| match files.and_then(|f| f.get(name)) {
        Some(text) => Ok((format!("{prefix}.files[{name:?}]"), text.clone())),
        None => Err(format!(
            "no member {name:?} in {prefix}.files (have: {:?})",
            files.map(|f| f.keys().cloned().collect::<Vec<_>>()).unwrap_or_default()
        )),
    }
}

/// Checks the import fields' combination; returns the format and text when
/// there is something to import.
fn import_fields<'a>(
    prefix: &str,
    explicit: bool,
    format: Option<MeshFormat>,
    data: Option<&'a String>,
    has_files: bool,
) -> Result<Option<(MeshFormat, &'a str)>, Problem> {
    match (format, data) {
        (None, None) if has_files => Err(problem(format!("{prefix}.files"), "given without format and data")),
        (None, None) => Ok(None),
        (None, Some(_)) => Err(problem(
            format!("{prefix}.format"),
            "missing: data needs its format (veg, msh or tetgen)",
        )),
        (Some(_), None) => Err(problem(
            format!("{prefix}.data"),
            "missing: format needs the file's text in data",
        )),
        (Some(_), Some(_)) if explicit => Err(problem(
            format!("{prefix}.vertices"),
            "give either format + data or vertices + tets, not both",
        )),
        (Some(f), Some(d)) => Ok(Some((f, d.as_str()))),
    }
}

/// Reads a mesh of `format` from `text` (named `file` in errors); `includes`
/// supplies `.veg` includes and, for TetGen, the `.ele` under [`TETGEN_ELE`].
pub fn import_mesh(
    format: MeshFormat,
    file: &str,
    text: &str,
    includes: IncludeFn,
) -> Result<ImportedMesh, FormatError> {
    match format {
        MeshFormat::Veg => formats::veg::read(file, text, includes),
        MeshFormat::Msh => formats::msh::read(file, text),
        MeshFormat::Tetgen => {
            let (ele_name, ele_text) = includes(TETGEN_ELE).map_err(|why| {
                FormatError::new(
                    file,
                    1,
                    format!("TetGen needs the .ele file next to the .node file: {why}"),
                )
            })?;
            formats::tetgen::read(file, text, &ele_name, &ele_text)
        }
    }
}

fn resolve_fine(fine: &mut FineMesh) -> Result<(), Problem> {
    let explicit = !fine.vertices.is_empty() || !fine.tets.is_empty();
    let Some((format, data)) = import_fields(
        "fine_mesh",
        explicit,
        fine.format,
        fine.data.as_ref(),
        fine.files.is_some(),
    )?
    else {
        if fine.group_materials.is_some() {
            return Err(problem(
                "fine_mesh.group_materials",
                "only for a mesh given as format + data (use element_materials)",
            ));
        }
        return Ok(());
    };
    let imported = {
        let includes = map_includes("fine_mesh", fine.files.as_ref());
        import_mesh(format, "fine_mesh.data", data, &includes).map_err(format_problem)?
    };
    apply_materials(fine, imported, format)
}

fn resolve_coarse(coarse: &mut MeshSpec) -> Result<(), Problem> {
    let explicit = !coarse.vertices.is_empty() || !coarse.tets.is_empty();
    let Some((format, data)) = import_fields(
        "coarse_mesh",
        explicit,
        coarse.format,
        coarse.data.as_ref(),
        coarse.files.is_some(),
    )?
    else {
        return Ok(());
    };
    let imported = {
        let includes = map_includes("coarse_mesh", coarse.files.as_ref());
        import_mesh(format, "coarse_mesh.data", data, &includes).map_err(format_problem)?
    };
    *coarse = MeshSpec {
        vertices: imported.vertices,
        tets: imported.tets,
        ..MeshSpec::default()
    };
    Ok(())
}

/// Puts `imported` into `fine` in explicit form with materials chosen by
/// the module's precedence rules, and clears the import fields.
pub fn apply_materials(fine: &mut FineMesh, imported: ImportedMesh, format: MeshFormat) -> Result<(), Problem> {
    let key = |t: usize| -> String {
        let g = imported.groups[t];
        match format {
            MeshFormat::Veg => imported
                .material_names
                .get(g as usize)
                .cloned()
                .unwrap_or_else(|| g.to_string()),
            _ => g.to_string(),
        }
    };
    let n = imported.tets.len();
    if fine.materials.is_empty() {
        if format != MeshFormat::Veg {
            return Err(problem(
                "fine_mesh.materials",
                format!(
                    "missing: a {format:?} file carries no materials (give materials, and group_materials for several)"
                ),
            ));
        }
        if fine.group_materials.is_some() || fine.element_materials.is_some() {
            return Err(problem(
                "fine_mesh.materials",
                "missing: group_materials / element_materials index into the job's materials",
            ));
        }
        fine.materials = imported.materials.clone();
        fine.element_materials =
            (fine.materials.len() > 1).then(|| imported.groups.iter().map(|&g| g as usize).collect());
    } else if fine.element_materials.is_some() {
        // as given; validation checks it against the tet count
    } else if let Some(map) = &fine.group_materials {
        let mut em = Vec::with_capacity(n);
        for t in 0..n {
            let k = key(t);
            match map.get(&k) {
                Some(&m) => em.push(m),
                None => {
                    return Err(problem(
                        "fine_mesh.group_materials",
                        format!(
                            "group {k:?} (of tet {t}) is not mapped to a material (mapped: {:?})",
                            map.keys().collect::<Vec<_>>()
                        ),
                    ));
                }
            }
        }
        fine.element_materials = Some(em);
    } else if fine.materials.len() > 1 {
        let mut groups: Vec<String> = (0..n).map(key).collect();
        groups.sort();
        groups.dedup();
        return Err(problem(
            "fine_mesh.group_materials",
            format!(
                "missing: {} materials given; map the file's groups {groups:?} to them",
                fine.materials.len()
            ),
        ));
    }
    fine.vertices = imported.vertices;
    fine.tets = imported.tets;
    fine.format = None;
    fine.data = None;
    fine.files = None;
    fine.group_materials = None;
    Ok(())
}
