//! The line-file and pipeline-file parsers under structured fuzzing: valid files (the shipped
//! line, every shipped pipeline, a pipeline setting every hyperparameter section) are parsed into
//! TOML trees and mutated at random paths (a key dropped; a value replaced by a wrong type, NaN,
//! +-inf, a negative, zero, a huge or an empty value; an array element changed or removed; an
//! unknown key added), 1 to 3 mutations per input, written back as TOML text and parsed. The
//! properties: no panic; a rejection starts with the file's name and names the key it is about
//! (the mutated key, or for a cross-key rule the key whose check failed: see [`related`]). A
//! second property mutates the text itself (truncation, a deleted, repeated or inserted byte):
//! no panic, and every rejection names the file.
//!
//! Case counts: 256 per property by default (CI); `PROPTEST_CASES` raises them.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::TestRunner;
use ssa_drl::pipeline::Plan;
use ssa_drl::sim::line::Line;
use toml::{Table, Value};

const SHIPPED_LINE: &str = include_str!("../../pipelines/lines/chengdu-line17.toml");

fn pipelines_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines")
}

/// A pipeline that sets a key of every hyperparameter section, so the fuzzer reaches them.
const FULL_PIPELINE: &str = r#"
name = "full"
experiment = "basic"
line = "lines/chengdu-line17.toml"
[grid]
sections = ["up-1", "down-4"]
algos = ["sac", "ddpg", "flat-out", "switching:600", "constant:0.3"]
variants = ["drl", "shield", "ssa"]
seeds = [1, 2]
[grid.sweep]
"sac.actor_lr" = [1e-5, 3e-5]
"env.coast_band" = [0.0, 0.01]
[budget]
episodes = 3
execution_episodes = 2
[budget.per_algo.ddpg]
episodes = 2
execution_episodes = 1
[env]
dx_m = 50.0
speed_floor_kmh = 1.0
coast_band = 0.0
max_steps = 400
[shield]
spec = "G(above_floor | stopped) & G(within_limit)"
action_levels = 21
replacement = "witness"
[ddpg]
hidden = [16, 16]
actor_lr = 1e-5
critic_lr = 1e-3
gamma = 0.99
tau = 0.01
[sac]
hidden = [16, 16]
actor_lr = 1e-5
value_lr = 1e-3
q_lr = 3e-5
alpha = 0.2
[training]
warmup_steps = 100
t_up = 5
reward_scale = 1.0
[ssa]
tree_width = 3
tree_discount = 0.9
actor_hidden = [32, 32]
"#;

/// The pipeline seeds: (file the text claims to be, text).
fn pipeline_seeds() -> Vec<(PathBuf, String)> {
    let dir = pipelines_dir();
    let mut seeds = vec![(dir.join("full.toml"), FULL_PIPELINE.to_string())];
    let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    names.sort();
    for p in names {
        let text = std::fs::read_to_string(&p).unwrap();
        seeds.push((p, text));
    }
    seeds
}

/// One segment of a path into a TOML tree.
#[derive(Debug, Clone, PartialEq)]
enum Seg {
    Key(String),
    Index(usize),
}

/// Every path to a value in the tree (tables, arrays and leaves), depth first.
fn paths(table: &Table) -> Vec<Vec<Seg>> {
    fn walk(v: &Value, here: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
        out.push(here.clone());
        match v {
            Value::Table(t) => {
                for (k, v) in t {
                    here.push(Seg::Key(k.clone()));
                    walk(v, here, out);
                    here.pop();
                }
            }
            Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    here.push(Seg::Index(i));
                    walk(v, here, out);
                    here.pop();
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    let mut here = Vec::new();
    for (k, v) in table {
        here.push(Seg::Key(k.clone()));
        walk(v, &mut here, &mut out);
        here.pop();
    }
    out
}

fn get<'a>(table: &'a Table, path: &[Seg]) -> Option<&'a Value> {
    let (first, rest) = path.split_first()?;
    let Seg::Key(k) = first else { return None };
    let mut v = table.get(k)?;
    for seg in rest {
        v = match (seg, v) {
            (Seg::Key(k), Value::Table(t)) => t.get(k)?,
            (Seg::Index(i), Value::Array(a)) => a.get(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

fn get_mut<'a>(table: &'a mut Table, path: &[Seg]) -> Option<&'a mut Value> {
    let (first, rest) = path.split_first()?;
    let Seg::Key(k) = first else { return None };
    let mut v = table.get_mut(k)?;
    for seg in rest {
        v = match (seg, v) {
            (Seg::Key(k), Value::Table(t)) => t.get_mut(k)?,
            (Seg::Index(i), Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

/// A replacement value.
#[derive(Debug, Clone)]
enum Bad {
    Text,
    Bool,
    Int(i64),
    Float(f64),
    EmptyArray,
    Array,
    EmptyTable,
    Negated,
}

fn bad() -> impl Strategy<Value = Bad> {
    prop_oneof![
        Just(Bad::Text),
        Just(Bad::Bool),
        Just(Bad::Int(-1)),
        Just(Bad::Int(0)),
        Just(Bad::Int(i64::MAX)),
        Just(Bad::Float(f64::NAN)),
        Just(Bad::Float(f64::INFINITY)),
        Just(Bad::Float(f64::NEG_INFINITY)),
        Just(Bad::Float(-1.5)),
        Just(Bad::Float(0.0)),
        Just(Bad::Float(1e300)),
        Just(Bad::EmptyArray),
        Just(Bad::Array),
        Just(Bad::EmptyTable),
        Just(Bad::Negated),
    ]
}

impl Bad {
    fn value(&self, old: &Value) -> Value {
        match self {
            Bad::Text => Value::String("x".into()),
            Bad::Bool => Value::Boolean(true),
            Bad::Int(i) => Value::Integer(*i),
            Bad::Float(f) => Value::Float(*f),
            Bad::EmptyArray => Value::Array(vec![]),
            Bad::Array => Value::Array(vec![
                Value::Integer(1),
                Value::Integer(2),
                Value::Integer(3),
            ]),
            Bad::EmptyTable => Value::Table(Table::new()),
            Bad::Negated => match old {
                Value::Integer(i) => Value::Integer(i.wrapping_neg()),
                Value::Float(f) => Value::Float(-f),
                Value::String(s) => Value::String(format!("-{s}")),
                other => other.clone(),
            },
        }
    }
}

#[derive(Debug, Clone)]
enum Mutation {
    Drop(Index),
    Replace(Index, Bad),
    Unknown(Index),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        2 => any::<Index>().prop_map(Mutation::Drop),
        5 => (any::<Index>(), bad()).prop_map(|(i, b)| Mutation::Replace(i, b)),
        1 => any::<Index>().prop_map(Mutation::Unknown),
    ]
}

/// The key a path is about: its last named segment (`speed_limit_kmh` for
/// `section[0].speed_limit_kmh[2][1]`).
fn key_of(path: &[Seg]) -> String {
    path.iter()
        .rev()
        .find_map(|s| match s {
            Seg::Key(k) => Some(k.clone()),
            Seg::Index(_) => None,
        })
        .expect("paths start with a key")
}

/// Applies `m`; returns the key the rejection must name (or one of [`related`]'s), or `None` if
/// nothing was changed.
fn apply(table: &mut Table, m: &Mutation) -> Option<String> {
    let all = paths(table);
    match m {
        Mutation::Drop(i) => {
            let path = i.get(&all).clone();
            let (last, parent) = path.split_last()?;
            let key = key_of(&path);
            let removed = if parent.is_empty() {
                match last {
                    Seg::Key(k) => table.remove(k).is_some(),
                    Seg::Index(_) => false,
                }
            } else {
                match (last, get_mut(table, parent)?) {
                    (Seg::Key(k), Value::Table(t)) => t.remove(k).is_some(),
                    (Seg::Index(i), Value::Array(a)) if *i < a.len() => {
                        a.remove(*i);
                        true
                    }
                    _ => false,
                }
            };
            removed.then_some(key)
        }
        Mutation::Replace(i, b) => {
            let path = i.get(&all).clone();
            let v = get_mut(table, &path)?;
            *v = b.value(v);
            Some(key_of(&path))
        }
        Mutation::Unknown(i) => {
            let tables: Vec<&Vec<Seg>> = all
                .iter()
                .filter(|p| matches!(get(table, p), Some(Value::Table(_))))
                .collect();
            let name = "fuzz_unknown_key".to_string();
            if tables.is_empty() || i.index(tables.len() + 1) == tables.len() {
                table.insert(name.clone(), Value::Integer(1));
            } else {
                let path = tables[i.index(tables.len())].clone();
                if let Some(Value::Table(t)) = get_mut(table, &path) {
                    t.insert(name.clone(), Value::Integer(1));
                }
            }
            Some(name)
        }
    }
}

/// Keys whose rules read another key: a rejection caused by mutating the first may name one of
/// these instead (the one whose check found the inconsistency).
fn related(key: &str) -> &'static [&'static str] {
    match key {
        // Breakpoints must lie inside the section and the last limit sits at its end.
        "length_m" => &["speed_limit_kmh", "gradient_permille", "curve_radius_m"],
        // The id is `direction-paper_section`.
        "paper_section" | "direction" => &["id"],
        // Dropping an algorithm can leave `grid.variants` naming one it no longer has.
        "algos" => &["variants"],
        _ => &[],
    }
}

/// The rejection names the file and `key` (or a related key).
fn names_file_and_key(message: &str, file: &Path, keys: &[String]) -> Result<(), TestCaseError> {
    let file = file.display().to_string();
    prop_assert!(
        message.starts_with(&format!("{file}: ")),
        "does not start with the file `{file}`: {message}"
    );
    let named = keys
        .iter()
        .any(|k| message.contains(k.as_str()) || related(k).iter().any(|r| message.contains(r)));
    prop_assert!(named, "names none of {keys:?}: {message}");
    Ok(())
}

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(256)
}

/// Applies `mutations` and writes the tree back, compact (arrays on one line) or pretty (arrays
/// over several lines, as people write them: an error's source line then need not show the key).
fn mutate(text: &str, mutations: &[Mutation], pretty: bool) -> (String, Vec<String>) {
    let mut table: Table = toml::from_str(text).unwrap();
    let keys: Vec<String> = mutations
        .iter()
        .filter_map(|m| apply(&mut table, m))
        .collect();
    let text = if pretty {
        toml::to_string_pretty(&table)
    } else {
        toml::to_string(&table)
    };
    (text.unwrap(), keys)
}

/// Runs `property` on `cases()` inputs of `strategy` (shrinking a failure as proptest does) and
/// returns (inputs tried, inputs rejected by the parser).
fn fuzz<S: Strategy>(
    strategy: S,
    property: impl Fn(S::Value) -> Result<bool, TestCaseError>,
) -> (u32, u32) {
    let tried = std::cell::Cell::new(0u32);
    let rejected = std::cell::Cell::new(0u32);
    let mut runner = TestRunner::new(ProptestConfig {
        cases: cases(),
        failure_persistence: None,
        ..ProptestConfig::default()
    });
    let result = runner.run(&strategy, |input| {
        tried.set(tried.get() + 1);
        if property(input)? {
            rejected.set(rejected.get() + 1);
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    (tried.get(), rejected.get())
}

/// Not vacuous: most mutated inputs are rejected (the others mutate free text or a value that
/// is still valid), and the counts are printed (`--nocapture`).
fn report(what: &str, (tried, rejected): (u32, u32)) {
    eprintln!("{what}: {tried} inputs tried, {rejected} rejected");
    assert!(
        rejected * 2 >= tried,
        "{what}: only {rejected} of {tried} rejected"
    );
}

#[test]
fn mutated_line_files_are_rejected_by_file_and_key() {
    let strategy = (any::<bool>(), prop::collection::vec(mutation(), 1..=3));
    let counts = fuzz(strategy, |(pretty, mutations)| {
        let (text, keys) = mutate(SHIPPED_LINE, &mutations, pretty);
        let file = Path::new("fuzzed-line.toml");
        match Line::parse(&text, file) {
            Ok(_) => Ok(false),
            Err(e) => names_file_and_key(&e.to_string(), file, &keys).map(|()| true),
        }
    });
    report("line files", counts);
}

#[test]
fn mutated_pipeline_files_are_rejected_by_file_and_key() {
    let seeds = pipeline_seeds();
    let strategy = (
        any::<Index>(),
        any::<bool>(),
        prop::collection::vec(mutation(), 1..=3),
    );
    let counts = fuzz(strategy, |(seed, pretty, mutations)| {
        let (file, text) = seed.get(&seeds);
        let (text, keys) = mutate(text, &mutations, pretty);
        match Plan::parse(&text, file) {
            Ok(_) => Ok(false),
            Err(e) => names_file_and_key(&e.to_string(), file, &keys).map(|()| true),
        }
    });
    report("pipeline files", counts);
}

#[test]
fn corrupted_text_never_panics_and_names_the_file() {
    let seeds = pipeline_seeds();
    let byte = prop_oneof![
        Just(b'['),
        Just(b']'),
        Just(b'"'),
        Just(b'='),
        Just(b'\n'),
        Just(b'#'),
        Just(b','),
        any::<u8>()
    ];
    let strategy = (any::<bool>(), any::<Index>(), any::<Index>(), 0u8..4, byte);
    let (tried, rejected) = fuzz(strategy, |(line, seed, at, edit, byte)| {
        let (file, text) = if line {
            (PathBuf::from("fuzzed-line.toml"), SHIPPED_LINE.to_string())
        } else {
            let (f, t) = seed.get(&seeds);
            (f.clone(), t.clone())
        };
        let mut bytes = text.into_bytes();
        let i = at.index(bytes.len());
        match edit {
            0 => bytes.truncate(i),
            1 => {
                bytes.remove(i);
            }
            2 => bytes.insert(i, bytes[i]),
            _ => bytes.insert(i, byte),
        }
        let Ok(text) = String::from_utf8(bytes) else {
            return Ok(false);
        };
        let message = if line {
            Line::parse(&text, &file).err().map(|e| e.to_string())
        } else {
            Plan::parse(&text, &file).err().map(|e| e.to_string())
        };
        let Some(m) = message else { return Ok(false) };
        let name = file.display().to_string();
        prop_assert!(m.starts_with(&format!("{name}: ")), "{m}");
        Ok(true)
    });
    // Most single-byte edits land in comments or whitespace; only the count is asserted.
    eprintln!("corrupted text: {tried} inputs tried, {rejected} rejected");
    assert!(rejected > 0 && tried == cases());
}
