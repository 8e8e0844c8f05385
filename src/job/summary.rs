//! What `homogenizer check` prints: counts, extent, materials, boundary.

use serde::Serialize;

use super::{Job, Problem, build};

#[derive(Debug, Serialize)]
pub struct MaterialUse {
    pub youngs_modulus: f64,
    pub poisson_ratio: f64,
    pub density: f64,
    pub tets: usize,
}

#[derive(Debug, Serialize)]
pub struct JobSummary {
    pub fine_vertices: usize,
    pub fine_tets: usize,
    pub fine_dofs: usize,
    pub bounding_box: [[f64; 3]; 2],
    pub volume_m3: f64,
    pub mass_kg: f64,
    pub length_scale_m: f64,
    pub materials: Vec<MaterialUse>,
    pub fixed_fine_vertices: usize,
    pub free_dofs: usize,
    pub coarse_vertices: usize,
    pub coarse_tets: usize,
    pub fixed_coarse_vertices: usize,
    pub method: super::Method,
    pub warnings: Vec<Problem>,
}

/// Summarises a job that passed validation.
pub fn summarize(job: &Job, warnings: Vec<Problem>) -> JobSummary {
    let mesh = build::fine_mesh(job);
    let f = &job.fine_mesh;
    let mut materials: Vec<MaterialUse> = f
        .materials
        .iter()
        .map(|m| MaterialUse {
            youngs_modulus: m.youngs_modulus,
            poisson_ratio: m.poisson_ratio,
            density: m.density,
            tets: 0,
        })
        .collect();
    let volumes = mesh.volumes();
    let mut mass = 0.0;
    for (t, vol) in volumes.iter().enumerate() {
        let m = f.element_materials.as_ref().map_or(0, |em| em[t]);
        materials[m].tets += 1;
        mass += vol * f.materials[m].density;
    }
    let bbox = mesh.bounding_box();
    let fixed = build::fixed_vertices(job);
    let coarse = build::coarse_mesh(job, &bbox);
    let fixed_coarse = build::coarse_fixed_vertices(job, &coarse);
    JobSummary {
        fine_vertices: mesh.num_vertices(),
        fine_tets: mesh.num_tets(),
        fine_dofs: mesh.num_dofs(),
        bounding_box: [bbox.min.into(), bbox.max.into()],
        volume_m3: volumes.iter().sum(),
        mass_kg: mass,
        length_scale_m: mesh.length_scale(),
        materials,
        fixed_fine_vertices: fixed.len(),
        free_dofs: mesh.num_dofs() - 3 * fixed.len(),
        coarse_vertices: coarse.num_vertices(),
        coarse_tets: coarse.num_tets(),
        fixed_coarse_vertices: fixed_coarse.len(),
        method: job.method.clone(),
        warnings,
    }
}
