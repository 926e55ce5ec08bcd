//! Reading a report's outputs back (for tests and scripts that check a report): a PNG's
//! dimensions and a CSV table's row as (header, value) pairs.

use std::fs;
use std::path::Path;

/// Width and height (pixels) of a PNG, from its IHDR chunk; None when it is not a PNG.
pub fn png_size(path: &Path) -> Option<(u32, u32)> {
    let bytes = fs::read(path).ok()?;
    if bytes.len() < 24 || &bytes[1..4] != b"PNG" {
        return None;
    }
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    Some((be(16), be(20)))
}

/// The first row of a report CSV whose leading cells are `first`, as (header, value) pairs.
/// The report's cells hold no commas, so a plain split reads them.
pub fn csv_row(path: &Path, first: &[&str]) -> Option<Vec<(String, String)>> {
    let text = fs::read_to_string(path).ok()?;
    let mut lines = text.lines();
    let header: Vec<String> = lines.next()?.split(',').map(String::from).collect();
    let row = lines.find(|l| {
        let cells: Vec<&str> = l.split(',').collect();
        first
            .iter()
            .enumerate()
            .all(|(i, c)| cells.get(i) == Some(c))
    })?;
    Some(
        header
            .into_iter()
            .zip(row.split(',').map(String::from))
            .collect(),
    )
}

/// The value under `column` in a row from [`csv_row`].
pub fn value<'a>(row: &'a [(String, String)], column: &str) -> Option<&'a str> {
    row.iter()
        .find(|(h, _)| h == column)
        .map(|(_, v)| v.as_str())
}
