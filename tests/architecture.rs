//! The shape of the library, checked from its source text:
//! - the top-level modules of `src/` (a file or a folder each) import one another without a
//!   circle: data flows one way, and a type that would make a circle is in the wrong room;
//! - no file under `src/` is over [`MAX_LINES`] lines (a crowded file becomes a folder).
//!
//! An import is any path `crate::m…` (in a `use`, a `use crate::{m, …}` group or inline code)
//! outside comments, from a file of module `a` to a top-level module `m` ≠ `a`. The binary's
//! files (`main.rs`, `cli.rs`, `commands/`) sit above the library and are not part of the graph.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The most lines a source file may have.
const MAX_LINES: usize = 1250;

/// The binary's files: above the library, outside the graph.
const BINARY: &[&str] = &["main", "cli", "commands", "lib"];

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every `.rs` file under `dir`, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The top-level module a file under `src/` belongs to.
fn top_module(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_str()
        .unwrap();
    first.trim_end_matches(".rs").to_string()
}

/// The text without `//` comments (doc comments included) and string literals, so that a
/// path named in prose or in a message is not an import.
fn code_only(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let mut in_str = false;
        let mut prev = ' ';
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            if in_str {
                if c == '"' && prev != '\\' {
                    in_str = false;
                }
                prev = if prev == '\\' && c == '\\' { ' ' } else { c };
                continue;
            }
            if c == '/' && chars.peek() == Some(&'/') {
                break;
            }
            if c == '"' && prev != '\'' {
                in_str = true;
                prev = c;
                continue;
            }
            out.push(c);
            prev = c;
        }
        out.push('\n');
    }
    out
}

/// The top-level modules `code` imports through `crate::`.
fn imports(code: &str, modules: &BTreeSet<String>) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    for (at, _) in code.match_indices("crate::") {
        let rest = &code[at + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            // `use crate::{a, b::c, d::{e, f}}`: the first name of each top-level item.
            let mut depth = 0usize;
            let mut item_start = true;
            for (i, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => item_start = true,
                    c if c.is_whitespace() => {}
                    _ if item_start && depth == 0 => {
                        found.insert(ident(&group[i..]));
                        item_start = false;
                    }
                    _ => {}
                }
            }
        } else {
            found.insert(ident(rest));
        }
    }
    found.retain(|m| modules.contains(m));
    found
}

/// The import graph of the library's top-level modules, each edge with the files that make it.
fn graph() -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
    let src = src();
    let files = rust_files(&src);
    let modules: BTreeSet<String> = files
        .iter()
        .map(|f| top_module(&src, f))
        .filter(|m| !BINARY.contains(&m.as_str()))
        .collect();
    let mut graph: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for file in &files {
        let from = top_module(&src, file);
        if !modules.contains(&from) {
            continue;
        }
        let code = code_only(&std::fs::read_to_string(file).unwrap());
        let rel = file.strip_prefix(&src).unwrap().display().to_string();
        let edges = graph.entry(from.clone()).or_default();
        for to in imports(&code, &modules) {
            if to != from {
                edges.entry(to).or_default().insert(rel.clone());
            }
        }
    }
    graph
}

/// A circle in `graph`, if there is one (depth-first search).
fn find_cycle(graph: &BTreeMap<String, BTreeMap<String, BTreeSet<String>>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeMap<String, BTreeSet<String>>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(node.to_string(), 1);
        path.push(node.to_string());
        for next in graph.get(node).into_iter().flat_map(|e| e.keys()) {
            match state.get(next.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = path.iter().position(|p| p == next).unwrap();
                    let mut cycle = path[start..].to_vec();
                    cycle.push(next.clone());
                    return Some(cycle);
                }
                0 => {
                    if let Some(c) = visit(next, graph, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for node in graph.keys() {
        if state.get(node.as_str()).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(node, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn top_level_modules_import_without_a_circle() {
    let graph = graph();
    assert!(graph.len() > 10, "the library's modules were not found");
    if let Some(cycle) = find_cycle(&graph) {
        let steps: Vec<String> = cycle
            .windows(2)
            .map(|w| {
                let files = &graph[&w[0]][&w[1]];
                format!("{} -> {} (in {:?})", w[0], w[1], files)
            })
            .collect();
        panic!("import circle:\n  {}", steps.join("\n  "));
    }
}

#[test]
fn the_import_check_finds_a_circle() {
    // The checker itself: a planted circle through a group import and an inline path.
    let modules: BTreeSet<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
    let parse = |text: &str| imports(&code_only(text), &modules);
    let a = parse("use crate::{b::X, io};\n// crate::c in prose\n");
    let b = parse("fn f() { crate::c::g(); let s = \"crate::a\"; }\n");
    let c = parse("use crate::{ d, a::{Y, Z} };\n");
    assert_eq!(a, ["b".to_string()].into());
    assert_eq!(b, ["c".to_string()].into());
    assert_eq!(c, ["a".to_string()].into());
    let mut graph = BTreeMap::new();
    for (from, to) in [("a", &a), ("b", &b), ("c", &c)] {
        let edges: BTreeMap<String, BTreeSet<String>> = to
            .iter()
            .map(|t| (t.clone(), BTreeSet::from([format!("{from}.rs")])))
            .collect();
        graph.insert(from.to_string(), edges);
    }
    assert_eq!(
        find_cycle(&graph),
        Some(vec!["a".into(), "b".into(), "c".into(), "a".into()])
    );
    graph.get_mut("c").unwrap().clear();
    assert_eq!(find_cycle(&graph), None);
}

#[test]
fn no_source_file_is_crowded() {
    let src = src();
    let crowded: Vec<String> = rust_files(&src)
        .into_iter()
        .filter_map(|f| {
            let lines = std::fs::read_to_string(&f).unwrap().lines().count();
            (lines > MAX_LINES).then(|| format!("{} ({lines} lines)", f.display()))
        })
        .collect();
    assert!(
        crowded.is_empty(),
        "over {MAX_LINES} lines (make the file a folder of small files): {crowded:?}"
    );
}
