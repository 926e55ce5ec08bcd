//! The import direction of the library, checked on its source: the modules of `src/lib.rs` form
//! layers (the paper's `fig:framework` from the track up), and a module may name only the layers
//! below it. The simulator, the lowest layer, may not name learning, shield, pipeline or
//! file-writing code at all. Test modules (`#[cfg(test)]` to the end of a file) are exempt: a unit
//! test may build its inputs with anything.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Lowest layer first; a module may import only modules before it.
const LAYERS: &[&str] = &[
    "toml_path",
    "settings",
    "sim",
    "fixtures",
    "nn",
    "shield",
    "baselines",
    "agents",
    "ssa",
    "controller",
    "results",
    "pipeline",
    "bench",
];

/// Crates and calls the simulator must not use: learning, tensors, parallel runners, and writing
/// files (it reads the line file, nothing else).
const SIM_FORBIDDEN: &[&str] = &[
    "ndarray",
    "tch::",
    "safetensors",
    "rayon",
    "parquet",
    "arrow_array",
    "arrow_schema",
    "File::create",
    "OpenOptions",
    "fs::write",
    "fs::rename",
];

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

/// The top-level module a file under `src/` belongs to (`None` for the crate root, the binary
/// and its CLI).
fn module_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel.components().next()?.as_os_str().to_str()?.to_string();
    let name = first.trim_end_matches(".rs").to_string();
    (!matches!(name.as_str(), "lib" | "main" | "cli")).then_some(name)
}

/// The code of a file before its test module, without comments.
fn production_code(text: &str) -> String {
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    code.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every `crate::<module>` the code names.
fn crate_modules(code: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        let after = &rest[i + "crate::".len()..];
        let name: String = after
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            found.insert(name);
        }
        rest = after;
    }
    found
}

fn layer(name: &str) -> usize {
    LAYERS
        .iter()
        .position(|l| *l == name)
        .unwrap_or_else(|| panic!("module `{name}` is not in LAYERS: add it at its layer"))
}

fn sources() -> (PathBuf, Vec<PathBuf>) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    (src, files)
}

#[test]
fn every_module_imports_only_the_layers_below_it() {
    let (src, files) = sources();
    let mut violations = Vec::new();
    for file in &files {
        let Some(module) = module_of(&src, file) else {
            continue;
        };
        let own = layer(&module);
        let code = production_code(&std::fs::read_to_string(file).unwrap());
        for used in crate_modules(&code) {
            if used != module && layer(&used) > own {
                violations.push(format!("{}: {module} imports {used}", file.display()));
            }
        }
    }
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn the_simulator_knows_nothing_of_learning_shields_pipelines_or_writing_files() {
    let (src, files) = sources();
    let mut violations = Vec::new();
    for file in files.iter().filter(|f| f.starts_with(src.join("sim"))) {
        let code = production_code(&std::fs::read_to_string(file).unwrap());
        for used in crate_modules(&code) {
            if used != "sim" && used != "toml_path" {
                violations.push(format!("{}: names crate::{used}", file.display()));
            }
        }
        for word in SIM_FORBIDDEN {
            if code.contains(word) {
                violations.push(format!("{}: uses {word}", file.display()));
            }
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
    let layered: BTreeSet<&str> = LAYERS.iter().copied().collect();
    assert_eq!(declared, layered);
}

#[test]
fn the_checker_sees_an_upward_import() {
    let code = "use crate::sim::env::TrainEnv;\nfn f() { crate::pipeline::run(); }\n#[cfg(test)]\nuse crate::bench::x;";
    let used = crate_modules(&production_code(code));
    assert_eq!(
        used,
        ["pipeline", "sim"].iter().map(|s| s.to_string()).collect()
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

/// The identifiers a path prefix reaches in `code`: `prefix::name` and `prefix::{a, b::c}`.
fn names_after(code: &str, prefix: &str) -> BTreeSet<String> {
    let ident = |s: &str| -> String {
        s.trim_start()
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect()
    };
    let mut found = BTreeSet::new();
    for (i, _) in code.match_indices(prefix) {
        // `super::` inside `super::super::` is a different path.
        if code[..i].ends_with("super::") {
            continue;
        }
        let after = &code[i + prefix.len()..];
        if let Some(group) = after.strip_prefix('{') {
            let group = &group[..group.find('}').unwrap_or(group.len())];
            found.extend(group.split(',').map(ident));
        } else {
            found.insert(ident(after));
        }
    }
    found.retain(|n| !matches!(n.as_str(), "" | "super" | "self" | "crate"));
    found
}

#[test]
fn the_pipeline_sub_modules_import_only_the_ones_below_them() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/pipeline");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut violations = Vec::new();
    for file in &files {
        let rel = file.strip_prefix(&src).unwrap();
        let parts: Vec<&str> = rel.iter().map(|p| p.to_str().unwrap()).collect();
        let module = parts[0].trim_end_matches(".rs");
        if module == "mod" {
            continue;
        }
        let own = PIPELINE_LAYERS
            .iter()
            .position(|l| *l == module)
            .unwrap_or_else(|| panic!("pipeline module `{module}` is not in PIPELINE_LAYERS"));
        // The path that names `crate::pipeline` from this file.
        let to_pipeline = match parts.as_slice() {
            [_] | [_, "mod.rs"] => "super::",
            _ => "super::super::",
        };
        let code = production_code(&std::fs::read_to_string(file).unwrap());
        let used = names_after(&code, "crate::pipeline::")
            .into_iter()
            .chain(names_after(&code, to_pipeline));
        for name in used {
            if let Some(layer) = PIPELINE_LAYERS.iter().position(|l| *l == name) {
                if layer > own {
                    violations.push(format!("{}: {module} imports {name}", file.display()));
                }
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
    let code = "use super::{cell::Cell, runners};\nuse super::super::run::x;\nfn f() { crate::pipeline::spec::g(); }";
    let names: Vec<String> = names_after(code, "super::")
        .into_iter()
        .chain(names_after(code, "crate::pipeline::"))
        .collect();
    assert_eq!(names, ["cell", "runners", "spec"]);
    assert_eq!(
        names_after(code, "super::super::"),
        ["run".to_string()].into_iter().collect()
    );
}
