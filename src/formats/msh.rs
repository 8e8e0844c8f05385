//! Gmsh `.msh`, ASCII, versions 4.1 and 2.2: linear tetrahedra (element
//! type 4), each with its physical group (the volume entity's first physical
//! tag in 4.1, the first tag in 2.2; 0 when there is none).
//!
//! Points, lines and triangles (boundary elements Gmsh writes alongside) are
//! skipped; higher-order tets are refused rather than silently linearised.
//! Sections this reader does not use are skipped, as the Gmsh format
//! specifies ("any section with an unrecognized header is ignored"), but
//! each must be closed by its `$End...`. Tets come out in element-tag order. Gmsh numbers tets positively
//! (its reference tet has det > 0); negative ones are swapped anyway.

use std::collections::HashMap;

use super::lines::{Comments, Cursor, Line};
use super::{FormatError, ImportedMesh};

/// Gmsh element types that are tetrahedra.
const TET4: usize = 4;
const HIGHER_ORDER_TETS: [usize; 4] = [11, 29, 30, 31];

/// Number of nodes of the Gmsh element types we may meet and skip.
fn nodes_of_type(t: usize) -> Option<usize> {
    Some(match t {
        15 => 1,
        1 => 2,
        2 => 3,
        3 => 4,
        4 => 4,
        5 => 8,
        6 => 6,
        7 => 5,
        8 => 3,
        9 => 6,
        10 => 9,
        11 => 10,
        _ => return None,
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MshVersion {
    V41,
    V22,
}

struct Reader {
    cur: Cursor,
}

impl Reader {
    /// The next line inside a section, refusing the section's end.
    fn data(&mut self, what: &str, section: &str) -> Result<Line, FormatError> {
        let l = self.cur.expect(what)?;
        if l.text.starts_with('$') {
            return Err(l.error(format!("{section} ends early: expected {what}, found {}", l.text)));
        }
        Ok(l)
    }

    fn end(&mut self, section: &str) -> Result<(), FormatError> {
        let want = format!("$End{section}");
        let l = self.cur.expect(&want)?;
        if l.text != want {
            return Err(l.error(format!(
                "expected {want} (more entries than declared?), found {:?}",
                l.text
            )));
        }
        Ok(())
    }
}

/// What the sections say, before node tags are resolved.
#[derive(Default)]
struct Sections {
    version: Option<MshVersion>,
    volume_group: HashMap<i64, i64>,
    vertices: Vec<[f64; 3]>,
    node_index: HashMap<i64, usize>,
    have_nodes: bool,
    /// (line, element tag, node tags, group)
    raw_tets: Vec<(Line, i64, [i64; 4], i64)>,
    have_elements: bool,
}

/// Reads a `.msh` text named `file`.
pub fn read(file: &str, text: &str) -> Result<ImportedMesh, FormatError> {
    let mut r = Reader {
        cur: Cursor::of_text(file, text, Comments::None),
    };
    let mut s = Sections::default();
    while let Some(head) = r.cur.next_line() {
        let Some(section) = head.text.strip_prefix('$') else {
            return Err(head.error(format!("unexpected line {:?} outside any $Section", head.text)));
        };
        let section = section.to_string();
        if section != "MeshFormat" && s.version.is_none() {
            return Err(head.error(format!("${section} before $MeshFormat")));
        }
        match section.as_str() {
            "MeshFormat" => s.mesh_format(&mut r)?,
            "Entities" if s.version == Some(MshVersion::V41) => s.entities(&mut r)?,
            "Nodes" => s.nodes(&mut r, &head)?,
            "Elements" => s.elements(&mut r, &head)?,
            // skipped as the Gmsh format says; it must still be closed
            _ => skip(&mut r, &section)?,
        }
    }
    s.into_mesh(&r)
}

/// A section this reader does not use, up to its `$End...`.
fn skip(r: &mut Reader, section: &str) -> Result<(), FormatError> {
    let want = format!("$End{section}");
    loop {
        let l = r.cur.expect(&want)?;
        if l.text == want {
            return Ok(());
        }
    }
}

impl Sections {
    /// `$MeshFormat`: `version file-type data-size` (4.1 or 2.2, ASCII).
    fn mesh_format(&mut self, r: &mut Reader) -> Result<(), FormatError> {
        let l = r.data("`version file-type data-size`", "$MeshFormat")?;
        let f = l.fields();
        self.version = Some(match f.first().copied() {
            Some("4.1") => MshVersion::V41,
            Some("2.2") | Some("2.1") | Some("2") | Some("2.0") => MshVersion::V22,
            other => {
                return Err(l.error(format!(
                    "msh version {}: only 4.1 and 2.2 are supported (Gmsh: -format msh41 or msh22)",
                    other.unwrap_or("")
                )));
            }
        });
        let ft: usize = l.num(&f, 1, "file type")?;
        if ft != 0 {
            return Err(l.error("binary .msh is not supported: save as ASCII (file type 0)"));
        }
        r.end("MeshFormat")?;
        Ok(())
    }

    /// `$Entities` (4.1): each volume entity's first physical tag.
    fn entities(&mut self, r: &mut Reader) -> Result<(), FormatError> {
        let l = r.data("the entity counts", "$Entities")?;
        let f = l.fields();
        let mut counts = [0usize; 4];
        for k in 0..4 {
            counts[k] = l.num(&f, k, "entity count")?;
        }
        for _ in 0..counts[0].saturating_add(counts[1]).saturating_add(counts[2]) {
            r.data("a point, curve or surface entity", "$Entities")?;
        }
        for _ in 0..counts[3] {
            let l = r.data("a volume entity", "$Entities")?;
            let f = l.fields();
            let tag: i64 = l.num(&f, 0, "volume tag")?;
            let nphys: usize = l.num(&f, 7, "number of physical tags")?;
            let group = if nphys > 0 { l.num(&f, 8, "physical tag")? } else { 0 };
            self.volume_group.insert(tag, group);
        }
        r.end("Entities")?;
        Ok(())
    }

    /// `$Nodes`: 4.1's entity blocks (tags, then coordinates) or 2.2's
    /// `id x y z` lines.
    fn nodes(&mut self, r: &mut Reader, head: &Line) -> Result<(), FormatError> {
        if self.have_nodes {
            return Err(head.error("a second $Nodes section"));
        }
        self.have_nodes = true;
        let l = r.data("the node count", "$Nodes")?;
        let f = l.fields();
        let (vertices, node_index) = (&mut self.vertices, &mut self.node_index);
        let mut add = |l: &Line, tag: i64, p: [f64; 3]| {
            if node_index.insert(tag, vertices.len()).is_some() {
                return Err(l.error(format!("node {tag} defined twice")));
            }
            vertices.push(p);
            Ok(())
        };
        let declared: usize;
        if self.version == Some(MshVersion::V41) {
            let blocks: usize = l.num(&f, 0, "number of entity blocks")?;
            declared = l.num(&f, 1, "number of nodes")?;
            for _ in 0..blocks {
                let b = r.data("a node block header `dim tag parametric count`", "$Nodes")?;
                let bf = b.fields();
                let parametric: usize = b.num(&bf, 2, "parametric flag")?;
                if parametric != 0 {
                    return Err(b.error("parametric nodes are not supported"));
                }
                let n: usize = b.num(&bf, 3, "number of nodes in the block")?;
                let mut tags = Vec::with_capacity(r.cur.capacity_for(n));
                for _ in 0..n {
                    let t = r.data("a node tag", "$Nodes")?;
                    let tf = t.fields();
                    tags.push(t.num::<i64>(&tf, 0, "node tag")?);
                }
                for tag in tags {
                    let c = r.data("node coordinates `x y z`", "$Nodes")?;
                    let cf = c.fields();
                    let p = [c.coord(&cf, 0, "x")?, c.coord(&cf, 1, "y")?, c.coord(&cf, 2, "z")?];
                    add(&c, tag, p)?;
                }
            }
        } else {
            declared = l.num(&f, 0, "number of nodes")?;
            for _ in 0..declared {
                let c = r.data("a node line `id x y z`", "$Nodes")?;
                let cf = c.fields();
                let tag: i64 = c.num(&cf, 0, "node tag")?;
                let p = [c.coord(&cf, 1, "x")?, c.coord(&cf, 2, "y")?, c.coord(&cf, 3, "z")?];
                add(&c, tag, p)?;
            }
        }
        if vertices.len() != declared {
            return Err(l.error(format!(
                "{declared} nodes declared, {} given in the blocks",
                vertices.len()
            )));
        }
        r.end("Nodes")?;
        Ok(())
    }

    /// `$Elements`: the tets of 4.1's entity blocks or of 2.2's lines,
    /// every other element type skipped.
    fn elements(&mut self, r: &mut Reader, head: &Line) -> Result<(), FormatError> {
        if self.have_elements {
            return Err(head.error("a second $Elements section"));
        }
        self.have_elements = true;
        let l = r.data("the element count", "$Elements")?;
        let f = l.fields();
        let raw_tets = &mut self.raw_tets;
        let mut tet = |l: &Line, fields: &[&str], first: usize, group: i64| -> Result<(), FormatError> {
            let tag: i64 = l.num(fields, 0, "element tag")?;
            let mut t = [0i64; 4];
            for k in 0..4 {
                t[k] = l.num(fields, first + k, "node tag")?;
            }
            raw_tets.push((l.clone(), tag, t, group));
            Ok(())
        };
        if self.version == Some(MshVersion::V41) {
            let blocks: usize = l.num(&f, 0, "number of entity blocks")?;
            let declared: usize = l.num(&f, 1, "number of elements")?;
            let mut seen = 0;
            for _ in 0..blocks {
                let b = r.data("an element block header `dim tag type count`", "$Elements")?;
                let bf = b.fields();
                let entity: i64 = b.num(&bf, 1, "entity tag")?;
                let ty: usize = b.num(&bf, 2, "element type")?;
                let n: usize = b.num(&bf, 3, "number of elements in the block")?;
                if HIGHER_ORDER_TETS.contains(&ty) {
                    return Err(b.error(format!("element type {ty}: only linear tets (type 4) are supported")));
                }
                let group = self.volume_group.get(&entity).copied().unwrap_or(0);
                for _ in 0..n {
                    let e = r.data("an element line `tag node...`", "$Elements")?;
                    seen += 1;
                    if ty == TET4 {
                        let ef = e.fields();
                        if ef.len() != 5 {
                            return Err(e.error(format!("a tet line has a tag and 4 nodes, got {} fields", ef.len())));
                        }
                        tet(&e, &ef, 1, group)?;
                    }
                }
            }
            if seen != declared {
                return Err(l.error(format!("{declared} elements declared, {seen} given in the blocks")));
            }
        } else {
            let declared: usize = l.num(&f, 0, "number of elements")?;
            for _ in 0..declared {
                let e = r.data("an element line `id type ntags tags... nodes...`", "$Elements")?;
                let ef = e.fields();
                let ty: usize = e.num(&ef, 1, "element type")?;
                let ntags: usize = e.num(&ef, 2, "number of tags")?;
                if HIGHER_ORDER_TETS.contains(&ty) {
                    return Err(e.error(format!("element type {ty}: only linear tets (type 4) are supported")));
                }
                let group = if ntags > 0 { e.num(&ef, 3, "physical tag")? } else { 0 };
                let first = 3 + ntags;
                if let Some(nn) = nodes_of_type(ty)
                    && ef.len() != first + nn
                {
                    return Err(e.error(format!(
                        "element type {ty} with {ntags} tags has {} fields, expected {}",
                        ef.len(),
                        first + nn
                    )));
                }
                if ty == TET4 {
                    tet(&e, &ef, first, group)?;
                }
            }
        }
        r.end("Elements")?;
        Ok(())
    }

    /// Node tags to indices, tets in element-tag order.
    fn into_mesh(self, r: &Reader) -> Result<ImportedMesh, FormatError> {
        let Sections {
            version,
            vertices,
            node_index,
            have_nodes,
            mut raw_tets,
            ..
        } = self;
        if version.is_none() {
            return Err(r.cur.eof("no $MeshFormat section: not a .msh file"));
        }
        if !have_nodes {
            return Err(r.cur.eof("no $Nodes section"));
        }
        if raw_tets.is_empty() {
            return Err(r.cur.eof("no tetrahedra (element type 4) in $Elements"));
        }
        // Element-tag order, which 4.1's per-entity blocks would otherwise scramble.
        raw_tets.sort_by_key(|r| r.1);
        let mut tets = Vec::with_capacity(raw_tets.len());
        let mut groups = Vec::with_capacity(raw_tets.len());
        for (l, _, t, g) in &raw_tets {
            let mut out = [0usize; 4];
            for k in 0..4 {
                out[k] = *node_index
                    .get(&t[k])
                    .ok_or_else(|| l.error(format!("node {} does not exist (not in $Nodes)", t[k])))?;
            }
            tets.push(out);
            groups.push(*g);
        }
        Ok(ImportedMesh::from_groups(vertices, tets, groups))
    }
}

/// Writes `mesh` as ASCII `.msh`. Each distinct group becomes a physical
/// group (group 0: none) on its own volume entity in 4.1.
pub fn write(mesh: &ImportedMesh, version: MshVersion) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let nv = mesh.vertices.len();
    let nt = mesh.tets.len();
    match version {
        MshVersion::V22 => {
            let _ = writeln!(s, "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n{nv}");
            for (i, p) in mesh.vertices.iter().enumerate() {
                let _ = writeln!(s, "{} {} {} {}", i + 1, p[0], p[1], p[2]);
            }
            let _ = writeln!(s, "$EndNodes\n$Elements\n{nt}");
            for (i, t) in mesh.tets.iter().enumerate() {
                let g = mesh.groups.get(i).copied().unwrap_or(0);
                let _ = writeln!(
                    s,
                    "{} 4 2 {g} {g} {} {} {} {}",
                    i + 1,
                    t[0] + 1,
                    t[1] + 1,
                    t[2] + 1,
                    t[3] + 1
                );
            }
            let _ = writeln!(s, "$EndElements");
        }
        MshVersion::V41 => {
            let mut distinct: Vec<i64> = mesh.groups.clone();
            distinct.sort_unstable();
            distinct.dedup();
            if distinct.is_empty() {
                distinct.push(0);
            }
            let _ = writeln!(
                s,
                "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Entities\n0 0 0 {}",
                distinct.len()
            );
            for (k, g) in distinct.iter().enumerate() {
                let phys = if *g == 0 { "0".to_string() } else { format!("1 {g}") };
                let _ = writeln!(s, "{} 0 0 0 0 0 0 {phys} 0", k + 1);
            }
            let _ = writeln!(s, "$EndEntities\n$Nodes\n1 {nv} 1 {nv}\n3 1 0 {nv}");
            for i in 0..nv {
                let _ = writeln!(s, "{}", i + 1);
            }
            for p in &mesh.vertices {
                let _ = writeln!(s, "{} {} {}", p[0], p[1], p[2]);
            }
            let _ = writeln!(s, "$EndNodes\n$Elements\n{} {nt} 1 {nt}", distinct.len());
            for (k, g) in distinct.iter().enumerate() {
                let members: Vec<usize> = (0..nt)
                    .filter(|&t| mesh.groups.get(t).copied().unwrap_or(0) == *g)
                    .collect();
                let _ = writeln!(s, "3 {} 4 {}", k + 1, members.len());
                for t in members {
                    let v = mesh.tets[t];
                    let _ = writeln!(s, "{} {} {} {} {}", t + 1, v[0] + 1, v[1] + 1, v[2] + 1, v[3] + 1);
                }
            }
            let _ = writeln!(s, "$EndElements");
        }
    }
    s
}
