//! Issue 15's size rule holds: no file in `src/` has over 600 lines of
//! non-test code and no non-test function over 100, unless a comment
//! directly above the function (its doc comment or a line comment among
//! its attributes) says why, starting with `Long function:`.
//!
//! "Lines" are lines that hold code: blank lines, comment lines and items
//! under `#[cfg(test)]` (and files declared `#[cfg(test)] mod x;`) do not
//! count. Run with `--nocapture` to see every file and function near the
//! limits:
//!
//! ```text
//! cargo test --release --test code_size -- --nocapture
//! ```

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

const FILE_LIMIT: usize = 600;
const FN_LIMIT: usize = 100;
/// What a reason comment starts with.
const REASON: &str = "Long function:";

/// Files (`file`) and functions (`file::function`) over the limit that
/// issue 15's work is still splitting. Listed, not failed; remove an entry
/// once it is split (a stale entry is reported).
const PENDING: &[&str] = &[];

/// The source with comments and the insides of string and char literals
/// replaced by spaces, newlines kept (so line numbers stay those of the
/// file).
fn code_only(src: &str) -> String {
    let b: Vec<char> = src.chars().collect();
    let mut out = String::with_capacity(src.len());
    let blank = |c: char| if c == '\n' { '\n' } else { ' ' };
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let next = b.get(i + 1).copied();
        let prev_ident = i > 0 && (b[i - 1].is_alphanumeric() || b[i - 1] == '_');
        if c == '/' && next == Some('/') {
            while i < b.len() && b[i] != '\n' {
                out.push(' ');
                i += 1;
            }
        } else if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < b.len() {
                if b[i] == '/' && b.get(i + 1) == Some(&'*') {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if b[i] == '*' && b.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(blank(b[i]));
                    i += 1;
                }
            }
        } else if c == 'r' && (next == Some('#') || next == Some('"')) && !prev_ident {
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
            out.push_str("r\"");
            for _ in i + 2..=j {
                out.push(' ');
            }
            j += 1;
            while j < b.len() {
                if b[j] == '"' && (0..hashes).all(|h| b.get(j + 1 + h) == Some(&'#')) {
                    break;
                }
                out.push(blank(b[j]));
                j += 1;
            }
            out.push('"');
            for _ in 0..hashes {
                out.push(' ');
            }
            i = j + 1 + hashes;
        } else if c == '"' {
            out.push('"');
            i += 1;
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' {
                    out.push(' ');
                    i += 1;
                }
                if i < b.len() {
                    out.push(blank(b[i]));
                }
                i += 1;
            }
            out.push('"');
            i += 1;
        } else if c == '\'' && next == Some('\\') {
            let mut j = i + 2;
            while j < b.len() && b[j] != '\'' {
                j += 1;
            }
            out.push_str("' '");
            for _ in i + 3..j {
                out.push(' ');
            }
            i = j + 1;
        } else if c == '\'' && b.get(i + 2) == Some(&'\'') {
            out.push_str("' '");
            i += 3;
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

/// The byte index of the `}` closing the `{` at `open`.
fn matching_brace(code: &str, open: usize) -> usize {
    let mut depth = 0usize;
    for (k, ch) in code[open..].char_indices() {
        match ch {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return open + k;
                }
            }
            _ => {}
        }
    }
    code.len() - 1
}

/// `code` with the items under `#[cfg(test)]` blanked (newlines kept), and
/// the names of the `#[cfg(test)] mod x;` files it declares.
fn without_tests(code: &str) -> (String, Vec<String>) {
    let mut out = code.to_string();
    let mut test_files = Vec::new();
    let mut from = 0;
    while let Some(at) = code[from..].find("#[cfg(test)]").map(|k| from + k) {
        let item = &code[at..];
        let (semi, brace) = (item.find(';'), item.find('{'));
        let end = match (semi, brace) {
            (Some(s), b) if b.is_none_or(|b| s < b) => {
                let decl = item[..s].split_whitespace().collect::<Vec<_>>();
                if let [.., "mod", name] = decl.as_slice() {
                    test_files.push(name.to_string());
                }
                at + s + 1
            }
            (_, Some(b)) => matching_brace(code, at + b) + 1,
            _ => code.len(),
        };
        let blanked: String = code[at..end]
            .chars()
            .map(|c| if c == '\n' { '\n' } else { ' ' })
            .collect();
        out.replace_range(at..end, &blanked);
        from = end;
    }
    (out, test_files)
}

fn code_lines(code: &str) -> usize {
    code.lines().filter(|l| !l.trim().is_empty()).count()
}

struct LongFn {
    file: String,
    name: String,
    line: usize,
    lines: usize,
    reason: bool,
}

/// Every `fn` with a body in `code` (test items already blanked): name,
/// first line (1-based), code lines, whether a reason comment is above it.
fn functions(file: &str, raw: &str, code: &str) -> Vec<LongFn> {
    let raw_lines: Vec<&str> = raw.lines().collect();
    let bytes = code.as_bytes();
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(at) = code[from..].find("fn ").map(|k| from + k) {
        from = at + 3;
        if at > 0 && (bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_') {
            continue;
        }
        let name: String = code[at + 3..]
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if name.is_empty() {
            continue; // a fn pointer type
        }
        // the body's `{`, or a `;` (a declaration), outside () and [] (`[f64; 3]`)
        let mut depth = 0i32;
        let Some((k, end)) = code[at..].char_indices().find(|&(_, ch)| {
            match ch {
                '(' | '[' => depth += 1,
                ')' | ']' => depth -= 1,
                _ => {}
            }
            depth == 0 && (ch == '{' || ch == ';')
        }) else {
            continue;
        };
        if end == ';' {
            continue;
        }
        let open = at + k;
        let close = matching_brace(code, open);
        let line = code[..at].matches('\n').count();
        let lines = code_lines(&code[at..=close]);
        // the comments and attributes directly above the fn line
        let mut reason = false;
        let mut k = line;
        while k > 0 {
            let l = raw_lines[k - 1].trim();
            if l.starts_with("//") {
                reason |= l
                    .trim_start_matches('/')
                    .trim_start_matches('!')
                    .trim()
                    .starts_with(REASON);
            } else if !(l.starts_with("#[") || l.starts_with(")]")) {
                break;
            }
            k -= 1;
        }
        out.push(LongFn {
            file: file.to_string(),
            name,
            line: line + 1,
            lines,
            reason,
        });
    }
    out
}

fn rust_files(dir: &Path, files: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, files);
        } else if p.extension().is_some_and(|x| x == "rs") {
            files.push(p);
        }
    }
}

#[test]
fn no_long_file_and_no_long_function_without_a_reason() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    files.sort();
    let mut parsed = Vec::new();
    let mut test_only: BTreeSet<PathBuf> = BTreeSet::new();
    for f in &files {
        let raw = std::fs::read_to_string(f).unwrap();
        let (code, tests) = without_tests(&code_only(&raw));
        // `#[cfg(test)] mod x;` in a/b.rs or a/mod.rs: a/b/x.rs, a/x.rs (or x/mod.rs)
        let dir = if f.file_name().is_some_and(|n| n == "mod.rs" || n == "lib.rs") {
            f.parent().unwrap().to_path_buf()
        } else {
            f.with_extension("")
        };
        for t in tests {
            test_only.insert(dir.join(format!("{t}.rs")));
            test_only.insert(dir.join(&t).join("mod.rs"));
        }
        parsed.push((f.clone(), raw, code));
    }
    let mut long_files = Vec::new();
    let mut long_fns = Vec::new();
    for (f, raw, code) in &parsed {
        if test_only.contains(f) {
            continue;
        }
        let rel = f.strip_prefix(root).unwrap().display().to_string();
        let n = code_lines(code);
        if n > FILE_LIMIT * 4 / 5 {
            long_files.push((rel.clone(), n));
        }
        long_fns.extend(
            functions(&rel, raw, code)
                .into_iter()
                .filter(|g| g.lines > FN_LIMIT * 4 / 5),
        );
    }
    long_files.sort_by_key(|(_, n)| std::cmp::Reverse(*n));
    long_fns.sort_by_key(|g| std::cmp::Reverse(g.lines));
    println!(
        "files over {} lines of non-test code (limit {FILE_LIMIT}):",
        FILE_LIMIT * 4 / 5
    );
    for (f, n) in &long_files {
        let tag = match (*n > FILE_LIMIT, PENDING.contains(&f.as_str())) {
            (false, _) => "",
            (true, true) => "  OVER (pending)",
            (true, false) => "  OVER",
        };
        println!("  {n:5}  {f}{tag}");
    }
    println!(
        "non-test functions over {} code lines (limit {FN_LIMIT}):",
        FN_LIMIT * 4 / 5
    );
    for g in &long_fns {
        let key = format!("{}::{}", g.file, g.name);
        let tag = if g.lines <= FN_LIMIT {
            ""
        } else if g.reason {
            "  over, with a reason"
        } else if PENDING.contains(&key.as_str()) {
            "  OVER (pending)"
        } else {
            "  OVER"
        };
        println!("  {:5}  {}:{} {}{tag}", g.lines, g.file, g.line, g.name);
    }
    let over_fns: Vec<String> = long_fns
        .iter()
        .filter(|g| g.lines > FN_LIMIT && !g.reason)
        .map(|g| format!("{}::{}", g.file, g.name))
        .collect();
    let over_files: Vec<&(String, usize)> = long_files.iter().filter(|(_, n)| *n > FILE_LIMIT).collect();
    for p in PENDING {
        if !over_fns.iter().any(|k| k == p) && !over_files.iter().any(|(f, _)| f == p) {
            println!("stale PENDING entry (no longer over the limit): {p}");
        }
    }
    let failing: Vec<&String> = over_fns.iter().filter(|k| !PENDING.contains(&k.as_str())).collect();
    let over_files: Vec<_> = over_files
        .into_iter()
        .filter(|(f, _)| !PENDING.contains(&f.as_str()))
        .collect();
    assert!(
        failing.is_empty() && over_files.is_empty(),
        "over the limits: files {over_files:?}, functions without a `{REASON}` comment {failing:?}"
    );
}

/// The measure itself: comments, blank lines, strings' lines and test
/// items do not count; a reason comment is seen above attributes.
#[test]
fn the_measure_counts_code_lines_only() {
    let src = "// c\n\n/// Long function: one pass reads clearer.\n#[inline]\nfn a() {\n    let s = \"x\n{\n\";\n    // }\n}\n#[cfg(test)]\nmod tests {\n    fn t() {\n    }\n}\nfn b(f: fn(u8) -> u8, _: [u8; 2]) -> u8 { f(1) }\n";
    let (code, tests) = without_tests(&code_only(src));
    assert!(tests.is_empty());
    let fs = functions("x.rs", src, &code);
    let names: Vec<&str> = fs.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["a", "b"]);
    assert_eq!((fs[0].line, fs[0].lines, fs[0].reason), (5, 4, true));
    assert_eq!((fs[1].line, fs[1].lines, fs[1].reason), (16, 1, false));
    assert_eq!(code_lines(&code), 6);
    let (_, tests) = without_tests("#[cfg(test)]\nmod tests;\n");
    assert_eq!(tests, ["tests"]);
}
