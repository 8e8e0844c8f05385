//! `homogenizer bench --scene NAME [--methods a,b] [--json]`: the paper's
//! Table 1 with accuracy columns, every method variant in one run, on any
//! built-in scene (`scenes::SCENE_NAMES`); with `--out DIR` also as
//! Markdown and CSV files.

use std::path::PathBuf;

use super::{Failure, StageBar, write_text};
use crate::accuracy::bench::{self, BenchReport};
use crate::accuracy::variants::variants;
use crate::scenes::scene_job;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// A built-in scene: bar-swing, bar-twist, bar-sag, oblique-layers, inclusions, contrast-10 ...,
    /// or one with parameters (`inclusions/seed=7/contrast=1000`; see README).
    #[arg(long)]
    pub scene: String,
    /// Method variants, comma separated (default: the four methods).
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<String>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Fine grid NXxNYxNZ instead of the scene's 8x8x34 (e.g. a quick 4x4x17).
    #[arg(long, value_parser = super::parse_cells)]
    pub fine_cells: Option<[usize; 3]>,
    /// Also write the table as bench.md and bench.csv, and the report as bench.json, into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub quiet: bool,
}

/// The table's columns: the Markdown header, the CSV header, and the
/// digits shown in Markdown (the CSV has every digit).
const COLUMNS: [(&str, &str, usize); 13] = [
    ("t_h s", "t_h_s", 2),
    ("coarse step ms", "coarse_step_ms", 2),
    ("freq_err mean %", "freq_err_mean_pct", 1),
    ("max %", "freq_err_max_pct", 1),
    ("MAC<0.5", "mac_below_0_5", 0),
    ("static_err", "static_err", 3),
    ("traj_err", "traj_err", 3),
    ("initial state", "initial_err", 3),
    ("traj_err T1", "traj_err_first_period", 3),
    ("0-0.25 s", "traj_err_0_25s", 3),
    ("0-0.5 s", "traj_err_0_5s", 3),
    ("0-1 s", "traj_err_1s", 3),
    ("envelope_err", "envelope_err", 3),
];

/// One method's row: its label, the values of `COLUMNS`, why its coarse
/// simulation failed (if it did).
fn rows(report: &BenchReport) -> Vec<(String, [Option<f64>; 13], Option<String>)> {
    report
        .methods
        .iter()
        .map(|m| {
            let t = m.trajectory.as_ref();
            let horizon =
                |until: f64| t.and_then(|t| t.horizons.iter().find(|h| h.until_s == until).map(|h| h.traj_err));
            let values = [
                Some(m.t_h_s),
                m.step_ms,
                Some(100.0 * m.freq_err_mean),
                Some(100.0 * m.freq_err_max),
                Some(m.unreliable_pairs as f64),
                m.static_err,
                m.traj_err,
                t.map(|t| t.initial_err),
                t.map(|t| t.traj_err_first_period),
                horizon(0.25),
                horizon(0.5),
                horizon(1.0),
                t.map(|t| t.envelope_err),
            ];
            (m.label.clone(), values, m.error.clone())
        })
        .collect()
}

/// The summary line and the table, as Markdown.
fn markdown(report: &BenchReport) -> String {
    let opt = |x: Option<f64>, digits: usize| x.map_or("-".to_string(), |v| format!("{v:.digits$}"));
    let mut out = format!(
        "{}: {} fine -> {} coarse elements; fine step {} ms (one thread)\n\n| method |",
        report.scene,
        report.fine_elements,
        report.coarse_elements,
        opt(report.fine.step_ms, 1)
    );
    for (title, _, _) in COLUMNS {
        out.push_str(&format!(" {title} |"));
    }
    out.push_str(&format!("\n|---|{}\n", "---|".repeat(COLUMNS.len())));
    for (label, values, error) in rows(report) {
        out.push_str(&format!("| {label} |"));
        for (v, (_, _, digits)) in values.iter().zip(COLUMNS) {
            out.push_str(&format!(" {} |", opt(*v, digits)));
        }
        if let Some(e) = error {
            out.push_str(&format!(" coarse simulation failed: {e}"));
        }
        out.push('\n');
    }
    out
}

/// The table as CSV (RFC 4180), every digit, empty cells for no value.
fn csv(report: &BenchReport) -> String {
    let quote = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
    let mut out = String::from("scene,method");
    for (_, name, _) in COLUMNS {
        out.push_str(&format!(",{name}"));
    }
    out.push_str(",error\n");
    for (label, values, error) in rows(report) {
        out.push_str(&format!("{},{}", quote(&report.scene), quote(&label)));
        for v in values {
            out.push_str(&v.map_or(",".to_string(), |v| format!(",{v}")));
        }
        out.push_str(&format!(",{}\n", error.as_deref().map_or(String::new(), quote)));
    }
    out
}

pub fn run(args: &BenchArgs) -> Result<(), Failure> {
    let job = scene_job(&args.scene, args.fine_cells).map_err(|e| Failure::Input(e.to_string()))?;
    let variants = variants(&args.methods).map_err(Failure::Input)?;
    let bar = StageBar::new(args.quiet);
    let report = bench::bench(&args.scene, &job, &variants, &|s, f| bar.update(s, f));
    bar.finish();
    let report = report.map_err(|e| Failure::Runtime(e.to_string()))?;
    let json = serde_json::to_string_pretty(&report).map_err(|e| Failure::Runtime(e.to_string()))?;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).map_err(|e| Failure::Runtime(format!("{}: {e}", dir.display())))?;
        write_text(&markdown(&report), Some(&dir.join("bench.md")))?;
        write_text(&csv(&report), Some(&dir.join("bench.csv")))?;
        write_text(&json, Some(&dir.join("bench.json")))?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{}", markdown(&report));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accuracy::bench::{FineRow, MethodRow};

    fn report() -> BenchReport {
        let row = |label: &str, step_ms: Option<f64>, error: Option<&str>| MethodRow {
            label: label.into(),
            name: crate::job::MethodName::Average,
            t_h_s: 1.25,
            step_ms,
            freq_err_mean: 0.1234,
            freq_err_max: 0.5,
            unreliable_pairs: 2,
            static_err: Some(0.0421),
            traj_err: None,
            trajectory: None,
            error: error.map(str::to_string),
        };
        BenchReport {
            scene: "bar-sag".into(),
            fine_elements: 10,
            coarse_elements: 5,
            fine: FineRow {
                step_ms: Some(3.0),
                static_s: 0.0,
            },
            methods: vec![
                row("average", Some(0.5), None),
                row("x, \"quoted\"", None, Some("diverged")),
            ],
        }
    }

    #[test]
    fn markdown_and_csv_have_one_row_per_method_and_every_column() {
        let r = report();
        let md = markdown(&r);
        let table: Vec<&str> = md.lines().filter(|l| l.starts_with('|')).collect();
        assert_eq!(table.len(), 2 + r.methods.len(), "{md}");
        assert!(
            table.iter().all(|l| l.matches('|').count() >= COLUMNS.len() + 2),
            "{md}"
        );
        assert!(
            table[2].starts_with("| average | 1.25 | 0.50 | 12.3 | 50.0 | 2 | 0.042 | - |"),
            "{md}"
        );
        assert!(md.contains("coarse simulation failed: diverged"));
        let csv = csv(&r);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 1 + r.methods.len(), "{csv}");
        assert_eq!(lines[0].split(',').count(), COLUMNS.len() + 3);
        assert!(
            lines[1].starts_with("\"bar-sag\",\"average\",1.25,0.5,12.34,50,2,0.0421,,"),
            "{csv}"
        );
        // the label's comma and quotes are quoted, so the row still has every column
        assert!(
            lines[2].starts_with("\"bar-sag\",\"x, \"\"quoted\"\"\",1.25,,"),
            "{csv}"
        );
        assert!(lines[2].ends_with(",\"diverged\""), "{csv}");
    }
}
