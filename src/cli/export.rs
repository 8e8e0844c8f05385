//! `homogenizer export RESULT.json --vtk OUT.vtu`: the coarse mesh with the
//! fitted tensors as cell data, for ParaView.

use std::path::{Path, PathBuf};

use super::Failure;
use crate::formats::vtu;
use crate::result::HomogenizationResult;

#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// A result JSON written by `homogenizer run`.
    pub result: PathBuf,
    /// Output .vtu file.
    #[arg(long)]
    pub vtk: PathBuf,
}

/// Writes text atomically (temp file + rename).
pub fn write_text(path: &Path, text: &str) -> Result<(), Failure> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| Failure::Runtime(format!("{}: {e}", path.display())))
}

pub fn run(args: &ExportArgs) -> Result<(), Failure> {
    let text =
        std::fs::read_to_string(&args.result).map_err(|e| Failure::Input(format!("{}: {e}", args.result.display())))?;
    let result: HomogenizationResult = serde_json::from_str(&text)
        .map_err(|e| Failure::Input(format!("{}: not a result JSON: {e}", args.result.display())))?;
    write_text(
        &args.vtk,
        &vtu::write_coarse(&result.coarse_mesh.vertices, &result.coarse_mesh.tets, &result.elements),
    )
}
