//! Panicking readers of the report's outputs, shared by the report crate's tests and the
//! workspace's `tests/it/report.rs` (which includes this file by path): a missing PNG, row or
//! column fails the test with what was there instead.
#![allow(dead_code)]

use std::fs;
use std::path::Path;

use ssa_drl_report::inspect;

/// The tables the `paper-vs-ours` comparison writes.
pub const PAPER_VS_OURS_TABLES: [&str; 7] = [
    "paper-vs-ours",
    "paper-vs-ours-table4",
    "paper-vs-ours-tablecompare",
    "paper-vs-ours-table5",
    "paper-vs-ours-robustness",
    "paper-vs-ours-adexp",
    "optimality-gap",
];

/// The figures a results tree with every experiment kind gets (the speed profile first: the one
/// a tree of fixed policies gets too).
pub const FIGURES: [&str; 7] = [
    "speedprofile",
    "rewardcurve",
    "protectcountsbox",
    "protectcounts",
    "time_distribution",
    "robustness",
    "adexp",
];

/// The formats every table is written in.
pub const TABLE_FORMATS: [&str; 3] = ["md", "tex", "csv"];

/// A synthetic cell's base count of interventions per episode: the shield intervenes most, SSA
/// less, plain DRL never. `base` is (shield training, SSA training, shield execution, SSA
/// execution).
pub fn base_interventions(variant: &str, phase: &str, base: [u32; 4]) -> u32 {
    match (variant, phase) {
        ("shield", "training") => base[0],
        ("ssa", "training") => base[1],
        ("shield", _) => base[2],
        ("ssa", _) => base[3],
        _ => 0,
    }
}

/// The width and height of the PNG at `path`.
pub fn png_size(path: &Path) -> (u32, u32) {
    inspect::png_size(path).unwrap_or_else(|| panic!("{} is not a PNG", path.display()))
}

/// The row of the CSV `file` whose first cells are `first`, as (column, value) pairs.
pub fn csv_row(file: &Path, first: &[&str]) -> Vec<(String, String)> {
    inspect::csv_row(file, first).unwrap_or_else(|| {
        let text = fs::read_to_string(file).unwrap_or_default();
        panic!("no row {first:?} in {}:\n{text}", file.display())
    })
}

/// The value of `column` in a row of [`csv_row`].
pub fn get(row: &[(String, String)], column: &str) -> String {
    inspect::value(row, column)
        .unwrap_or_else(|| panic!("no column {column} in {row:?}"))
        .to_string()
}
