//! The transcription against the paper itself: table4, tablecompare and table5 re-parsed from
//! the .tex (a small tabular reader written here, independent of the data file) must equal
//! `data/paper-results.toml` number by number, table5's bold rows must be its `transferable`
//! list, and every quoted claim must be in the text. The paper lives outside the repository
//! (`../shared/paper/ssa-drl-paper.tex` beside a checkout, or `SSA_DRL_PAPER_TEX`): where it is
//! absent (a clean CI clone) the test is skipped with a note; the data file's own checks
//! (`paper::tests`) run everywhere.

use std::path::PathBuf;

use ssa_drl_report::paper::{PaperResults, SECTIONS};

fn paper_tex() -> Option<String> {
    let mut candidates = Vec::new();
    if let Ok(p) = std::env::var("SSA_DRL_PAPER_TEX") {
        candidates.push(PathBuf::from(p));
    }
    // A checkout's ancestors: /work/main/.. or /work/wt/<name>/../.. hold `shared/`.
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    for dir in manifest.ancestors() {
        candidates.push(dir.join("shared/paper/ssa-drl-paper.tex"));
    }
    candidates
        .into_iter()
        .find_map(|p| std::fs::read_to_string(p).ok())
}

/// A table cell without its markup, and whether it was bold.
fn clean(cell: &str) -> (String, bool) {
    let mut s = cell.trim().to_string();
    let mut bold = false;
    for (open, is_bold) in [
        ("\\multirow{", false),
        ("\\multicolumn{", false),
        ("$\\underline{", false),
        ("\\textbf{", true),
    ] {
        while let Some(i) = s.find(open) {
            // \multirow{n}{*}{X} and \multicolumn{n}{c}{X}: X is the last brace group.
            let args = if open.starts_with("\\multi") { 3 } else { 1 };
            let mut pos = i + open.len() - 1;
            let mut content = String::new();
            for _ in 0..args {
                let (inner, end) = brace_group(&s, pos);
                content = inner;
                pos = end;
            }
            let mut end = pos;
            if open.starts_with('$') && s[end..].starts_with('$') {
                end += 1;
            }
            s = format!("{}{}{}", &s[..i], content, &s[end..]);
            bold |= is_bold;
        }
    }
    (s.trim().to_string(), bold)
}

/// The text of the brace group opening at byte `open` and the byte after its closing brace.
fn brace_group(s: &str, open: usize) -> (String, usize) {
    assert_eq!(&s[open..=open], "{", "{s}");
    let mut depth = 0;
    for (i, c) in s[open..].char_indices() {
        match c {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return (s[open + 1..open + i].to_string(), open + i + 1);
                }
            }
            _ => {}
        }
    }
    panic!("unbalanced braces in {s}")
}

/// The body rows of the tabular after `\label{label}`: cells cleaned, rows whose last cell is a
/// number (the header rows end in a name).
fn rows(tex: &str, label: &str) -> Vec<Vec<(String, bool)>> {
    let start = tex
        .find(&format!("\\label{{{label}}}"))
        .unwrap_or_else(|| panic!("no \\label{{{label}}}"));
    let end = start + tex[start..].find("\\end{tabular}").unwrap();
    let body = &tex[start..end];
    body.split("\\\\")
        .map(|r| {
            let mut r = r.replace("\\hline", "");
            while let Some(i) = r.find("\\cline{") {
                let (_, e) = brace_group(&r, i + 6);
                r = format!("{}{}", &r[..i], &r[e..]);
            }
            r.split('&').map(clean).collect::<Vec<_>>()
        })
        .filter(|cells| cells.len() > 3)
        .filter(|cells| cells.last().is_some_and(|(c, _)| c.parse::<f64>().is_ok()))
        .collect()
}

fn number(cell: &(String, bool)) -> f64 {
    cell.0
        .parse()
        .unwrap_or_else(|_| panic!("not a number: {:?}", cell.0))
}

fn pm(cell: &(String, bool)) -> (f64, f64) {
    let (a, b) = cell.0.split_once("$\\pm$").expect("ave $\\pm$ std");
    (a.trim().parse().unwrap(), b.trim().parse().unwrap())
}

/// Section ids in table order from "1"/"" + "Up"/"Down" cells.
fn section_ids(cells: &[Vec<(String, bool)>], dir_col: usize) -> Vec<String> {
    let mut num = String::new();
    cells
        .iter()
        .map(|c| {
            if !c[0].0.is_empty() {
                num = c[0].0.clone();
            }
            format!("{}-{num}", c[dir_col].0.to_lowercase())
        })
        .collect()
}

fn normalise(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[test]
fn data_file_matches_the_papers_tables_and_text() {
    let Some(tex) = paper_tex() else {
        eprintln!(
            "note: skipping the .tex comparison: no shared/paper/ssa-drl-paper.tex above this \
             checkout (set SSA_DRL_PAPER_TEX); the data file's own checks still run"
        );
        return;
    };
    let p = PaperResults::shipped();

    // table4: 16 rows of schedule, 2 x time, energy, 2 x energy, 2 x overspeed.
    let t4 = rows(&tex, "table4");
    assert_eq!(t4.len(), 16);
    assert_eq!(section_ids(&t4, 1), SECTIONS);
    for (cells, row) in t4.iter().zip(&p.table4.rows) {
        let s = &row.section;
        assert_eq!(number(&cells[2]), row.time_s, "{s} time");
        assert_eq!(number(&cells[5]), row.energy_kwh, "{s} energy");
        // The mean +- std cells: SAC and DDPG time (3, 4), SAC and DDPG energy (6, 7).
        let (sac, ddpg) = (&row.sac, &row.ddpg);
        let spreads = [
            (3, (sac.time_mean_s, sac.time_std_s)),
            (4, (ddpg.time_mean_s, ddpg.time_std_s)),
            (6, (sac.energy_mean_kwh, sac.energy_std_kwh)),
            (7, (ddpg.energy_mean_kwh, ddpg.energy_std_kwh)),
        ];
        for (cell, want) in spreads {
            assert_eq!(pm(&cells[cell]), want, "{s}");
        }
        assert_eq!(number(&cells[8]), f64::from(row.sac.overspeed), "{s}");
        assert_eq!(number(&cells[9]), f64::from(row.ddpg.overspeed), "{s}");
    }

    // tablecompare: per section-direction a "Protect Times" row (train SSA-SAC, Sh-SAC,
    // SSA-DDPG, Sh-DDPG, then execution) and a "Comparison" row (train SAC, DDPG, exec SAC, DDPG).
    let tc = rows(&tex, "tablecompare");
    assert_eq!(tc.len(), 32);
    let protect: Vec<_> = tc.iter().step_by(2).cloned().collect();
    let comparison: Vec<_> = tc.iter().skip(1).step_by(2).collect();
    assert_eq!(section_ids(&protect, 1), SECTIONS);
    for (i, section) in SECTIONS.iter().enumerate() {
        let v: Vec<f64> = protect[i][3..].iter().map(number).collect();
        let c: Vec<f64> = comparison[i][3..].iter().map(number).collect();
        assert_eq!((v.len(), c.len()), (8, 4), "{section}");
        for (phase, off) in [("training", 0), ("execution", 1)] {
            let r = p.tablecompare_row(section, phase).unwrap();
            let got = [
                r.sac.ssa,
                r.sac.shield,
                r.ddpg.ssa,
                r.ddpg.shield,
                r.sac.comparison_percent,
                r.ddpg.comparison_percent,
            ];
            let want = [
                v[4 * off],
                v[4 * off + 1],
                v[4 * off + 2],
                v[4 * off + 3],
                c[2 * off],
                c[2 * off + 1],
            ];
            assert_eq!(got, want, "{section} {phase}");
        }
    }

    // table5: 14 rows; bold rows are the transferable ones.
    let t5 = rows(&tex, "table5");
    assert_eq!(t5.len(), 14);
    let ids = section_ids(&t5, 1);
    let mut bold = Vec::new();
    for ((cells, id), row) in t5.iter().zip(&ids).zip(&p.table5.rows) {
        assert_eq!(id, &row.section);
        let actor = &cells[2].0;
        assert_eq!(
            actor,
            &format!("Section8(SSA-{})", row.algo.to_uppercase()),
            "{id}"
        );
        let got = [
            row.time_s,
            row.real_energy_kwh,
            row.protect_counts,
            row.noise_test,
            f64::from(row.maximum_step),
        ];
        let want: Vec<f64> = cells[3..8].iter().map(number).collect();
        assert_eq!(got.to_vec(), want, "{id}");
        if cells[3].1 {
            bold.push(id.clone());
        }
    }
    let mut transferable = p.table5.transferable.clone();
    transferable.sort();
    bold.sort();
    assert_eq!(bold, transferable);

    // Every quoted sentence is the paper's, word for word.
    let text = normalise(&tex);
    for c in &p.claims {
        assert!(
            text.contains(&normalise(&c.quote)),
            "{}: quote not in the paper: {}",
            c.id,
            c.quote
        );
        assert!(
            tex.contains(&format!("\\label{{{}}}", c.label)),
            "{}: no \\label{{{}}}",
            c.id,
            c.label
        );
    }
    for label in [
        &p.setup.label,
        &p.setup.schedule_margin_label,
        &p.robustness.label,
        &p.ablation.label,
    ] {
        assert!(tex.contains(&format!("\\label{{{label}}}")), "{label}");
    }
    for (k, v) in &p.robustness.pcc_above {
        assert!(text.contains(&format!("{v}")), "robustness bound {k} = {v}");
    }
}
