//! Vega FEM `.veg` (`VolumetricMesh::loadFromAscii`), TET elements only.
//!
//! Read as Vega reads it:
//! - `#` at the start of a line is a comment; `*INCLUDE name` is replaced by
//!   the named file's lines (names relative to the main file, as Vega does).
//! - Vertex numbers are 1-based unless some vertex line has index 0; element
//!   numbers (in `*SET`s) likewise, from the element lines.
//! - `*MATERIAL name` + `ENU, density, E, nu`; `*SET name` + comma-separated
//!   element numbers; `*REGION` + `set, material`. The built-in set
//!   `allElements` holds every element. Regions apply in order, so a later
//!   region wins for an element in several.
//! - Elements in no region get, as in Vega, the last material of the file,
//!   or when the file has none Vega's default (E 1e9 Pa, ν 0.45, ρ 1000).
//!
//! Vega does not care about orientation (it takes |V|); its models mix
//! both, so negatively oriented tets get their last two vertices swapped.
//! Where Vega silently ignores a malformed line, we report it: a bad mesh
//! should fail at import, not as a strange simulation.

use std::collections::HashMap;
use std::rc::Rc;

use super::lines::{Comments, Cursor, Line, split};
use super::{FormatError, ImportedMesh, IncludeFn, orient_positive};
use crate::material::IsotropicMaterial;

/// Vega's `VolumetricMesh::E_default`, `nu_default`, `density_default`.
pub const VEGA_DEFAULT_MATERIAL: IsotropicMaterial = IsotropicMaterial {
    youngs_modulus: 1e9,
    poisson_ratio: 0.45,
    density: 1000.0,
};

/// Nested `*INCLUDE`s deeper than this are taken for a cycle.
const MAX_INCLUDE_DEPTH: usize = 16;

/// Reads a `.veg` text named `file`; `includes` supplies `*INCLUDE`d files.
pub fn read(file: &str, text: &str, includes: IncludeFn) -> Result<ImportedMesh, FormatError> {
    let name: Rc<str> = Rc::from(file);
    let mut lines = Vec::new();
    expand(&name, text, includes, 0, &mut lines)?;
    let end = text.lines().count() + 1;
    parse(Cursor::new(lines, name, end))
}

/// The lines of `text` with every `*INCLUDE` replaced by the included lines.
fn expand(
    file: &Rc<str>,
    text: &str,
    includes: IncludeFn,
    depth: usize,
    out: &mut Vec<Line>,
) -> Result<(), FormatError> {
    for line in split(file, text, Comments::LeadingHash) {
        let Some(target) = line.text.strip_prefix("*INCLUDE") else {
            out.push(line);
            continue;
        };
        let target = target.trim();
        if target.is_empty() {
            return Err(line.error("*INCLUDE without a file name"));
        }
        if depth >= MAX_INCLUDE_DEPTH {
            return Err(line.error(format!(
                "*INCLUDE {target}: nested more than {MAX_INCLUDE_DEPTH} deep (a cycle?)"
            )));
        }
        let (inc_name, inc_text) = includes(target).map_err(|why| line.error(format!("*INCLUDE {target}: {why}")))?;
        expand(&Rc::from(inc_name.as_str()), &inc_text, includes, depth + 1, out)?;
    }
    Ok(())
}

struct RawSet {
    line: Line,
    members: Vec<(Line, usize)>,
}

struct RawRegion {
    line: Line,
    set: String,
    material: String,
}

fn is_section(l: &Line) -> bool {
    l.text.starts_with('*')
}

/// What the sections say, before vertex and element numbers and the
/// regions are resolved.
#[derive(Default)]
struct Sections {
    vertices: Option<Vec<[f64; 3]>>,
    zero_based_vertices: bool,
    raw_tets: Vec<(Line, [usize; 4])>,
    have_elements: bool,
    zero_based_elements: bool,
    materials: Vec<IsotropicMaterial>,
    names: Vec<String>,
    sets: Vec<(String, RawSet)>,
    regions: Vec<RawRegion>,
}

fn parse(mut cur: Cursor) -> Result<ImportedMesh, FormatError> {
    let mut s = Sections::default();
    while let Some(head) = cur.next_line() {
        let keyword = head.text.split([' ', '\t', ',']).next().unwrap_or("");
        let rest = head.text[keyword.len()..].trim().trim_start_matches(',').trim();
        match keyword {
            "*VERTICES" => s.vertices(&mut cur, &head)?,
            "*ELEMENTS" => s.elements(&mut cur, &head)?,
            "*MATERIAL" => s.material(&mut cur, &head, rest)?,
            "*SET" => s.set(&mut cur, &head, rest)?,
            "*REGION" => s.region(&mut cur)?,
            _ if is_section(&head) => {
                return Err(head.error(format!(
                    "unknown section {keyword} (known: *VERTICES, *ELEMENTS, *MATERIAL, *SET, *REGION, *INCLUDE)"
                )));
            }
            _ => return Err(head.error(format!("unexpected line {:?} outside any section", head.text))),
        }
    }
    s.into_mesh(&cur)
}

/// A material or set name is one word: a `*REGION` line names both as
/// `set, material`, so a name with a blank or a comma could not be read
/// back from the `.veg` this crate writes (found by the fuzzer).
fn one_word_name(head: &Line, what: &str, name: &str) -> Result<(), FormatError> {
    if name.contains(|c: char| c.is_whitespace() || c == ',') {
        return Err(head.error(format!(
            "{what} name {name:?} has a blank or a comma: a name is one word (a *REGION line is `set, material`)"
        )));
    }
    Ok(())
}

impl Sections {
    /// `*VERTICES`: the count line `N 3 0 0`, then `index x y z` lines.
    fn vertices(&mut self, cur: &mut Cursor, head: &Line) -> Result<(), FormatError> {
        if self.vertices.is_some() {
            return Err(head.error("a second *VERTICES section"));
        }
        let count_line = cur.expect("the vertex count line `N 3 0 0` after *VERTICES")?;
        let n: usize = count_line.num(&count_line.fields(), 0, "vertex count")?;
        let mut vs = Vec::with_capacity(cur.capacity_for(n));
        while cur.peek().is_some_and(|l| !is_section(l)) {
            let l = cur.next_line().expect("peeked");
            if vs.len() == n {
                return Err(l.error(format!(
                    "more vertices than the {n} declared on line {}",
                    count_line.number
                )));
            }
            let f = l.fields();
            let index: i64 = l.num(&f, 0, "vertex number")?;
            if index == 0 {
                self.zero_based_vertices = true;
            }
            let p = [l.coord(&f, 1, "x")?, l.coord(&f, 2, "y")?, l.coord(&f, 3, "z")?];
            vs.push(p);
        }
        if vs.len() != n {
            return Err(count_mismatch(cur, "vertices", n, vs.len(), &count_line));
        }
        self.vertices = Some(vs);
        Ok(())
    }

    /// `*ELEMENTS`: `TET`, the count line `M 4 0`, then `index v0 v1 v2 v3`.
    fn elements(&mut self, cur: &mut Cursor, head: &Line) -> Result<(), FormatError> {
        if self.have_elements {
            return Err(head.error("a second *ELEMENTS section"));
        }
        if self.vertices.is_none() {
            return Err(head.error("*ELEMENTS before *VERTICES"));
        }
        self.have_elements = true;
        let kind = cur.expect("the element type (TET) after *ELEMENTS")?;
        if kind.text != "TET" {
            return Err(kind.error(format!("element type {:?}: only TET is supported", kind.text)));
        }
        let count_line = cur.expect("the element count line `M 4 0`")?;
        let f = count_line.fields();
        let m: usize = count_line.num(&f, 0, "element count")?;
        if let Some(per) = f.get(1)
            && *per != "4"
        {
            return Err(count_line.error(format!("{per} vertices per element: a TET has 4")));
        }
        while cur.peek().is_some_and(|l| !is_section(l)) {
            let l = cur.next_line().expect("peeked");
            if self.raw_tets.len() == m {
                return Err(l.error(format!(
                    "more elements than the {m} declared on line {}",
                    count_line.number
                )));
            }
            let f = l.fields();
            let index: i64 = l.num(&f, 0, "element number")?;
            if index == 0 {
                self.zero_based_elements = true;
            }
            if f.len() > 5 {
                return Err(l.error(format!("{} vertex numbers: a TET has 4", f.len() - 1)));
            }
            let mut t = [0usize; 4];
            for k in 0..4 {
                t[k] = l.num(&f, k + 1, "vertex number")?;
            }
            self.raw_tets.push((l, t));
        }
        if self.raw_tets.len() != m {
            return Err(count_mismatch(cur, "elements", m, self.raw_tets.len(), &count_line));
        }
        Ok(())
    }

    /// `*MATERIAL name`: `ENU, density, E, nu`.
    fn material(&mut self, cur: &mut Cursor, head: &Line, rest: &str) -> Result<(), FormatError> {
        if rest.is_empty() {
            return Err(head.error("*MATERIAL without a name"));
        }
        one_word_name(head, "material", rest)?;
        let spec = cur.expect("`ENU, density, E, nu` after *MATERIAL")?;
        let f = spec.fields();
        if f.first() != Some(&"ENU") {
            return Err(spec.error(format!(
                "material type {:?}: only ENU (isotropic E, nu) is supported",
                f.first().unwrap_or(&"")
            )));
        }
        if f.len() != 4 {
            return Err(spec.error(format!("ENU takes 3 numbers (density, E, nu), got {}", f.len() - 1)));
        }
        let m = IsotropicMaterial {
            density: spec.coord(&f, 1, "density")?,
            youngs_modulus: spec.coord(&f, 2, "Young's modulus E")?,
            poisson_ratio: spec.coord(&f, 3, "Poisson ratio nu")?,
        };
        if !(m.youngs_modulus > 0.0 && m.poisson_ratio > -1.0 && m.poisson_ratio < 0.5 && m.density > 0.0) {
            return Err(spec.error(format!(
                "material {rest}: need E > 0, -1 < nu < 0.5, density > 0 (got E {}, nu {}, density {})",
                m.youngs_modulus, m.poisson_ratio, m.density
            )));
        }
        if self.names.iter().any(|n| n == rest) {
            return Err(head.error(format!("material {rest} defined twice")));
        }
        self.materials.push(m);
        self.names.push(rest.to_string());
        Ok(())
    }

    /// `*SET name`: comma-separated element numbers up to the next section.
    fn set(&mut self, cur: &mut Cursor, head: &Line, rest: &str) -> Result<(), FormatError> {
        if rest.is_empty() {
            return Err(head.error("*SET without a name"));
        }
        one_word_name(head, "set", rest)?;
        if rest == "allElements" || self.sets.iter().any(|(n, _)| n == rest) {
            return Err(head.error(format!("set {rest} defined twice (allElements is built in)")));
        }
        let mut members = Vec::new();
        while cur.peek().is_some_and(|l| !is_section(l)) {
            let l = cur.next_line().expect("peeked");
            let f = l.fields();
            for k in 0..f.len() {
                let e: usize = l.num(&f, k, "element number")?;
                members.push((l.clone(), e));
            }
        }
        self.sets.push((
            rest.to_string(),
            RawSet {
                line: head.clone(),
                members,
            },
        ));
        Ok(())
    }

    /// `*REGION`: `set, material`.
    fn region(&mut self, cur: &mut Cursor) -> Result<(), FormatError> {
        let spec = cur.expect("`set, material` after *REGION")?;
        let f = spec.fields();
        if f.len() != 2 {
            return Err(spec.error(format!("expected `set, material`, got {:?}", spec.text)));
        }
        self.regions.push(RawRegion {
            line: spec.clone(),
            set: f[0].to_string(),
            material: f[1].to_string(),
        });
        Ok(())
    }

    /// Resolves the numbering (1-based unless an index 0 appears) and the
    /// regions into the mesh.
    fn into_mesh(self, cur: &Cursor) -> Result<ImportedMesh, FormatError> {
        let Sections {
            vertices,
            zero_based_vertices,
            raw_tets,
            have_elements,
            zero_based_elements,
            mut materials,
            mut names,
            sets,
            regions,
        } = self;
        let Some(vertices) = vertices else {
            return Err(cur.eof("no *VERTICES section"));
        };
        if !have_elements {
            return Err(cur.eof("no *ELEMENTS section"));
        }
        let nv = vertices.len();
        let vshift = usize::from(!zero_based_vertices);
        let mut tets = Vec::with_capacity(raw_tets.len());
        for (l, t) in &raw_tets {
            let mut out = [0usize; 4];
            for k in 0..4 {
                if t[k] < vshift || t[k] - vshift >= nv {
                    return Err(l.error(format!(
                        "vertex {} does not exist (the file has {nv} vertices, numbered from {vshift})",
                        t[k]
                    )));
                }
                out[k] = t[k] - vshift;
            }
            tets.push(out);
        }
        let ne = tets.len();
        let eshift = usize::from(!zero_based_elements);
        let mut set_members: HashMap<&str, Vec<usize>> = HashMap::new();
        set_members.insert("allElements", (0..ne).collect());
        for (name, set) in &sets {
            let mut ids = Vec::with_capacity(set.members.len());
            for (l, e) in &set.members {
                if *e < eshift || e - eshift >= ne {
                    return Err(l.error(format!(
                        "set {name} (line {} of {}): element {e} does not exist (the file has {ne} elements, numbered from {eshift})",
                        set.line.number, set.line.file
                    )));
                }
                ids.push(e - eshift);
            }
            set_members.insert(name, ids);
        }
        const UNASSIGNED: i64 = -1;
        let mut groups = vec![UNASSIGNED; ne];
        for r in &regions {
            let Some(members) = set_members.get(r.set.as_str()) else {
                return Err(r.line.error(format!("region uses set {}, which is not defined", r.set)));
            };
            let Some(m) = names.iter().position(|n| *n == r.material) else {
                return Err(r
                    .line
                    .error(format!("region uses material {}, which is not defined", r.material)));
            };
            for &e in members {
                groups[e] = m as i64;
            }
        }
        if groups.contains(&UNASSIGNED) {
            if materials.is_empty() {
                materials.push(VEGA_DEFAULT_MATERIAL);
                names.push("defaultMaterial".into());
            }
            let last = materials.len() as i64 - 1;
            for g in groups.iter_mut().filter(|g| **g == UNASSIGNED) {
                *g = last;
            }
        }
        let reoriented = orient_positive(&vertices, &mut tets);
        Ok(ImportedMesh {
            vertices,
            tets,
            groups,
            materials,
            material_names: names,
            reoriented,
        })
    }
}

fn count_mismatch(cur: &Cursor, what: &str, declared: usize, found: usize, count_line: &Line) -> FormatError {
    let msg = format!(
        "{declared} {what} declared on line {}, but {found} found",
        count_line.number
    );
    match cur.peek() {
        Some(next) => next.error(msg),
        None => cur.eof(format!("file ends early: {msg}")),
    }
}

/// Writes `mesh` as `.veg`: 1-based, one `*MATERIAL`, `*SET` and `*REGION`
/// per material (`groups` index `materials`). Numbers print in Rust's
/// shortest round-trip form, so reading the text back gives the same mesh.
pub fn write(mesh: &ImportedMesh) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "# Vega mesh file written by homogenizer.");
    let _ = writeln!(s, "# {} vertices, {} elements\n", mesh.vertices.len(), mesh.tets.len());
    let _ = writeln!(s, "*VERTICES\n{} 3 0 0", mesh.vertices.len());
    for (i, p) in mesh.vertices.iter().enumerate() {
        let _ = writeln!(s, "{} {} {} {}", i + 1, p[0], p[1], p[2]);
    }
    let _ = writeln!(s, "\n*ELEMENTS\nTET\n{} 4 0", mesh.tets.len());
    for (i, t) in mesh.tets.iter().enumerate() {
        let _ = writeln!(s, "{} {} {} {} {}", i + 1, t[0] + 1, t[1] + 1, t[2] + 1, t[3] + 1);
    }
    let name = |k: usize| {
        mesh.material_names
            .get(k)
            .cloned()
            .unwrap_or_else(|| format!("material{k}"))
    };
    for (k, m) in mesh.materials.iter().enumerate() {
        let _ = writeln!(
            s,
            "\n*MATERIAL {}\nENU, {}, {}, {}",
            name(k),
            m.density,
            m.youngs_modulus,
            m.poisson_ratio
        );
    }
    for k in 0..mesh.materials.len() {
        let members: Vec<String> = (0..mesh.tets.len())
            .filter(|&t| mesh.groups[t] == k as i64)
            .map(|t| (t + 1).to_string())
            .collect();
        let _ = writeln!(s, "\n*SET set{k}");
        for chunk in members.chunks(8) {
            let _ = writeln!(s, "{},", chunk.join(", "));
        }
        let _ = writeln!(s, "\n*REGION\nset{k}, {}", name(k));
    }
    s
}
