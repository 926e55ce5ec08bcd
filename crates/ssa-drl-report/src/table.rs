//! A rendered table: a header and rows of already formatted cells, written as Markdown (for the
//! README), LaTeX (for papers) and CSV (for spreadsheets and notebooks). Every file is written to
//! a temporary name and renamed into place, so a failed report leaves no half-written table.

use std::fs;
use std::path::{Path, PathBuf};

use crate::ReportError;

#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// File stem and LaTeX label, e.g. `table4`.
    pub name: String,
    pub caption: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Notes under the table (Markdown and LaTeX; the CSV stays one header and its rows).
    pub notes: Vec<String>,
}

impl Table {
    pub fn new(name: &str, caption: &str, header: Vec<String>) -> Table {
        Table {
            name: name.to_string(),
            caption: caption.to_string(),
            header,
            rows: Vec::new(),
            notes: Vec::new(),
        }
    }

    /// The cell in `row` under the header `column` (tests and notebooks look values up by name).
    pub fn cell(&self, row: usize, column: &str) -> Option<&str> {
        let i = self.header.iter().position(|h| h == column)?;
        self.rows.get(row)?.get(i).map(String::as_str)
    }

    pub fn to_markdown(&self) -> String {
        let line = |cells: &[String]| format!("| {} |\n", cells.join(" | "));
        let mut out = format!("**{}.** {}\n\n", self.name, self.caption);
        out += &line(&self.header);
        out += &format!("|{}\n", "---|".repeat(self.header.len()));
        for row in &self.rows {
            out += &line(row);
        }
        if !self.notes.is_empty() {
            out += "\n";
            for note in &self.notes {
                out += &format!("- {note}\n");
            }
        }
        out
    }

    pub fn to_latex(&self) -> String {
        let mut out = String::from("\\begin{table*}[htbp]\n\\centering\n");
        out += &format!(
            "\\caption{{{}}}\n\\label{{{}}}\n",
            latex(&self.caption),
            self.name
        );
        out += &format!(
            "\\begin{{tabular}}{{{}}}\n\\hline\n",
            "c".repeat(self.header.len())
        );
        let line = |cells: &[String]| {
            let cells: Vec<String> = cells.iter().map(|c| latex(c)).collect();
            format!("{} \\\\\n", cells.join(" & "))
        };
        out += &line(&self.header);
        out += "\\hline\n";
        for row in &self.rows {
            out += &line(row);
        }
        out += "\\hline\n\\end{tabular}\n";
        for note in &self.notes {
            out += &format!("\\par\\footnotesize {}\n", latex(note));
        }
        out += "\\end{table*}\n";
        out
    }

    pub fn to_csv(&self) -> String {
        let line = |cells: &[String]| {
            let cells: Vec<String> = cells.iter().map(|c| csv(c)).collect();
            format!("{}\n", cells.join(","))
        };
        let mut out = line(&self.header);
        for row in &self.rows {
            out += &line(row);
        }
        out
    }

    /// Writes `<name>.md`, `<name>.tex`, `<name>.csv` under `dir`.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
        [
            ("md", self.to_markdown()),
            ("tex", self.to_latex()),
            ("csv", self.to_csv()),
        ]
        .into_iter()
        .map(|(ext, text)| {
            let path = dir.join(format!("{}.{ext}", self.name));
            write_atomic(&path, &text)?;
            Ok(path)
        })
        .collect()
    }
}

/// Escapes LaTeX specials; `±` becomes `$\pm$`.
fn latex(text: &str) -> String {
    let mut out = String::new();
    for c in text.chars() {
        match c {
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '±' => out += "$\\pm$",
            '×' => out += "$\\times$",
            '~' => out += "\\textasciitilde{}",
            '^' => out += "\\textasciicircum{}",
            '\\' => out += "\\textbackslash{}",
            _ => out.push(c),
        }
    }
    out
}

/// Quotes a CSV field when it holds a comma, quote or newline.
fn csv(text: &str) -> String {
    if text.contains([',', '"', '\n']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// Temporary file next to `path`, then rename (no partial file on failure).
pub(crate) fn write_atomic(path: &Path, text: &str) -> Result<(), ReportError> {
    let io = |action| {
        let file = path.to_path_buf();
        move |source| ReportError::Io {
            file,
            action,
            source,
        }
    };
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).map_err(io("creating its directory"))?;
    }
    let tmp = tmp_path(path);
    fs::write(&tmp, text).map_err(io("writing"))?;
    fs::rename(&tmp, path).map_err(io("renaming into place"))
}

/// Marks a report's temporary files; a killed report leaves one, [`remove_leftovers`] clears it.
const TMP_MARKER: &str = ".tmp-";

/// `<stem>.tmp-<pid>.<ext>`: the extension stays (the PNG encoder picks the format by it).
pub(crate) fn tmp_path(path: &Path) -> PathBuf {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let name = match path.extension() {
        Some(ext) => format!(
            "{stem}{TMP_MARKER}{}.{}",
            std::process::id(),
            ext.to_string_lossy()
        ),
        None => format!("{stem}{TMP_MARKER}{}", std::process::id()),
    };
    path.with_file_name(name)
}

/// Removes temporary files a killed report left in `dir` (only ours: with the marker).
pub(crate) fn remove_leftovers(dir: &Path) -> Result<(), ReportError> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        if entry.file_name().to_string_lossy().contains(TMP_MARKER) {
            fs::remove_file(entry.path()).map_err(|source| ReportError::Io {
                file: entry.path(),
                action: "removing a leftover temporary file",
                source,
            })?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_markdown_latex_and_csv() {
        let mut t = Table::new("t", "Energy & time", vec!["a_b".into(), "x".into()]);
        t.rows.push(vec!["1.00 ± 0.50".into(), "p,q".into()]);
        assert!(t.to_markdown().contains("| 1.00 ± 0.50 | p,q |"));
        let tex = t.to_latex();
        assert!(tex.contains("a\\_b & x \\\\"), "{tex}");
        assert!(tex.contains("1.00 $\\pm$ 0.50"), "{tex}");
        assert!(tex.contains("Energy \\& time"), "{tex}");
        assert_eq!(t.to_csv(), "a_b,x\n1.00 ± 0.50,\"p,q\"\n");
        assert_eq!(t.cell(0, "x"), Some("p,q"));
        t.notes.push("n = 2 seeds".into());
        assert!(t
            .to_markdown()
            .ends_with("| 1.00 ± 0.50 | p,q |\n\n- n = 2 seeds\n"));
        assert!(t
            .to_latex()
            .contains("\\end{tabular}\n\\par\\footnotesize n = 2 seeds\n"));
        assert_eq!(t.to_csv(), "a_b,x\n1.00 ± 0.50,\"p,q\"\n");
    }
}
