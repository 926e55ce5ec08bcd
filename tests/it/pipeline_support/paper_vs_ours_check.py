import sys, csv, math, duckdb
root, tables = sys.argv[1], sys.argv[2]
# One experiment's files: DuckDB refuses a glob whose files have different partition keys.
ep = f"read_parquet('{root}/experiment=basic/**/episodes.parquet', hive_partitioning = true)"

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
