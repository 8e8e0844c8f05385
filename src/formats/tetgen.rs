//! TetGen `.node` + `.ele`. `#` starts a comment anywhere on a line.
//! Numbering is 0- or 1-based, as the first point's number says (TetGen's
//! own rule); the `.ele` must use the same base. The first element attribute
//! (TetGen's region attribute, `-A`) is the tet's group; it must be an
//! integer. 10-node tets keep their 4 corners. TetGen's orientation
//! convention (the sign of its orient3d) need not match ours, so every
//! negatively oriented tet has its last two vertices swapped.

use std::collections::HashMap;

use super::lines::{Comments, Cursor};
use super::{FormatError, ImportedMesh};

/// Reads a `.node` text (`node_file`) and its `.ele` (`ele_file`).
pub fn read(node_file: &str, node_text: &str, ele_file: &str, ele_text: &str) -> Result<ImportedMesh, FormatError> {
    let nodes = read_nodes(node_file, node_text)?;
    let (tets, groups) = read_tets(ele_file, ele_text, &nodes)?;
    Ok(ImportedMesh::from_groups(nodes.vertices, tets, groups))
}

/// The points of a `.node` file, with the base of their numbering.
struct Nodes {
    vertices: Vec<[f64; 3]>,
    /// Point number -> vertex index.
    index: HashMap<i64, usize>,
    base: i64,
}

/// The `.node` text: header, then the declared points, numbered
/// consecutively from 0 or 1.
fn read_nodes(node_file: &str, node_text: &str) -> Result<Nodes, FormatError> {
    let mut cur = Cursor::of_text(node_file, node_text, Comments::TrailingHash);
    let head = cur.expect("the header `points 3 attributes markers`")?;
    let f = head.fields();
    let n: usize = head.num(&f, 0, "number of points")?;
    let dim: usize = head.num(&f, 1, "dimension")?;
    if dim != 3 {
        return Err(head.error(format!("dimension {dim}: only 3 is supported")));
    }
    let nattr: usize = if f.len() > 2 {
        head.num(&f, 2, "number of attributes")?
    } else {
        0
    };
    let nmark: usize = if f.len() > 3 {
        head.num(&f, 3, "boundary marker flag")?
    } else {
        0
    };
    let mut vertices = Vec::with_capacity(cur.capacity_for(n));
    let mut index: HashMap<i64, usize> = HashMap::new();
    let mut base = 0i64;
    for i in 0..n {
        let l = cur.expect(&format!("point {} of the {n} declared on line {}", i + 1, head.number))?;
        let pf = l.fields();
        if pf.len() != 4 + nattr + nmark.min(1) {
            return Err(l.error(format!(
                "a point line has {} fields (number, x, y, z, {nattr} attributes, {} markers), got {}",
                4 + nattr + nmark.min(1),
                nmark.min(1),
                pf.len()
            )));
        }
        let id: i64 = l.num(&pf, 0, "point number")?;
        if i == 0 {
            base = id;
            if base != 0 && base != 1 {
                return Err(l.error(format!("the first point is number {id}: TetGen numbers from 0 or 1")));
            }
        }
        if id != base + i as i64 {
            return Err(l.error(format!("point number {id}, expected {} (consecutive)", base + i as i64)));
        }
        vertices.push([l.coord(&pf, 1, "x")?, l.coord(&pf, 2, "y")?, l.coord(&pf, 3, "z")?]);
        index.insert(id, i);
    }
    if let Some(extra) = cur.next_line() {
        return Err(extra.error(format!("more points than the {n} declared on line {}", head.number)));
    }

    Ok(Nodes { vertices, index, base })
}

/// The `.ele` text: header, then the declared tets (their corners as
/// vertex indices, the region attribute as group).
fn read_tets(ele_file: &str, ele_text: &str, nodes: &Nodes) -> Result<(Vec<[usize; 4]>, Vec<i64>), FormatError> {
    let (n, base, index) = (nodes.vertices.len(), nodes.base, &nodes.index);
    let mut cur = Cursor::of_text(ele_file, ele_text, Comments::TrailingHash);
    let head = cur.expect("the header `tets nodes-per-tet attributes`")?;
    let f = head.fields();
    let m: usize = head.num(&f, 0, "number of tets")?;
    let per: usize = head.num(&f, 1, "nodes per tet")?;
    if per != 4 && per != 10 {
        return Err(head.error(format!("{per} nodes per tet: TetGen writes 4 or 10")));
    }
    let nattr: usize = if f.len() > 2 {
        head.num(&f, 2, "number of attributes")?
    } else {
        0
    };
    let mut tets = Vec::with_capacity(cur.capacity_for(m));
    let mut groups = Vec::with_capacity(cur.capacity_for(m));
    for i in 0..m {
        let l = cur.expect(&format!("tet {} of the {m} declared on line {}", i + 1, head.number))?;
        let ef = l.fields();
        if ef.len() != 1 + per + nattr {
            return Err(l.error(format!(
                "a tet line has {} fields (number, {per} nodes, {nattr} attributes), got {}",
                1 + per + nattr,
                ef.len()
            )));
        }
        let mut t = [0usize; 4];
        for k in 0..4 {
            let v: i64 = l.num(&ef, 1 + k, "node number")?;
            t[k] = *index.get(&v).ok_or_else(|| {
                l.error(format!(
                    "node {v} does not exist (the .node file has {n} points from {base})"
                ))
            })?;
        }
        let group = if nattr > 0 {
            let a: f64 = l.num(&ef, 1 + per, "region attribute")?;
            if a.fract() != 0.0 || !a.is_finite() {
                return Err(l.error(format!("region attribute {a} is not an integer")));
            }
            a as i64
        } else {
            0
        };
        tets.push(t);
        groups.push(group);
    }
    if let Some(extra) = cur.next_line() {
        return Err(extra.error(format!("more tets than the {m} declared on line {}", head.number)));
    }
    Ok((tets, groups))
}

/// Writes (`.node`, `.ele`) texts, 1-based, the group as region attribute.
pub fn write(mesh: &ImportedMesh) -> (String, String) {
    use std::fmt::Write;
    let mut node = String::new();
    let _ = writeln!(node, "# written by homogenizer\n{} 3 0 0", mesh.vertices.len());
    for (i, p) in mesh.vertices.iter().enumerate() {
        let _ = writeln!(node, "{} {} {} {}", i + 1, p[0], p[1], p[2]);
    }
    let mut ele = String::new();
    let _ = writeln!(ele, "# written by homogenizer\n{} 4 1", mesh.tets.len());
    for (i, t) in mesh.tets.iter().enumerate() {
        let g = mesh.groups.get(i).copied().unwrap_or(0);
        let _ = writeln!(ele, "{} {} {} {} {} {g}", i + 1, t[0] + 1, t[1] + 1, t[2] + 1, t[3] + 1);
    }
    (node, ele)
}
