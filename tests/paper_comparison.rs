//! `paper-vs-ours` end to end on a reduced real pipeline (SAC and DDPG, shield and SSA, two seeds,
//! a fixed policy; tiny budgets, coarse distance steps): `run` ends with the report, whose
//! paper-vs-ours and optimality-gap tables are then recomputed independently from the Parquet
//! files with DuckDB (not the report's polars code) and compared cell by cell. Needs python3 with
//! duckdb (`.ci/run` installs it); without it the test fails when `CI=true` and skips the Python
//! part with a note otherwise.

mod pipeline_support;

use std::fs;
use std::process::Command;

use pipeline_support::*;
use ssa_drl_report::inspect;

/// Recomputes, from the Parquet files alone: per-seed means then mean ± std over seeds of the
/// protect times (tablecompare, every section/algo/phase), the signed reduction and its verdict;
/// table4's SSA running time and summed overspeed; the optimality gap's net energy and its
/// difference to the optimum the table states. Prints "paper-vs-ours ok N" with the cells checked.
const CHECK: &str = r#"
import sys, csv, math, duckdb
root, tables = sys.argv[1], sys.argv[2]
ep = f"read_parquet('{root}/**/episodes.parquet', hive_partitioning = true)"

def rows(name):
    with open(f"{tables}/{name}.csv", newline="") as f:
        return list(csv.DictReader(f))

def num(cell):
    return float(cell.split(" ± ")[0])

def std(cell):
    return float(cell.split(" ± ")[1]) if " ± " in cell else None

def close(a, b, what):
    assert abs(a - b) <= 0.0051, (what, a, b)

checked = 0
protect = {}
for section, algo, variant, phase, mean, sd, n in duckdb.sql(f"""
    with s as (select section, algo, variant, phase, seed, avg(interventions) v from {ep}
               where experiment = 'basic' and variant in ('ssa', 'shield') group by all)
    select section, algo, variant, phase, avg(v), stddev_samp(v), count(*) from s group by all
""").fetchall():
    protect[(section, algo, variant, phase)] = (mean, sd, n)
process = {"training": "Train", "execution": "Execution"}
table = {(r["Section"], r["Direction"], r["Process"], r["Algorithm"]): r
         for r in rows("paper-vs-ours-tablecompare")}
for (section, algo, variant, phase), (mean, sd, n) in protect.items():
    if variant != "ssa":
        continue
    direction, number = section.split("-")
    r = table[(number, direction.capitalize(), process[phase], algo.upper())]
    sh_mean, sh_sd, _ = protect[(section, algo, "shield", phase)]
    close(num(r["SSA-DRL ours"]), mean, (section, algo, phase, "ssa"))
    close(std(r["SSA-DRL ours"]), sd, (section, algo, phase, "ssa std"))
    close(num(r["Sh-DRL ours"]), sh_mean, (section, algo, phase, "shield"))
    assert r["Seeds"] == str(n), r
    if sh_mean > 0:
        reduction = (sh_mean - mean) / sh_mean * 100
        close(float(r["Reduction (%) ours"]), reduction, (section, algo, phase, "reduction"))
    verdict = r["Verdict: SSA-DRL protects less"]
    assert verdict.startswith("holds" if mean < sh_mean else "does not hold"), (r, mean, sh_mean)
    checked += 1

t4 = {(r["Section"], r["Direction"], r["Algorithm"]): r for r in rows("paper-vs-ours-table4")}
for section, algo, mean, sd, n in duckdb.sql(f"""
    with s as (select section, algo, seed, avg(running_time_s) v from {ep}
               where experiment = 'basic' and variant = 'ssa' and phase = 'execution' group by all)
    select section, algo, avg(v), stddev_samp(v), count(*) from s group by all
""").fetchall():
    direction, number = section.split("-")
    r = t4[(number, direction.capitalize(), "SSA-" + algo.upper())]
    close(num(r["Time (s) ours"]), mean, (section, algo, "time"))
    close(std(r["Time (s) ours"]), sd, (section, algo, "time std"))
    assert r["Seeds"] == str(n), r
    over = duckdb.sql(f"""select sum(overspeed_steps) from {ep} where experiment = 'basic'
        and variant = 'ssa' and section = '{section}' and algo = '{algo}'""").fetchall()[0][0]
    assert r["Overspeed ours"] == str(int(over)), (r, over)
    checked += 1

gap = {(r["Section"], r["Direction"], r["Controller"]): r for r in rows("optimality-gap")}
label = lambda a, v: {"ssa": "SSA-", "shield": "Sh-", "drl": ""}.get(v, "") + (a.upper() if v != "none" else a)
for section, algo, variant, e_mean, t_mean in duckdb.sql(f"""
    with s as (select section, algo, variant, seed, avg(energy_net_kwh) e, avg(running_time_s) t
               from {ep} where experiment = 'basic' and phase = 'execution' and algo != 'optimal'
               group by all)
    select section, algo, variant, avg(e), avg(t) from s group by all
""").fetchall():
    direction, number = section.split("-")
    r = gap[(number, direction.capitalize(), label(algo, variant))]
    close(num(r["Net energy (kWh)"]), e_mean, (section, algo, variant, "energy"))
    close(float(r["DP limit (s)"]), round(t_mean * 10) / 10, (section, algo, variant, "limit"))
    if r["DP optimum (kWh)"][0].isdigit():
        optimum = float(r["DP optimum (kWh)"])
        close(float(r["Above the optimum (kWh)"]), e_mean - optimum, (section, algo, variant, "gap"))
        # The DP's own time never exceeds its limit (which is our mean time, to 0.1 s).
        assert float(r["DP running time (s)"]) <= float(r["DP limit (s)"]) + 0.011, r
        checked += 1
print("paper-vs-ours ok", checked)
"#;

fn python_has_duckdb() -> bool {
    Command::new("python3")
        .args(["-c", "import duckdb"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn paper_vs_ours_from_a_reduced_pipeline_agrees_with_duckdb() {
    let dir = temp_dir("paper-vs-ours");
    let pipeline = dir.join("pvo.toml");
    fs::write(
        &pipeline,
        format!(
            "name = \"pvo\"\nexperiment = \"basic\"\nline = \"{LINE}\"\n[grid]\n\
             sections = [\"up-1\"]\nalgos = [\"sac\", \"ddpg\", \"switching:800\"]\n\
             variants = [\"shield\", \"ssa\"]\nseeds = [1, 2]\n[budget]\nepisodes = 3\n\
             execution_episodes = 2\n[env]\ndx_m = 100.0\n"
        ),
    )
    .unwrap();
    let results = dir.join("r");
    let summary = run_pipeline_ok(&pipeline, &results, &["--jobs", "2"]);
    assert!(
        summary.contains("10 cells (shard 0/1): 10 ran"),
        "{summary}"
    );
    let tables = results.join("tables");
    for name in [
        "paper-vs-ours",
        "paper-vs-ours-table4",
        "paper-vs-ours-tablecompare",
        "optimality-gap",
    ] {
        assert!(tables.join(format!("{name}.csv")).is_file(), "{name}");
    }
    // The shield's guarantee: SSA-DRL never overspeeds, so the claim holds wherever it ran.
    let claims = tables.join("paper-vs-ours.csv");
    for algo in ["SAC", "DDPG"] {
        let row = inspect::csv_row(
            &claims,
            &[
                "zero-overspeed",
                "table4",
                &format!("SSA-{algo} basic: every section; training + execution"),
            ],
        )
        .expect("zero-overspeed row");
        assert_eq!(inspect::value(&row, "Verdict"), Some("holds"), "{row:?}");
    }
    // The fixed policy stops: the CLI solved the DP at its running time.
    let row = inspect::csv_row(
        &tables.join("optimality-gap.csv"),
        &["1", "Up", "switching:800"],
    )
    .expect("switching:800 row");
    let optimum: f64 = inspect::value(&row, "DP optimum (kWh)")
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no optimum: {row:?}"));
    let ours: f64 = inspect::value(&row, "Net energy (kWh)")
        .and_then(|v| v.split(" ± ").next()?.parse().ok())
        .unwrap();
    // Coasting from 800 m is slower than the fastest run: the DP at its time saves energy.
    assert!(optimum <= ours + 0.05, "{row:?}");

    if !python_has_duckdb() {
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("CI=true but python3 cannot import duckdb: run `pip install duckdb`");
        }
        eprintln!(
            "note: skipping the DuckDB recomputation (python3 lacks duckdb; `pip install duckdb`)"
        );
        return;
    }
    let out = Command::new("python3")
        .args([
            "-c",
            CHECK,
            results.to_str().unwrap(),
            tables.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // 4 tablecompare rows (2 algos x 2 phases), 2 table4 rows, and at least the fixed policy's gap.
    let checked: usize = text
        .trim()
        .rsplit(' ')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(checked >= 7, "{text}");
}
