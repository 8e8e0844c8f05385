//! The module layers of README's "Layout" hold: no module uses one above
//! it, and no two modules use each other, at any depth (inside `fit/`,
//! `service/`, ... too).
//!
//! The check reads `src/**/*.rs` (comments, string literals and
//! `#[cfg(test)]` items removed), takes every `crate::` / `super::` /
//! `self::` path (`use` trees expanded), resolves it to the module that
//! defines it (through `mod.rs` re-exports), and builds one graph per
//! directory: an edge `a -> b` when code under child `a` names something
//! under its sibling `b`. A cycle in any graph fails, naming the cycle and
//! where each of its edges comes from.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The top-level modules from the bottom up (README's Layout): a module
/// may use only modules of a lower rank.
const LAYERS: &[&[&str]] = &[
    &["linalg", "rng", "mesh", "material"],
    &["fd", "fem"],
    &["modal", "transfer", "simulate"],
    &["fit"],
    &["formats"],
    &["job"],
    &["result", "scenes"],
    &["pipeline"],
    &["accuracy"],
    &["service"],
    &["cli", "fuzz_targets"],
];

type Module = Vec<String>;

/// One use of a sibling: which file, which path.
#[derive(Clone, Debug)]
struct Evidence {
    file: String,
    path: String,
}

#[derive(Default)]
struct Crate {
    /// Module path -> source text (code only).
    modules: BTreeMap<Module, String>,
    /// Module path -> file, for messages.
    files: BTreeMap<Module, String>,
    /// (module, item) -> the child module `pub use` re-exports it from.
    reexports: BTreeMap<(Module, String), Module>,
}

/// The source without comments, with every string and char literal
/// emptied (so braces and `//` inside them do not count).
fn code_only(src: &str) -> String {
    let b: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied();
        if c == '/' && next == Some('/') {
            while i < b.len() && b[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == '/' && b.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if b[i] == '*' && b.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            out.push(' ');
        } else if c == 'r' && (next == Some('#') || next == Some('"')) && !ident_char(b.get(i.wrapping_sub(1))) {
            // raw string r"..." / r#"..."#
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            loop {
                if j >= b.len() {
                    break;
                }
                if b[j] == '"' && (0..hashes).all(|h| b.get(j + 1 + h) == Some(&'#')) {
                    j += 1 + hashes;
                    break;
                }
                j += 1;
            }
            out.push_str("\"\"");
            i = j;
        } else if c == '"' {
            i += 1;
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if c == '\'' {
            // a char literal ('x', '\n', '\u{..}') or a lifetime ('a)
            if next == Some('\\') {
                let mut j = i + 2;
                while j < b.len() && b[j] != '\'' {
                    j += 1;
                }
                i = j + 1;
                out.push_str("' '");
            } else if b.get(i + 2) == Some(&'\'') {
                i += 3;
                out.push_str("' '");
            } else {
                out.push(c);
                i += 1;
            }
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn ident_char(c: Option<&char>) -> bool {
    c.is_some_and(|c| c.is_alphanumeric() || *c == '_')
}

/// `code` without the items under `#[cfg(test)]`.
fn without_tests(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let item = &rest[at..];
        let (semi, brace) = (item.find(';'), item.find('{'));
        let end = match (semi, brace) {
            (Some(s), Some(b)) if s < b => s + 1,
            (_, Some(b)) => {
                let mut depth = 0;
                let mut end = item.len();
                for (k, ch) in item[b..].char_indices() {
                    match ch {
                        '{' => depth += 1,
                        '}' => {
                            depth -= 1;
                            if depth == 0 {
                                end = b + k + 1;
                                break;
                            }
                        }
                        _ => {}
                    }
                }
                end
            }
            (Some(s), None) => s + 1,
            (None, None) => item.len(),
        };
        rest = &item[end..];
    }
    out.push_str(rest);
    out
}

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Ident(String),
    Colons,
    Open,
    Close,
    Comma,
    Star,
    Other,
}

fn tokens(code: &str) -> Vec<Token> {
    let b: Vec<char> = code.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c.is_alphabetic() || c == '_' {
            let start = i;
            while ident_char(b.get(i)) {
                i += 1;
            }
            out.push(Token::Ident(b[start..i].iter().collect()));
            continue;
        }
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        out.push(match c {
            ':' if b.get(i + 1) == Some(&':') => {
                i += 1;
                Token::Colons
            }
            '{' => Token::Open,
            '}' => Token::Close,
            ',' => Token::Comma,
            '*' => Token::Star,
            _ => Token::Other,
        });
        i += 1;
    }
    out
}

/// The paths of the use tree (or plain path) starting at `t[i]`, each a
/// list of segments; returns them and the index after the tree.
fn use_tree(t: &[Token], mut i: usize, prefix: &[String]) -> (Vec<Vec<String>>, usize) {
    let mut path = prefix.to_vec();
    loop {
        match t.get(i) {
            Some(Token::Ident(s)) => {
                if s == "self" && !path.is_empty() && t.get(i + 1) != Some(&Token::Colons) {
                    // `{self, ..}`: the module itself
                    return (vec![path], i + 1);
                }
                path.push(s.clone());
                i += 1;
                if t.get(i) == Some(&Token::Colons) {
                    i += 1;
                    continue;
                }
                if matches!(t.get(i), Some(Token::Ident(a)) if a == "as") {
                    i += 2;
                }
                return (vec![path], i);
            }
            Some(Token::Open) => {
                let mut all = Vec::new();
                i += 1;
                while i < t.len() && t[i] != Token::Close {
                    if t[i] == Token::Comma {
                        i += 1;
                        continue;
                    }
                    let (paths, next) = use_tree(t, i, &path);
                    all.extend(paths);
                    i = next.max(i + 1);
                }
                return (all, i + 1);
            }
            Some(Token::Star) => return (vec![path], i + 1),
            _ => return (vec![path], i),
        }
    }
}

/// Every path of `code` that starts at `crate`, `super` or `self`.
fn paths(code: &str) -> Vec<Vec<String>> {
    let t = tokens(code);
    let mut out = Vec::new();
    let mut i = 0;
    while i < t.len() {
        let starts = matches!(&t[i], Token::Ident(s) if s == "crate" || s == "super" || s == "self")
            && t.get(i + 1) == Some(&Token::Colons)
            && (i == 0 || t[i - 1] != Token::Colons);
        if starts {
            let (p, next) = use_tree(&t, i, &[]);
            out.extend(p);
            i = next.max(i + 1);
        } else {
            i += 1;
        }
    }
    out
}

/// `pub use child::...` lines of a module's own file: the items a parent
/// re-exports and the child that defines them.
fn reexports(module: &Module, code: &str, children: &BTreeSet<String>) -> Vec<((Module, String), Module)> {
    let t = tokens(code);
    let mut out = Vec::new();
    for i in 0..t.len() {
        if t[i] != Token::Ident("use".into()) || i == 0 {
            continue;
        }
        // `pub use` or `pub(crate) use` / `pub(super) use`
        let public =
            matches!(&t[i - 1], Token::Ident(s) if s == "pub") || (i >= 4 && t[i - 4] == Token::Ident("pub".into()));
        if !public {
            continue;
        }
        let (paths, _) = use_tree(&t, i + 1, &[]);
        for p in paths {
            if p.len() >= 2 && children.contains(&p[0]) {
                let mut child = module.clone();
                child.push(p[0].clone());
                out.push(((module.clone(), p.last().unwrap().clone()), child));
            }
        }
    }
    out
}

fn read_crate(src: &Path) -> Crate {
    fn walk(dir: &Path, files: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, files);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(src, &mut files);
    let mut c = Crate::default();
    for f in files {
        let rel = f.strip_prefix(src).unwrap().with_extension("");
        let mut module: Module = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
        match module.last().map(String::as_str) {
            Some("main") if module.len() == 1 => continue, // the binary, not the library
            Some("mod") | Some("lib") => {
                module.pop();
            }
            _ => {}
        }
        let text = std::fs::read_to_string(&f).unwrap();
        c.files.insert(
            module.clone(),
            f.strip_prefix(src.parent().unwrap()).unwrap().display().to_string(),
        );
        c.modules.insert(module, without_tests(&code_only(&text)));
    }
    let mut reexp = Vec::new();
    for (m, code) in &c.modules {
        let children: BTreeSet<String> = c
            .modules
            .keys()
            .filter(|k| k.len() == m.len() + 1 && k.starts_with(m))
            .map(|k| k.last().unwrap().clone())
            .collect();
        reexp.extend(reexports(m, code, &children));
    }
    for (k, v) in reexp {
        c.reexports.entry(k).or_insert(v);
    }
    c
}

impl Crate {
    /// The module a path (absolute segments) points into.
    fn resolve(&self, path: &[String]) -> Module {
        let mut cur: Module = Vec::new();
        for seg in path {
            let mut next = cur.clone();
            next.push(seg.clone());
            if self.modules.contains_key(&next) {
                cur = next;
            } else if let Some(child) = self.reexports.get(&(cur.clone(), seg.clone())) {
                return child.clone();
            } else {
                break;
            }
        }
        cur
    }

    /// Per directory module: child -> sibling -> where.
    fn graphs(&self) -> BTreeMap<Module, BTreeMap<String, BTreeMap<String, Evidence>>> {
        let mut g: BTreeMap<Module, BTreeMap<String, BTreeMap<String, Evidence>>> = BTreeMap::new();
        for (m, code) in &self.modules {
            for p in paths(code) {
                let mut abs: Module = m.clone();
                let mut segs = p.as_slice();
                match segs.first().map(String::as_str) {
                    Some("crate") => {
                        abs.clear();
                        segs = &segs[1..];
                    }
                    Some("self") => segs = &segs[1..],
                    _ => {
                        while segs.first().is_some_and(|s| s == "super") {
                            abs.pop();
                            segs = &segs[1..];
                        }
                    }
                }
                abs.extend(segs.iter().cloned());
                let target = self.resolve(&abs);
                let k = m.iter().zip(&target).take_while(|(a, b)| a == b).count();
                if k < m.len() && k < target.len() {
                    g.entry(m[..k].to_vec())
                        .or_default()
                        .entry(m[k].clone())
                        .or_default()
                        .entry(target[k].clone())
                        .or_insert_with(|| Evidence {
                            file: self.files[m].clone(),
                            path: p.join("::"),
                        });
                }
            }
        }
        g
    }
}

/// One cycle of `g`, if any, as the list of its nodes (first = last).
fn find_cycle(g: &BTreeMap<String, BTreeMap<String, Evidence>>) -> Option<Vec<String>> {
    fn visit(
        v: &str,
        g: &BTreeMap<String, BTreeMap<String, Evidence>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(v.to_string(), 1);
        stack.push(v.to_string());
        for w in g.get(v).map(|e| e.keys().collect::<Vec<_>>()).unwrap_or_default() {
            match state.get(w.as_str()).copied().unwrap_or(0) {
                1 => {
                    let at = stack.iter().position(|s| s == w).unwrap();
                    let mut cycle = stack[at..].to_vec();
                    cycle.push(w.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(w, g, state, stack) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        stack.pop();
        state.insert(v.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for v in g.keys() {
        if state.get(v).copied().unwrap_or(0) == 0
            && let Some(c) = visit(v, g, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

fn the_crate() -> Crate {
    read_crate(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"))
}

#[test]
fn no_module_cycle_at_any_depth() {
    let c = the_crate();
    let mut problems = Vec::new();
    for (parent, g) in c.graphs() {
        if let Some(cycle) = find_cycle(&g) {
            let name = if parent.is_empty() {
                "crate".to_string()
            } else {
                parent.join("::")
            };
            let edges: Vec<String> = cycle
                .windows(2)
                .map(|w| {
                    let e = &g[&w[0]][&w[1]];
                    format!("    {} -> {}: {} names {}", w[0], w[1], e.file, e.path)
                })
                .collect();
            problems.push(format!("cycle in {name}: {}\n{}", cycle.join(" -> "), edges.join("\n")));
        }
    }
    assert!(problems.is_empty(), "module cycles:\n{}", problems.join("\n"));
}

#[test]
fn top_level_modules_use_only_lower_layers() {
    let c = the_crate();
    let rank = |m: &str| LAYERS.iter().position(|l| l.contains(&m));
    let top: BTreeSet<&String> = c.modules.keys().filter(|k| k.len() == 1).map(|k| &k[0]).collect();
    let unplaced: Vec<&&String> = top.iter().filter(|m| rank(m).is_none()).collect();
    assert!(
        unplaced.is_empty(),
        "top-level modules missing from LAYERS (and README's Layout): {unplaced:?}"
    );
    let graphs = c.graphs();
    let mut problems = Vec::new();
    for (from, targets) in graphs.get(&Vec::new()).into_iter().flatten() {
        for (to, e) in targets {
            if rank(to) >= rank(from) {
                problems.push(format!(
                    "{from} uses {to} (not a lower layer): {} names {}",
                    e.file, e.path
                ));
            }
        }
    }
    assert!(problems.is_empty(), "layer violations:\n{}", problems.join("\n"));
}

/// The check itself finds what it is for: a cycle through a re-export, a
/// `use` tree and `super::`, and nothing in comments, strings or tests.
#[test]
fn the_check_sees_cycles_and_ignores_comments_strings_and_tests() {
    let mut c = Crate::default();
    let m = |s: &str| s.split('/').map(String::from).collect::<Module>();
    for (module, text) in [
        ("a", "mod x;\npub use x::Thing;"),
        ("a/x", "use crate::{b::{self, other}, mesh};\n"),
        ("b", "pub fn f() { let _ = crate::a::Thing::new(); }"),
        (
            "c",
            "// crate::a::Thing\nconst S: &str = \"crate::b::f\";\n#[cfg(test)]\nmod tests { use crate::a; }",
        ),
        ("d", "mod p;\nmod q;"),
        ("d/p", "use super::q::Q;"),
        ("d/q", "pub struct Q;"),
    ] {
        c.files.insert(m(module), module.to_string());
        c.modules.insert(m(module), without_tests(&code_only(text)));
    }
    c.reexports.insert((m("a"), "Thing".into()), m("a/x"));
    let g = c.graphs();
    let root = &g[&Vec::new()];
    assert_eq!(find_cycle(root), Some(vec!["a".to_string(), "b".into(), "a".into()]));
    assert!(
        !root.contains_key("c"),
        "comments, strings and tests are not uses: {:?}",
        root.get("c")
    );
    assert!(g[&m("d")]["p"].contains_key("q"));
    assert_eq!(find_cycle(&g[&m("d")]), None);
}
