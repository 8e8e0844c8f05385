//! VTK XML UnstructuredGrid (`.vtu`, ASCII) for looking at results in
//! ParaView: tets (VTK cell type 10) with per-cell scalars and per-point
//! 3-vectors. ASCII because it is diffable and every VTK reader takes it.
//!
//! Values VTK cannot hold meaningfully are written as numbers with a fixed
//! meaning instead of NaN: a missing condition number (C not positive
//! definite) or fit residual (no samples) is written as -1.

use std::fmt::Write;

use crate::fit::CoarseElement;
use crate::material::ElasticityTensor;

/// VTK_TETRA.
const VTK_TETRA: u8 = 10;

/// Written for a quantity that is absent (`null` in the result JSON).
pub const MISSING: f64 = -1.0;

/// A per-point field of 3-vectors, flattened `[x0, y0, z0, x1, ...]`.
pub struct PointVectors<'a> {
    pub name: String,
    pub values: &'a [f64],
}

/// A per-cell scalar field.
pub struct CellScalars {
    pub name: String,
    pub values: Vec<f64>,
}

fn num(x: f64) -> String {
    if x.is_finite() { format!("{x:e}") } else { "0".into() }
}

/// The `.vtu` text of a tet mesh with its fields. Point fields must have
/// 3 values per vertex and cell fields one per tet.
pub fn write(vertices: &[[f64; 3]], tets: &[[usize; 4]], points: &[PointVectors], cells: &[CellScalars]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n<UnstructuredGrid>\n<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
        vertices.len(),
        tets.len()
    );
    let _ = writeln!(s, "<PointData>");
    for f in points {
        debug_assert_eq!(f.values.len(), 3 * vertices.len(), "{}", f.name);
        let _ = writeln!(
            s,
            "<DataArray type=\"Float64\" Name=\"{}\" NumberOfComponents=\"3\" format=\"ascii\">",
            f.name
        );
        for v in f.values.chunks(3) {
            let _ = writeln!(s, "{}", v.iter().map(|&x| num(x)).collect::<Vec<_>>().join(" "));
        }
        let _ = writeln!(s, "</DataArray>");
    }
    let _ = writeln!(s, "</PointData>\n<CellData>");
    for f in cells {
        debug_assert_eq!(f.values.len(), tets.len(), "{}", f.name);
        let _ = writeln!(s, "<DataArray type=\"Float64\" Name=\"{}\" format=\"ascii\">", f.name);
        for chunk in f.values.chunks(6) {
            let _ = writeln!(s, "{}", chunk.iter().map(|&x| num(x)).collect::<Vec<_>>().join(" "));
        }
        let _ = writeln!(s, "</DataArray>");
    }
    let _ = writeln!(
        s,
        "</CellData>\n<Points>\n<DataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\" format=\"ascii\">"
    );
    for p in vertices {
        let _ = writeln!(s, "{} {} {}", num(p[0]), num(p[1]), num(p[2]));
    }
    let _ = writeln!(
        s,
        "</DataArray>\n</Points>\n<Cells>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">"
    );
    for t in tets {
        let _ = writeln!(s, "{} {} {} {}", t[0], t[1], t[2], t[3]);
    }
    let _ = writeln!(
        s,
        "</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">"
    );
    for chunk in (1..=tets.len()).collect::<Vec<_>>().chunks(12) {
        let _ = writeln!(
            s,
            "{}",
            chunk.iter().map(|k| (4 * k).to_string()).collect::<Vec<_>>().join(" ")
        );
    }
    let _ = writeln!(
        s,
        "</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">"
    );
    for chunk in tets.chunks(24) {
        let _ = writeln!(s, "{}", vec![VTK_TETRA.to_string(); chunk.len()].join(" "));
    }
    let _ = writeln!(s, "</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>");
    s
}

/// The names of the 21 independent entries of C (Voigt, upper triangle):
/// C11, C12, ..., C16, C22, ..., C66.
pub fn tensor_entry_names() -> Vec<(String, usize, usize)> {
    let mut out = Vec::with_capacity(21);
    for i in 0..6 {
        for j in i..6 {
            out.push((format!("C{}{}", i + 1, j + 1), i, j));
        }
    }
    out
}

/// A coarse mesh with, per element (`elements`, one per tet): C11..C66, `density`,
/// `min_eigenvalue`, `max_eigenvalue` (of C in Mandel form, the scalar
/// stiffness to colour by), `condition_number` and `fit_residual` (the
/// relative residual; -1 when absent, see [`MISSING`]).
pub fn write_coarse(vertices: &[[f64; 3]], tets: &[[usize; 4]], elements: &[CoarseElement]) -> String {
    let el = elements;
    let mut cells: Vec<CellScalars> = tensor_entry_names()
        .into_iter()
        .map(|(name, i, j)| CellScalars {
            name,
            values: el.iter().map(|e| e.elasticity[i][j]).collect(),
        })
        .collect();
    let scalar = |name: &str, f: &dyn Fn(&CoarseElement) -> f64| CellScalars {
        name: name.into(),
        values: el.iter().map(f).collect(),
    };
    cells.push(scalar("density", &|e| e.density));
    cells.push(scalar("min_eigenvalue", &|e| e.fit.min_eigenvalue));
    cells.push(scalar("max_eigenvalue", &|e| {
        ElasticityTensor::from_rows(&e.elasticity).eigenvalues()[5]
    }));
    cells.push(scalar("condition_number", &|e| {
        e.fit.condition_number.unwrap_or(MISSING)
    }));
    cells.push(scalar("fit_residual", &|e| e.fit.relative_residual.unwrap_or(MISSING)));
    write(vertices, tets, &[], &cells)
}
