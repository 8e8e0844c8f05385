//! `homogenizer fidelity [--scenes a,b] [--methods x,y] [--json]`: per
//! scene and method variant, freq_err and the generalisation statics
//! (gravity +/− transverse, +/− axis, twist, torque), one table, no dynamics.

use super::{Failure, StageBar};
use crate::accuracy::fidelity::{SceneFidelity, fidelity};
use crate::accuracy::variants::variants;
use crate::scenes::{SCENE_NAMES, scene_job};

#[derive(clap::Args, Debug)]
pub struct FidelityArgs {
    /// Scenes, comma separated (default: every built-in scene); names may
    /// carry parameters (`oblique-layers/normal=3:-1:2/contrast=3000`, see README).
    #[arg(long, value_delimiter = ',')]
    pub scenes: Vec<String>,
    /// Method variants, comma separated (default: the four methods).
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<String>,
    /// Print the reports as JSON (one array).
    #[arg(long)]
    pub json: bool,
    /// Frequencies only: no static load is solved (much faster).
    #[arg(long)]
    pub no_statics: bool,
    /// Fine grid NXxNYxNZ of the scenes on the bars' box (e.g. a quick 4x4x17).
    #[arg(long, value_parser = super::parse_cells)]
    pub fine_cells: Option<[usize; 3]>,
    #[arg(long)]
    pub quiet: bool,
}

fn pct(x: Option<f64>) -> String {
    x.map_or("-".to_string(), |v| format!("{:.1}", 100.0 * v))
}

fn num(x: Option<f64>) -> String {
    x.map_or("-".to_string(), |v| format!("{v:.3}"))
}

pub fn run(args: &FidelityArgs) -> Result<(), Failure> {
    let names: Vec<String> = if args.scenes.is_empty() {
        SCENE_NAMES.iter().map(|s| s.to_string()).collect()
    } else {
        args.scenes.clone()
    };
    let variants = variants(&args.methods).map_err(Failure::Input)?;
    let mut jobs = Vec::new();
    for n in &names {
        jobs.push(scene_job(n, args.fine_cells).map_err(|e| Failure::Input(e.to_string()))?);
    }
    let mut reports = Vec::new();
    let mut failed = Vec::new();
    for (k, (name, job)) in names.iter().zip(&jobs).enumerate() {
        let bar = StageBar::new(args.quiet);
        let r = fidelity(name, job, &variants, !args.no_statics, &|s, f| {
            bar.update(&format!("{name}: {s}"), f)
        });
        bar.finish();
        match r {
            Ok(r) => {
                if !args.json {
                    print_scene(&r, k == 0);
                }
                reports.push(r);
            }
            // the fine side failed: no row can be measured; go on with the others
            Err(e) => {
                if !args.json {
                    print_header_once(k == 0);
                    println!("| {name} | (fine model) | - | - | - | - | - | {e}");
                }
                failed.push(format!("{name}: {e}"));
            }
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&reports).map_err(|e| Failure::Runtime(e.to_string()))?
        );
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(Failure::Runtime(format!(
            "{} scene(s) could not be measured:\n{}",
            failed.len(),
            failed.join("\n")
        )))
    }
}

fn print_header_once(first: bool) {
    if first {
        println!(
            "| scene | method | freq_err mean % | max % | MAC<0.5 | static_err per load | off-axis coarse / fine % per load |"
        );
        println!("|---|---|---|---|---|---|---|");
    }
}

/// Rows of one scene; the header before the first scene. Loads are listed
/// in the order of `generalisation_loads`: gravity +/− transverse, +/−
/// axis, twist, then the torque (their labels name the axes per scene).
fn print_scene(r: &SceneFidelity, header: bool) {
    print_header_once(header);
    for row in &r.rows {
        let statics: Vec<String> = row
            .loads
            .iter()
            .map(|l| match l.error {
                Some(_) => format!("{} fail", l.label),
                None => format!("{} {}", l.label, num(l.static_err)),
            })
            .collect();
        let off: Vec<String> = row
            .loads
            .iter()
            .map(|l| format!("{} {}/{}", l.label, pct(l.off_axis_coarse), pct(l.off_axis_fine)))
            .collect();
        println!(
            "| {} | {} | {} | {} | {} | {} | {} |{}",
            r.scene,
            row.label,
            pct(row.freq_err_mean),
            pct(row.freq_err_max),
            row.unreliable_pairs.map_or("-".to_string(), |u| u.to_string()),
            statics.join(", "),
            off.join(", "),
            row.error.as_ref().map_or(String::new(), |e| format!(" {e}"))
        );
    }
    for l in &r.fine_loads {
        if let Some(e) = &l.error {
            eprintln!("{}: fine {} failed: {e}", r.scene, l.label);
        }
    }
    for row in &r.rows {
        for l in row.loads.iter().filter(|l| l.error.is_some()) {
            eprintln!(
                "{} / {} / {}: {}",
                r.scene,
                row.label,
                l.label,
                l.error.as_deref().unwrap_or("")
            );
        }
    }
}
