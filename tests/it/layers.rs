//! The import direction of the library, checked on its source where the compiler cannot.
//!
//! The lowest layers are crates of the workspace, `ssa-drl-sim` (with `toml_path`) and
//! `ssa-drl-nn`: their `Cargo.toml` is their import graph, enforced by the compiler, and
//! `src/lib.rs` re-exports them. The modules of `src/lib.rs` above them form layers (the paper's
//! `fig:framework` from the track up), and a module may name only the crates and the layers below
//! it; so may the pipeline's sub-modules among themselves. Test code (the item after a
//! `#[cfg(test)]`) is exempt: a unit test may build its inputs with anything.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The modules of `src/lib.rs`, lowest first; a module may import only modules before it.
const LAYERS: &[&str] = &[
    "settings",
    "fixtures",
    "observation",
    "shield",
    "baselines",
    "agents",
    "ssa",
    "controller",
    "results",
    "pipeline",
    "bench",
];

/// The workspace crates `src/lib.rs` re-exports (`pub use ssa_drl_sim as sim;`), below every
/// module of the library.
const CRATES: &[&str] = &["nn", "sim", "toml_path"];

/// Calls the simulator must not make: it reads the line file and writes nothing (no dependency
/// of its crate can tell, `std` has them all).
const FILE_WRITES: &[&str] = &["File::create", "OpenOptions", "fs::write", "fs::rename"];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

fn sources(dir: &str) -> (PathBuf, Vec<PathBuf>) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    files.sort();
    (root, files)
}

/// The module path of a file under `src/` (`shield/monitor.rs` is `[shield, monitor]`,
/// `shield/mod.rs` is `[shield]`); empty for the crate root, the binary and its CLI.
fn module_path(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut path: Vec<String> = rel
        .iter()
        .map(|p| p.to_str().unwrap().trim_end_matches(".rs").to_string())
        .collect();
    if path.last().is_some_and(|p| p == "mod") {
        path.pop();
    }
    if matches!(
        path.first().map(String::as_str),
        Some("lib" | "main" | "cli")
    ) {
        path.clear();
    }
    path
}

/// `text` without comments and with every string and character literal emptied, so that a
/// path or a brace inside one is not code.
fn strip_comments_and_literals(text: &str) -> String {
    let s = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < s.len() {
        let rest = &text[i..];
        if rest.starts_with("//") {
            i += rest.find('\n').unwrap_or(rest.len());
        } else if rest.starts_with("/*") {
            i += rest.find("*/").map_or(rest.len(), |e| e + 2);
        } else if let Some(len) = raw_string_len(rest) {
            out.push_str("\"\"");
            i += len;
        } else if rest.starts_with('"') {
            let mut j = 1;
            while j < rest.len() && rest.as_bytes()[j] != b'"' {
                j += if rest.as_bytes()[j] == b'\\' { 2 } else { 1 };
            }
            out.push_str("\"\"");
            i += (j + 1).min(rest.len());
        } else if let Some(len) = char_literal_len(rest) {
            out.push_str("' '");
            i += len;
        } else {
            let c = rest.chars().next().unwrap();
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

/// The length of a raw string literal (`r"..."`, `r#"..."#`) at the start of `s`.
fn raw_string_len(s: &str) -> Option<usize> {
    let hashes = s
        .strip_prefix('r')?
        .bytes()
        .take_while(|&b| b == b'#')
        .count();
    let body = s[1 + hashes..].strip_prefix('"')?;
    let close = format!("\"{}", "#".repeat(hashes));
    Some(1 + hashes + 1 + body.find(&close)? + close.len())
}

/// The length of a character literal (`'{'`, `'\n'`, `'\u{7b}'`) at the start of `s`; `None` for
/// a lifetime.
fn char_literal_len(s: &str) -> Option<usize> {
    let body = s.strip_prefix('\'')?;
    let len = if body.starts_with("\\u{") {
        body.find('}')? + 1
    } else if body.starts_with("\\x") {
        4
    } else if body.starts_with('\\') {
        2
    } else {
        body.chars().next()?.len_utf8()
    };
    (body[len..].starts_with('\'')).then_some(len + 2)
}

/// The production code of a file: comments, literals and every `#[cfg(test)]` item removed
/// (a test module, or a single test-only `use` or function anywhere in the file).
fn production_code(text: &str) -> String {
    let mut code = strip_comments_and_literals(text);
    while let Some(start) = code.find("#[cfg(test)]") {
        let end = start + "#[cfg(test)]".len();
        let end = end + item_len(&code[end..]);
        code.replace_range(start..end, "");
    }
    code
}

/// The length of the item at the start of `code` (after its attributes): up to its `;` or the
/// brace that closes its body.
fn item_len(code: &str) -> usize {
    let mut depth = 0usize;
    let mut in_attribute = false;
    for (i, c) in code.char_indices() {
        match c {
            '#' if depth == 0 => in_attribute = true,
            '(' | '[' | '{' => depth += 1,
            ')' | ']' | '}' => {
                depth = depth.saturating_sub(1);
                if depth == 0 && c == '}' {
                    return i + 1;
                }
                if depth == 0 && c == ']' && in_attribute {
                    in_attribute = false;
                }
            }
            ';' if depth == 0 => return i + 1,
            _ => {}
        }
    }
    code.len()
}

fn ident(s: &str) -> &str {
    let end = s
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .unwrap_or(s.len());
    &s[..end]
}

/// The paths a use tree or an expression path names, expanded: `a::{b, c::{d, self}}` is
/// `[a, b]`, `[a, c, d]`, `[a, c]`.
fn use_tree(s: &str) -> Vec<Vec<String>> {
    let s = s.trim_start();
    if let Some(group) = s.strip_prefix('{') {
        return group_items(group).into_iter().flat_map(use_tree).collect();
    }
    let head = ident(s);
    match head {
        "" => vec![vec![]],
        "self" => vec![vec![]],
        _ => match s[head.len()..].trim_start().strip_prefix("::") {
            Some(rest) => use_tree(rest)
                .into_iter()
                .map(|tail| std::iter::once(head.to_string()).chain(tail).collect())
                .collect(),
            None => vec![vec![head.to_string()]],
        },
    }
}

/// The comma-separated items of a group whose opening brace is already consumed.
fn group_items(group: &str) -> Vec<&str> {
    let (mut items, mut depth, mut from) = (Vec::new(), 0usize, 0);
    for (i, c) in group.char_indices() {
        match c {
            '{' => depth += 1,
            '}' if depth == 0 => {
                items.push(&group[from..i]);
                break;
            }
            '}' => depth -= 1,
            ',' if depth == 0 => {
                items.push(&group[from..i]);
                from = i + 1;
            }
            _ => {}
        }
    }
    items.retain(|item| !item.trim().is_empty());
    items
}

/// Whether the keyword at `i` starts a path segment (not the tail of an identifier or of a
/// longer path such as `super::super::`).
fn starts_a_path(code: &str, i: usize) -> bool {
    let before = code[..i].trim_end_matches('$');
    !before.ends_with(|c: char| c.is_ascii_alphanumeric() || c == '_' || c == ':')
}

/// Every module path the code names from the crate root, for code in module `module`:
/// `crate::a::b`, `crate::{a, b::c}`, and `super::` chains (`super::super::a` from a file two
/// modules deep names the root's `a`; a shorter chain names a path inside `module`).
fn absolute_paths(code: &str, module: &[String]) -> BTreeSet<Vec<String>> {
    let mut found = BTreeSet::new();
    for (i, _) in code.match_indices("crate::") {
        if starts_a_path(code, i) {
            found.extend(use_tree(&code[i + "crate::".len()..]));
        }
    }
    for (i, _) in code.match_indices("super::") {
        if !starts_a_path(code, i) {
            continue;
        }
        let mut rest = &code[i..];
        let mut up = 0;
        while let Some(r) = rest.strip_prefix("super::") {
            rest = r.trim_start();
            up += 1;
        }
        let Some(base) = module.len().checked_sub(up) else {
            continue;
        };
        for tail in use_tree(rest) {
            found.insert(module[..base].iter().cloned().chain(tail).collect());
        }
    }
    found.retain(|p| !p.is_empty());
    found
}

/// The top-level modules (and re-exported crates) among the paths code in `module` names.
fn top_modules(code: &str, module: &[String]) -> BTreeSet<String> {
    absolute_paths(code, module)
        .into_iter()
        .map(|p| p[0].clone())
        .collect()
}

/// A name's layer: the crates are below every module; `None` for what is no module.
fn layer(name: &str) -> Option<usize> {
    if CRATES.contains(&name) {
        return Some(0);
    }
    LAYERS.iter().position(|l| *l == name).map(|p| p + 1)
}

/// Where the test modules a file declares out of line (`#[cfg(test)] mod tests;`) live, without
/// the `.rs`: `a/b.rs` declares `a/b/tests`, `a/mod.rs` declares `a/tests`.
fn test_module_dirs(file: &Path, text: &str) -> Vec<PathBuf> {
    let dir = match file.file_stem().and_then(|s| s.to_str()) {
        Some("mod" | "lib" | "main") => file.parent().unwrap().to_path_buf(),
        _ => file.with_extension(""),
    };
    let code = strip_comments_and_literals(text);
    code.match_indices("#[cfg(test)]")
        .filter_map(|(i, _)| {
            let item = &code[i + "#[cfg(test)]".len()..];
            let words: Vec<&str> = item[..item_len(item)].split_whitespace().collect();
            match words.as_slice() {
                [.., "mod", name] => Some(dir.join(name.strip_suffix(';')?)),
                _ => None,
            }
        })
        .collect()
}

/// The files of out-of-line test modules and of everything below them: test code as much as a
/// test module written inline.
fn test_module_files(files: &[PathBuf]) -> BTreeSet<PathBuf> {
    let dirs: Vec<PathBuf> = files
        .iter()
        .flat_map(|f| test_module_dirs(f, &std::fs::read_to_string(f).unwrap()))
        .collect();
    files
        .iter()
        .filter(|f| {
            dirs.iter()
                .any(|d| f.starts_with(d) || **f == d.with_extension("rs"))
        })
        .cloned()
        .collect()
}

#[test]
fn every_module_imports_only_the_layers_below_it() {
    let (src, files) = sources("src");
    let tests = test_module_files(&files);
    let mut violations = Vec::new();
    for file in files.iter().filter(|f| !tests.contains(*f)) {
        let module = module_path(&src, file);
        let Some(own) = module.first().and_then(|m| layer(m)) else {
            continue;
        };
        let code = production_code(&std::fs::read_to_string(file).unwrap());
        for used in top_modules(&code, &module) {
            if layer(&used).is_some_and(|l| l > own) {
                violations.push(format!("{}: {} imports {used}", file.display(), module[0]));
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn the_simulator_writes_no_file() {
    let (_, files) = sources("crates/ssa-drl-sim/src");
    let mut violations = Vec::new();
    for file in &files {
        let code = production_code(&std::fs::read_to_string(file).unwrap());
        for call in FILE_WRITES.iter().filter(|call| code.contains(*call)) {
            violations.push(format!("{}: uses {call}", file.display()));
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn every_library_module_is_in_a_layer() {
    let lib =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    let declared: BTreeSet<&str> = lib
        .lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';'))
        .collect();
    assert_eq!(declared, LAYERS.iter().copied().collect());
    let reexported: BTreeSet<&str> = lib
        .lines()
        .filter_map(|l| l.trim().strip_prefix("pub use "))
        .map(|l| l.trim_end_matches(';').rsplit([' ', ':']).next().unwrap())
        .collect();
    assert_eq!(reexported, CRATES.iter().copied().collect());
}

fn names(list: &[&str]) -> BTreeSet<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn module(path: &[&str]) -> Vec<String> {
    path.iter().map(|s| s.to_string()).collect()
}

#[test]
fn the_checker_sees_plain_and_grouped_paths_from_the_crate_root() {
    let code = "use crate::sim::env::TrainEnv;\nfn f() { crate::pipeline::run(); }\n\
                use crate::{settings::Problem, bench::{a, b::c}, self};";
    assert_eq!(
        top_modules(&production_code(code), &module(&["shield"])),
        names(&["bench", "pipeline", "settings", "sim"])
    );
}

#[test]
fn the_checker_resolves_super_chains_against_the_file_s_depth() {
    let code = "use super::super::bench::x;\nuse super::monitor::Q;\nuse super::{ltl, monitor};";
    let from = module(&["shield", "audit"]);
    assert_eq!(top_modules(code, &from), names(&["bench", "shield"]));
    // Two levels up from a file one level deep is past the root: not a path.
    assert_eq!(
        top_modules(code, &module(&["shield"])),
        names(&["ltl", "monitor"])
    );
}

#[test]
fn a_test_module_in_its_own_file_is_test_code() {
    let text = "use crate::agents::a;\n#[cfg(test)]\nmod tests;\n#[cfg(test)]\n#[allow(dead_code)]\nmod more;\nmod real;";
    assert_eq!(
        test_module_dirs(Path::new("src/ssa/mod.rs"), text),
        [
            PathBuf::from("src/ssa/tests"),
            PathBuf::from("src/ssa/more")
        ]
    );
    assert_eq!(
        test_module_dirs(Path::new("src/ssa/tree.rs"), "#[cfg(test)] mod tests;"),
        [PathBuf::from("src/ssa/tree/tests")]
    );
}

#[test]
fn the_checker_skips_only_the_test_items_and_sees_code_after_them() {
    let code = "#[cfg(test)]\nuse crate::bench::x;\n#[cfg(test)]\n#[allow(unused)]\n\
                fn helper() { let s = \"}\"; let c = '}'; let q = '\\''; }\nuse crate::pipeline::run;\n\
                // use crate::results::in_a_comment;\nconst S: &str = \"crate::results\";\n\
                #[cfg(test)]\nmod tests {\n    use crate::results::y;\n}\nuse crate::agents::z;";
    assert_eq!(
        top_modules(&production_code(code), &module(&["ssa"])),
        names(&["agents", "pipeline"])
    );
}

/// The pipeline's sub-modules, lowest first (the order of `src/pipeline/mod.rs`): each may import
/// only the ones before it, so the parser, the cells, the sections and the runners share one
/// vocabulary instead of importing each other.
const PIPELINE_LAYERS: &[&str] = &[
    "error",
    "vocabulary",
    "sections",
    "sweep",
    "experiments",
    "cell",
    "spec",
    "cost",
    "reproduce",
    "saved_model",
    "runners",
    "tables",
    "publish",
    "export",
    "run",
    "report",
];

#[test]
fn the_pipeline_sub_modules_import_only_the_ones_below_them() {
    let (src, files) = sources("src");
    let tests = test_module_files(&files);
    let mut violations = Vec::new();
    for file in files
        .iter()
        .filter(|f| f.starts_with(src.join("pipeline")) && !tests.contains(*f))
    {
        let module = module_path(&src, file);
        let Some(own) = module.get(1) else {
            continue;
        };
        let own_layer = PIPELINE_LAYERS
            .iter()
            .position(|l| l == own)
            .unwrap_or_else(|| panic!("pipeline module `{own}` is not in PIPELINE_LAYERS"));
        let code = production_code(&std::fs::read_to_string(file).unwrap());
        for path in absolute_paths(&code, &module) {
            let [top, used, ..] = path.as_slice() else {
                continue;
            };
            let used_layer = PIPELINE_LAYERS.iter().position(|l| l == used);
            if top == "pipeline" && used_layer.is_some_and(|l| l > own_layer) {
                violations.push(format!("{}: {own} imports {used}", file.display()));
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn every_pipeline_module_is_in_a_layer_in_order() {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/pipeline/mod.rs"))
            .unwrap();
    let declared: Vec<&str> = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';'))
        .collect();
    assert_eq!(declared, PIPELINE_LAYERS);
}

#[test]
fn the_pipeline_checker_resolves_super_paths() {
    let code = "use super::{cell::Cell, runners};\nuse super::super::run::x;\n\
                fn f() { crate::pipeline::spec::g(); }";
    let runs: BTreeSet<Vec<String>> = absolute_paths(code, &module(&["pipeline", "runners", "x"]));
    assert!(runs.contains(&module(&["pipeline", "run", "x"])));
    let pipeline_level = absolute_paths(code, &module(&["pipeline", "export"]));
    for used in ["cell", "runners", "spec"] {
        assert!(
            pipeline_level
                .iter()
                .any(|p| p.get(1).is_some_and(|m| m == used)),
            "{used}: {pipeline_level:?}"
        );
    }
}
