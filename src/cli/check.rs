use std::path::Path;

use super::{Failure, read_job};
use crate::job::summarize;

pub fn run(path: &Path, json: bool) -> Result<(), Failure> {
    let job = read_job(path)?;
    let s = summarize(&job, job.warnings().to_vec());
    if json {
        let text = serde_json::to_string_pretty(&s).map_err(|e| Failure::Runtime(e.to_string()))?;
        println!("{text}");
        return Ok(());
    }
    println!("{}: valid job", path.display());
    println!(
        "  fine mesh    {} vertices, {} tets, {} DOFs ({} free)",
        s.fine_vertices, s.fine_tets, s.fine_dofs, s.free_dofs
    );
    println!("  bounding box {:?} .. {:?} m", s.bounding_box[0], s.bounding_box[1]);
    println!(
        "  volume       {:.6e} m³, mass {:.6e} kg, median edge {:.4e} m",
        s.volume_m3, s.mass_kg, s.length_scale_m
    );
    for (i, m) in s.materials.iter().enumerate() {
        println!(
            "  material {i}   E {:e} Pa, nu {}, rho {} kg/m³: {} tets",
            m.youngs_modulus, m.poisson_ratio, m.density, m.tets
        );
    }
    println!(
        "  fixed        {} fine vertices, {} coarse vertices",
        s.fixed_fine_vertices, s.fixed_coarse_vertices
    );
    println!("  coarse mesh  {} vertices, {} tets", s.coarse_vertices, s.coarse_tets);
    let modes = match s.method.max_frequency_hz {
        Some(hz) => format!("every mode up to {hz} Hz"),
        None => format!("{} modes", s.method.modes),
    };
    println!(
        "  method       {:?}, {modes}, strain levels {:?}, constraint {:?}, training set {:?}{}",
        s.method.name,
        s.method.strain_levels,
        s.method.constraint,
        s.method.training_set,
        s.method
            .target
            .as_ref()
            .map_or(String::new(), |t| format!(", target freq_err {}", t.freq_err))
    );
    let cost = crate::job::estimate_cost(&job);
    println!(
        "  cost         about {} MiB peak memory (a server's --max-job-memory-mb): {} matrix and ~{} factor entries, {} derivative pairs, a result of ~{} kB",
        cost.memory_bytes >> 20,
        cost.matrix_entries,
        cost.factor_entries,
        cost.derivative_pairs,
        cost.result_bytes >> 10
    );
    for w in &s.warnings {
        println!("  warning      {w}");
    }
    Ok(())
}
