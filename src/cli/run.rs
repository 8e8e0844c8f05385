//! `homogenizer run JOB.json [--out RESULT.json]`: the whole pipeline.

use super::{Failure, PipelineArgs, StageBar, read_job, write_json};
use crate::pipeline::{DirCache, FineCache, RunOptions};

pub fn run(args: &PipelineArgs) -> Result<(), Failure> {
    let (job_path, out, cache, quiet) = (
        args.job.as_path(),
        args.out.as_deref(),
        args.cache.as_deref(),
        args.quiet,
    );
    let job = read_job(job_path)?;
    if !quiet {
        for w in job.warnings() {
            eprintln!("warning: {w}");
        }
    }
    let bar = StageBar::new(quiet);
    let dir = cache.map(DirCache::new);
    // with method.target: the planner's cheapest configuration meeting it
    let result = crate::accuracy::plan::run_job(
        &job,
        &RunOptions {
            cache: dir.as_ref().map(|d| d as &dyn FineCache),
            progress: Some(&|s, f| bar.update(s, f)),
            cancel: None,
        },
        usize::MAX,
    );
    bar.finish();
    let result = result.map_err(|e| {
        if e.is_input() {
            Failure::Input(e.to_string())
        } else {
            Failure::Runtime(e.to_string())
        }
    })?;
    write_json(&result, out)?;
    if !quiet {
        for w in &result.warnings {
            eprintln!("warning: {w}");
        }
        let t = &result.timings_s;
        let active = result.elements.iter().filter(|e| e.fit.constraint_active).count();
        eprintln!(
            "{} coarse elements ({} with an active constraint); {:.3} s total (fem {:.3}, modes {:.3}, derivatives {:.3}, \
             transfer {:.3}, overlaps {:.3}, fit {:.3}){}",
            result.elements.len(),
            active,
            t.total,
            t.fem,
            t.modes,
            t.derivatives,
            t.transfer,
            t.overlaps,
            t.fit,
            if result.diagnostics.cache_hit {
                "; fine stages from the cache"
            } else {
                ""
            }
        );
    }
    Ok(())
}
