//! Vega `.bou` fixed-vertex lists: 1-based vertex numbers separated by
//! commas and/or whitespace over any number of lines (trailing commas as in
//! Vega's examples); `#` starts a comment line.

use super::FormatError;
use super::lines::{Comments, Cursor};

/// Reads a `.bou` text; returns 0-based vertex indices in file order.
/// With `num_vertices`, numbers past the mesh are errors on their line.
pub fn read(file: &str, text: &str, num_vertices: Option<usize>) -> Result<Vec<usize>, FormatError> {
    let mut cur = Cursor::of_text(file, text, Comments::LeadingHash);
    let mut out = Vec::new();
    while let Some(l) = cur.next_line() {
        let f = l.fields();
        for k in 0..f.len() {
            let v: usize = l.num(&f, k, "vertex number")?;
            if v == 0 {
                return Err(l.error("vertex number 0: .bou numbers are 1-based"));
            }
            if let Some(n) = num_vertices
                && v > n
            {
                return Err(l.error(format!("vertex {v} does not exist (the mesh has {n} vertices)")));
            }
            out.push(v - 1);
        }
    }
    if out.is_empty() {
        return Err(cur.eof("no vertex numbers"));
    }
    Ok(out)
}

/// Writes 0-based `vertices` as a `.bou` text (1-based, 8 per line).
pub fn write(vertices: &[usize]) -> String {
    let mut s = String::new();
    for chunk in vertices.chunks(8) {
        let line: Vec<String> = chunk.iter().map(|v| (v + 1).to_string()).collect();
        s.push_str(&line.join(","));
        s.push_str(",\n");
    }
    s
}
