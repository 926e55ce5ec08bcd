//! `paper-vs-ours`: one row per claim of the paper (and scope), with what the paper says, our
//! deciding numbers and the verdict. Each claim is decided beside the table that holds its
//! numbers (`table4`, `tablecompare`, `table5`, `robustness`, `adexp`); this file collects them.

use super::{adexp, robustness, table4, table5, tablecompare, Context, STATS_NOTE};
use crate::table::Table;
use crate::ReportError;

/// One verdict row.
pub(super) struct ClaimRow {
    pub(super) id: &'static str,
    pub(super) scope: String,
    pub(super) paper: String,
    pub(super) ours: String,
    pub(super) verdict: String,
}

/// The `paper-vs-ours` table: every claim's rows, in the paper's order of the tables.
pub(super) fn claims(ctx: &Context) -> Result<Table, ReportError> {
    let mut rows = Vec::new();
    table4::zero_overspeed(ctx, &mut rows)?;
    tablecompare::protect_claims(ctx, &mut rows)?;
    table4::schedule_claims(ctx, &mut rows)?;
    table5::transfer_claims(ctx, &mut rows)?;
    robustness::robustness_claim(ctx, &mut rows)?;
    adexp::adexp_claim(ctx, &mut rows)?;
    let mut t = Table::new(
        "paper-vs-ours",
        "The paper's claims beside verdicts from our results, with the numbers that decide them",
        ["Claim", "Label", "Scope", "Paper", "Ours", "Verdict"]
            .map(String::from)
            .to_vec(),
    );
    for r in rows {
        let c = ctx.paper.claim(r.id);
        t.rows.push(vec![
            r.id.to_string(),
            c.label.clone(),
            r.scope,
            r.paper,
            r.ours,
            r.verdict,
        ]);
    }
    t.notes.push(STATS_NOTE.into());
    for c in &ctx.paper.claims {
        let quote = c.quote.replace("$\\%$", "%");
        t.notes.push(format!("{} ({}): \"{quote}\"", c.id, c.label));
    }
    // CSV cells stay comma-free (the report's readers split on commas).
    for row in &mut t.rows {
        for cell in row {
            *cell = cell.replace(',', ";");
        }
    }
    Ok(t)
}

/// "none" for an empty list, else the items joined.
pub(super) fn list(items: &[String]) -> String {
    if items.is_empty() {
        "none".into()
    } else {
        items.join("; ")
    }
}
