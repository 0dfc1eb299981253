//! No module of a crate depends on a sibling that depends back on it (directly or around a
//! longer loop). Cargo already forbids cycles between crates; inside a crate nothing does, and a
//! cycle is how "one job per module" erodes (`nn::infer` ↔ `nn::sequence` was one).
//!
//! A module's dependencies are read off its source: every `crate::a::b`, `super::x` and
//! `self::x` path, `use crate::{a, b::c}` groups included, outside comments. A reference from
//! module `P` to module `Q` is an edge between the two children of their deepest common
//! ancestor that hold them (a module using its parent, or its own child, is no edge). Any cycle
//! among siblings fails the test, naming the modules and one file per edge. Test code (a
//! `tests` module, in its own file or inline after `#[cfg(test)]`) may reach anywhere: it is
//! not part of the architecture.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type ModulePath = Vec<String>;

/// One crate's source files by module path (`src/lib.rs` is the root, `[]`).
fn modules_of(src: &Path) -> BTreeMap<ModulePath, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![(src.to_path_buf(), Vec::<String>::new())];
    while let Some((dir, prefix)) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            let name = entry.file_name().to_string_lossy().into_owned();
            if path.is_dir() {
                let mut inner = prefix.clone();
                inner.push(name);
                stack.push((path, inner));
            } else if let Some(stem) = name.strip_suffix(".rs") {
                let mut module = prefix.clone();
                match stem {
                    "lib" | "main" if prefix.is_empty() => {}
                    "mod" => {}
                    _ => module.push(stem.to_string()),
                }
                out.insert(module, path);
            }
        }
    }
    out
}

/// The code of a file without its comments (line comments and doc comments) and without its
/// inline `#[cfg(test)] mod tests`.
fn code_of(text: &str) -> String {
    let text = match text.find("#[cfg(test)]\nmod tests") {
        Some(at) => &text[..at],
        None => text,
    };
    text.lines()
        .map(|line| match line.find("//") {
            Some(at) => &line[..at],
            None => line,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// The identifier at the start of `s`.
fn ident(s: &str) -> &str {
    let end = s.find(|c: char| !is_ident(c)).unwrap_or(s.len());
    &s[..end]
}

/// The paths `code` (the source of `module`) refers to, made absolute.
fn references(code: &str, module: &[String]) -> Vec<ModulePath> {
    let this: ModulePath = module.to_vec();
    let mut out = Vec::new();
    for (anchor, base) in [
        ("crate::", Vec::new()),
        ("super::", parent(&this)),
        ("self::", this.clone()),
    ] {
        let mut rest = code;
        while let Some(at) = rest.find(anchor) {
            let before = rest[..at].chars().next_back();
            rest = &rest[at + anchor.len()..];
            // `x::crate::`, `a_super::` and the second `super::` of a chain are not anchors.
            if before.is_some_and(|c| is_ident(c) || c == ':') {
                continue;
            }
            let mut base = base.clone();
            let mut tail = rest;
            // `super::super::x`
            while let Some(more) = tail.strip_prefix("super::") {
                base = parent(&base);
                tail = more;
            }
            out.extend(paths_after(tail).into_iter().map(|p| [base.clone(), p].concat()));
        }
    }
    out
}

fn parent(path: &[String]) -> ModulePath {
    path[..path.len().saturating_sub(1)].to_vec()
}

/// The paths written at the start of `s`: `a::b::C` gives `[a, b, C]`; `{a::b, c}` gives both.
fn paths_after(s: &str) -> Vec<ModulePath> {
    if let Some(group) = s.strip_prefix('{') {
        let mut depth = 0usize;
        let mut items = Vec::new();
        let mut start = 0;
        for (i, c) in group.char_indices() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => {
                    items.push(&group[start..i]);
                    break;
                }
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    items.push(&group[start..i]);
                    start = i + 1;
                }
                _ => {}
            }
        }
        return items.into_iter().flat_map(|item| paths_after(item.trim())).collect();
    }
    let mut path = Vec::new();
    let mut rest = s;
    loop {
        let name = ident(rest);
        if name.is_empty() {
            break;
        }
        path.push(name.to_string());
        match rest[name.len()..].strip_prefix("::") {
            Some(more) if more.starts_with('{') => {
                return paths_after(more)
                    .into_iter()
                    .map(|p| [path.clone(), p].concat())
                    .collect();
            }
            Some(more) => rest = more,
            None => break,
        }
    }
    vec![path]
}

/// The longest prefix of `path` that is a module of the crate.
fn module_of(path: &[String], modules: &BTreeMap<ModulePath, PathBuf>) -> ModulePath {
    (0..=path.len())
        .rev()
        .map(|n| path[..n].to_vec())
        .find(|p| modules.contains_key(p))
        .unwrap_or_default()
}

/// Sibling edges `(parent, from child, to child) → a file that makes it`.
type Edges = BTreeMap<(ModulePath, String, String), PathBuf>;

fn sibling_edges(modules: &BTreeMap<ModulePath, PathBuf>) -> Edges {
    let mut edges = Edges::new();
    for (module, file) in modules {
        if module.last().is_some_and(|name| name == "tests") {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(file) else {
            continue;
        };
        for reference in references(&code_of(&text), module) {
            let target = module_of(&reference, modules);
            let common = module.iter().zip(&target).take_while(|(a, b)| a == b).count();
            if common < module.len() && common < target.len() {
                let key = (
                    module[..common].to_vec(),
                    module[common].clone(),
                    target[common].clone(),
                );
                edges.entry(key).or_insert_with(|| file.clone());
            }
        }
    }
    edges
}

/// One cycle among the siblings under each parent, if any (depth-first search).
fn cycles(edges: &Edges) -> Vec<String> {
    let mut by_parent: BTreeMap<&ModulePath, BTreeMap<&str, BTreeSet<&str>>> = BTreeMap::new();
    for (parent, from, to) in edges.keys() {
        by_parent.entry(parent).or_default().entry(from).or_default().insert(to);
    }
    let mut found = Vec::new();
    for (parent, graph) in by_parent {
        let mut done = BTreeSet::new();
        for &start in graph.keys() {
            let mut path = Vec::new();
            if let Some(cycle) = visit(start, &graph, &mut path, &mut done) {
                let files: Vec<String> = cycle
                    .windows(2)
                    .map(|w| {
                        let file = &edges[&(parent.clone(), w[0].to_string(), w[1].to_string())];
                        format!("{} → {} ({})", w[0], w[1], file.display())
                    })
                    .collect();
                found.push(format!("under `{}`: {}", parent.join("::"), files.join(", ")));
                break;
            }
        }
    }
    found
}

fn visit<'a>(
    node: &'a str,
    graph: &BTreeMap<&'a str, BTreeSet<&'a str>>,
    path: &mut Vec<&'a str>,
    done: &mut BTreeSet<&'a str>,
) -> Option<Vec<&'a str>> {
    if let Some(at) = path.iter().position(|&n| n == node) {
        let mut cycle = path[at..].to_vec();
        cycle.push(node);
        return Some(cycle);
    }
    if done.contains(node) {
        return None;
    }
    path.push(node);
    for &next in graph.get(node).into_iter().flatten() {
        if let Some(cycle) = visit(next, graph, path, done) {
            return Some(cycle);
        }
    }
    path.pop();
    done.insert(node);
    None
}

#[test]
fn no_crate_has_a_module_cycle() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut checked = 0;
    let mut found = Vec::new();
    for entry in std::fs::read_dir(&crates).expect("the crates folder").flatten() {
        let src = entry.path().join("src");
        if !src.is_dir() {
            continue;
        }
        let modules = modules_of(&src);
        checked += modules.len();
        for cycle in cycles(&sibling_edges(&modules)) {
            found.push(format!("{}: {cycle}", entry.file_name().to_string_lossy()));
        }
    }
    assert!(checked > 50, "read only {checked} modules under {}", crates.display());
    assert!(found.is_empty(), "module cycles:\n{}", found.join("\n"));
}

#[test]
fn the_check_sees_a_cycle_and_group_imports() {
    let dir = std::env::temp_dir().join(format!("cmflow-module-cycles-{}", std::process::id()));
    let src = dir.join("src");
    std::fs::create_dir_all(src.join("b")).unwrap();
    std::fs::write(src.join("lib.rs"), "mod a;\nmod b;\nmod c;\n").unwrap();
    std::fs::write(
        src.join("a.rs"),
        "use crate::{c::Thing, b::inner::f};\n// crate::c in a comment\n",
    )
    .unwrap();
    std::fs::write(src.join("b/mod.rs"), "mod inner;\n").unwrap();
    std::fs::write(src.join("b/inner.rs"), "fn g() { super::super::c::h() }\n").unwrap();
    std::fs::write(src.join("c.rs"), "#[cfg(test)]\nmod tests {\n    use crate::a::x;\n}\n").unwrap();
    std::fs::write(src.join("tests.rs"), "use crate::a::x;\n").unwrap();
    let modules = modules_of(&src);
    let edges = sibling_edges(&modules);
    let pairs: Vec<(String, String)> = edges.keys().map(|(_, a, b)| (a.clone(), b.clone())).collect();
    let pair = |a: &str, b: &str| (a.to_string(), b.to_string());
    assert_eq!(pairs, [pair("a", "b"), pair("a", "c"), pair("b", "c")]);
    assert!(cycles(&edges).is_empty());
    std::fs::write(src.join("c.rs"), "pub fn h() { crate::a::x() }\n").unwrap();
    let found = cycles(&sibling_edges(&modules_of(&src)));
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(
        found[0].contains("c → a (") && found[0].contains("c.rs"),
        "{}",
        found[0]
    );
}
