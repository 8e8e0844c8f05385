//! `homogenizer export RESULT.json --vtk OUT.vtu`: the coarse mesh with the
//! fitted tensors as cell data, for ParaView.

use std::path::PathBuf;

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

pub fn run(args: &ExportArgs) -> Result<(), Failure> {
    let text =
        std::fs::read_to_string(&args.result).map_err(|e| Failure::Input(format!("{}: {e}", args.result.display())))?;
    let result: HomogenizationResult = serde_json::from_str(&text)
        .map_err(|e| Failure::Input(format!("{}: not a result JSON: {e}", args.result.display())))?;
    super::write_text_file(
        &args.vtk,
        &vtu::write_coarse(&result.coarse_mesh.vertices, &result.coarse_mesh.tets, &result.elements),
    )
}
