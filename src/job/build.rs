//! A valid job -> FE models and boundary conditions.

use nalgebra::Vector3;

use super::format::{FixedSpec, Job};
use crate::fem::{FemError, FemModel};
use crate::material::StvkLaw;
use crate::mesh::{BoundingBox, TetMesh, grid};

/// The fine mesh of a job as a `TetMesh`.
pub fn fine_mesh(job: &Job) -> TetMesh {
    let f = &job.fine_mesh;
    TetMesh::new(f.vertices.iter().map(|p| Vector3::from(*p)).collect(), f.tets.clone())
}

/// The fine FE model: one isotropic StVK law and density per tet.
pub fn fine_model(job: &Job) -> Result<FemModel, FemError> {
    let f = &job.fine_mesh;
    let index_of = |t: usize| f.element_materials.as_ref().map_or(0, |em| em[t]);
    let n = f.tets.len();
    // one law per material, not per tet (a table and every tet's index)
    let table = f.materials.iter().map(|m| StvkLaw::Isotropic(m.lame())).collect();
    let law_of = (0..n).map(|t| u32::try_from(index_of(t)).unwrap_or(u32::MAX)).collect();
    let densities = (0..n).map(|t| f.materials[index_of(t)].density).collect();
    FemModel::with_law_table(fine_mesh(job), table, law_of, densities)
}

/// Fixed vertices of `mesh` under the job's `fixed` spec, sorted and unique.
/// A vertex list applies to the fine mesh; a box applies to any mesh.
pub fn fixed_vertices_of(spec: Option<&FixedSpec>, mesh: &TetMesh, is_fine: bool) -> Vec<usize> {
    let Some(spec) = spec else { return Vec::new() };
    let mut out: Vec<usize> = match (&spec.vertices, &spec.bbox) {
        (Some(list), _) if is_fine => list.clone(),
        (_, Some(b)) => (0..mesh.num_vertices())
            .filter(|&v| b.contains(&mesh.vertices[v].into()))
            .collect(),
        _ => Vec::new(),
    };
    out.sort_unstable();
    out.dedup();
    out
}

/// Fixed vertices of the job's fine mesh.
pub fn fixed_vertices(job: &Job) -> Vec<usize> {
    fixed_vertices_of(job.fixed.as_ref(), &fine_mesh(job), true)
}

/// The coarse mesh: the explicit one, or the grid over `fine_box`.
pub fn coarse_mesh(job: &Job, fine_box: &BoundingBox) -> TetMesh {
    match (&job.coarse_mesh, &job.coarse_grid) {
        (Some(m), _) => TetMesh::new(m.vertices.iter().map(|p| Vector3::from(*p)).collect(), m.tets.clone()),
        (None, Some(g)) => grid(fine_box, g.cells),
        (None, None) => TetMesh::new(Vec::new(), Vec::new()),
    }
}

/// Fixed vertices of a coarse mesh: a box fixes the coarse vertices inside
/// it; a fine vertex list (e.g. a Vega .bou) fixes, for every listed fine
/// vertex, the nearest coarse vertex, so the coarse model is held where the
/// fine one is. Sorted, unique.
pub fn coarse_fixed_vertices(job: &Job, coarse: &TetMesh) -> Vec<usize> {
    let Some(spec) = &job.fixed else { return Vec::new() };
    if spec.bbox.is_some() || coarse.num_vertices() == 0 {
        return fixed_vertices_of(Some(spec), coarse, false);
    }
    let fine = fine_mesh(job);
    let nearest: Vec<usize> = fixed_vertices(job)
        .iter()
        .map(|&v| {
            let p = fine.vertices[v];
            (0..coarse.num_vertices())
                .min_by(|&a, &b| {
                    (coarse.vertices[a] - p)
                        .norm()
                        .total_cmp(&(coarse.vertices[b] - p).norm())
                })
                .expect("coarse mesh has vertices")
        })
        .collect();
    crate::mesh::with_coincident(&coarse.vertices, nearest)
}

/// The virtual nodes of `coarse`, a result's coarse mesh for `job`
/// (`method.virtual_nodes`), rebuilt from the job's fine mesh and the mesh
/// `coarse` was split from (its coincident copies merged: the split is
/// deterministic, and this also holds for a grid the planner chose);
/// `None` when the job asks for none, `coarse` has no copies, or it is not
/// that split (a result of another job).
pub fn coarse_split(job: &Job, coarse: &TetMesh) -> Option<crate::transfer::SplitMesh> {
    if !job.method.effective().virtual_nodes {
        return None;
    }
    let original = crate::transfer::merge_copies(coarse);
    if original.num_vertices() == coarse.num_vertices() {
        return None;
    }
    let fine = fine_mesh(job);
    let overlaps = crate::transfer::overlap_volumes(&fine, &original);
    crate::transfer::split_by_material(&fine, &original, &overlaps)
        .filter(|s| s.mesh.tets == coarse.tets && s.mesh.num_vertices() == coarse.num_vertices())
}
