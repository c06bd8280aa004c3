//! `twinlayer sweep` and `twinlayer compare`: grids over fields and seeds,
//! runs side by side, their files and figures.

use std::time::Duration;

use crate::common::{Work, eventually, json, read, stderr, stdout};

/// The rows of a `sweep.csv` as (header, rows of fields); no field here is quoted.
fn table(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let head = lines.next().unwrap().split(',').map(String::from).collect();
    (head, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

fn column(head: &[String], name: &str) -> usize {
    head.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name} in {head:?}"))
}

/// Guards the paper's grid (issue: γ_t over 0.2:1.0:0.1 × λ_t over five
/// values): 45 rows, one per point, a heat map per layer with the Theorem 1
/// boundary, `sweep.md`; the row for γ_t = 0.6, λ_t = 1 has exactly the
/// bounds `sim paper` writes, bit for bit; and the same sweep on one job
/// writes the same `sweep.csv`.
#[test]
fn the_papers_gain_grid() {
    let w = Work::new();
    let grid = ["--vary", "twin_control.gamma=0.2:1.0:0.1", "--vary", "twin_control.lambda=0.25,0.5,1,2,4"];
    let mut args = vec!["sweep", "paper"];
    args.extend(grid);
    args.extend(["--out", "s"]);
    let o = w.run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("45 runs of 45 (45 points × 1 seed)"), "{}", stdout(&o));
    let csv = read(&w.path("s/sweep.csv"));
    let (head, rows) = table(&csv);
    assert_eq!(rows.len(), 45);
    let (g, l) = (column(&head, "twin_control.gamma"), column(&head, "twin_control.lambda"));
    let row = rows.iter().find(|r| r[g] == "0.6" && r[l] == "1").expect("the paper's point");
    assert!(w.run(&["-q", "sim", "paper", "--out", "sim"]).status.success());
    let m = &json(&w.path("sim/summary.json"))["metrics"];
    for (col, want) in [("tl_bound", &m["tl"]["max_abs_after"]), ("cpl_bound", &m["cpl"]["max_abs_after"])] {
        let got: f64 = row[column(&head, col)].parse().unwrap();
        assert_eq!(got.to_bits(), want.as_f64().unwrap().to_bits(), "{col}");
    }
    assert_eq!(row[column(&head, "t1a_holds")], "true");
    // Some points break down (γ_t large, λ_t small), said in the row.
    assert!(rows.iter().any(|r| !r[column(&head, "breakdown_step")].is_empty()));
    let heat = read(&w.path("s/sweep-heat-tl.svg"));
    assert!(
        heat.contains("where eq. (16), Theorem 1 (a) stops") && heat.contains("claimed 0.32"),
        "the heat map's notes"
    );
    // Theorem 1 (a) and eq. (16) (γ_t < 1) hold on part of the grid only, so the boundary runs through it.
    assert!(heat.contains("(19 of 45 cells)"), "the boundary's cells");
    for f in ["sweep-heat-tl.png", "sweep-heat-cpl.svg", "sweep-heat-cpl.png", "sweep.md", "scenario.toml"] {
        assert!(std::fs::metadata(w.path(&format!("s/{f}"))).is_ok_and(|m| m.len() > 0), "{f}");
    }
    let md = read(&w.path("s/sweep.md"));
    assert!(md.contains("| 0.6 | 1 | 0.4925 | 0.5857 | 0/1 |"), "{md}");
    // R6 (η_c = 1) fails everywhere: the best point is where the rest hold
    // (finding: "best point: None", without saying why).
    assert!(md.contains("Theorem 2, proof (R6) (0 < η_c < 1) fails at every point"), "{md}");
    assert!(md.contains("`twin_control.gamma` = 0.6, `twin_control.lambda` = 1: CPL bound 0.5857"), "{md}");
    let mut one = vec!["sweep", "paper", "--jobs", "1", "--no-figures", "--out", "one"];
    one.extend(grid);
    assert!(w.run(&one).status.success());
    assert!(read(&w.path("one/sweep.csv")) == csv, "one job and two give other rows");
    assert!(!w.path("one/sweep-heat-tl.svg").exists(), "--no-figures drew figures");
}

/// Guards a sweep over the control law, a categorical field (DESIGN.md
/// §11): `--vary twin_control.law=dmfac,pid,wmsr` over two seeds gives six
/// rows, each law's bounds those of its own `sim`, and the theorem columns
/// empty where the law is not the paper's.
#[test]
fn a_sweep_over_the_law() {
    let w = Work::new();
    let tables = ["--set", "twin_control.pid={ kp = 0.1, ki = 0.2 }", "--set", "twin_control.wmsr={ trim = 1 }"];
    let mut args = vec!["sweep", "paper", "--vary", "twin_control.law=dmfac,pid,wmsr", "--seeds", "1,2"];
    args.extend(tables);
    args.extend(["--no-figures", "--out", "s"]);
    let o = w.run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let (head, rows) = table(&read(&w.path("s/sweep.csv")));
    assert_eq!(rows.len(), 6);
    let (law, t1) = (column(&head, "twin_control.law"), column(&head, "t1a_holds"));
    for name in ["dmfac", "pid", "wmsr"] {
        let row = rows.iter().find(|r| r[law] == name).expect(name);
        let mut sim = vec!["-q", "sim", "paper", "--no-figures", "--out", name, "--set"];
        let set = format!("twin_control.law={name}");
        sim.push(&set);
        sim.extend(tables);
        assert!(w.run(&sim).status.success(), "{name}");
        let m = &json(&w.path(&format!("{name}/summary.json")))["metrics"];
        let got: f64 = row[column(&head, "cpl_bound")].parse().unwrap();
        assert_eq!(got.to_bits(), m["cpl"]["max_abs_after"].as_f64().unwrap().to_bits(), "{name}");
        assert_eq!(row[t1].is_empty(), name != "dmfac", "{name}: {}", row[t1]);
    }
}

/// Guards the detection columns (a sweep over an attack's magnitude is the
/// detectors' detection curve): paper-fdi's bias on 0->1 swept from
/// v + 0.001 to v + 0.3 gives `detected`, `missed`, `false_alarms`, `alarms`
/// and `first_delay` per row, each equal to the numbers `sim` of that point
/// writes in its summary; there the tiny bias's window is missed and the
/// large one's detected, so the large bias's row detects more and misses less.
#[test]
fn a_sweep_over_an_attacks_magnitude_scores_the_detectors() {
    let w = Work::new();
    let values = ["v + 0.001", "v + 0.3"];
    let vary = format!("attack.fdi[0].value={}", values.map(|v| format!("\"{v}\"")).join(","));
    let o = w.run(&["sweep", "paper-fdi", "--vary", &vary, "--no-figures", "--out", "s"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (head, rows) = table(&read(&w.path("s/sweep.csv")));
    assert_eq!(rows.len(), 2);
    let cell = |r: usize, name: &str| rows[r][column(&head, name)].clone();
    let mut caught = Vec::new();
    for (r, v) in values.iter().enumerate() {
        let out = format!("sim{r}");
        let set = format!("attack.fdi[0].value=\"{v}\"");
        assert!(w.run(&["-q", "sim", "paper-fdi", "--no-figures", "--set", &set, "--out", &out]).status.success());
        let d = &json(&w.path(&format!("{out}/summary.json")))["detection"];
        let attacks = d["attacks"].as_array().unwrap();
        let missed = d["missed"].as_u64().unwrap();
        assert_eq!(cell(r, "detected"), (attacks.len() as u64 - missed).to_string(), "{v}");
        assert_eq!(cell(r, "missed"), missed.to_string(), "{v}");
        assert_eq!(cell(r, "false_alarms"), d["false_alarms"].to_string(), "{v}");
        assert_eq!(cell(r, "alarms"), d["alarms"].to_string(), "{v}");
        let first = attacks.iter().find_map(|a| a["delay"].as_u64()).map_or(String::new(), |k| k.to_string());
        assert_eq!(cell(r, "first_delay"), first, "{v}");
        let bias = attacks.iter().find(|a| a["attack"].as_str().unwrap().starts_with("fdi on 0->1")).unwrap();
        caught.push(!bias["delay"].is_null());
    }
    assert_eq!(caught, [false, true], "the tiny bias is missed, the large one caught");
    let n = |r: usize, name: &str| cell(r, name).parse::<u64>().unwrap();
    assert!(n(1, "detected") > n(0, "detected") && n(1, "missed") < n(0, "missed"));
    let md = read(&w.path("s/sweep.md"));
    assert!(md.contains("| windows detected | missed | false alarms | alarms | first delay |"), "{md}");
}

/// Guards seeds (issue: `--seeds 1..32` on `paper-random-dos`): 32 rows per
/// point, statistics over them in `sweep.md`, the bounds' figure and box
/// plots; seeds change the random DoS, so the bounds differ between seeds.
#[test]
fn statistics_over_seeds() {
    let w = Work::new();
    let o = w.run(&[
        "sweep",
        "paper-random-dos",
        "--vary",
        "agent_control.gamma=0.4,0.8",
        "--seeds",
        "1..32",
        "--out",
        "s",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (head, rows) = table(&read(&w.path("s/sweep.csv")));
    assert_eq!(rows.len(), 64);
    let seed = column(&head, "seed");
    assert_eq!(rows.iter().filter(|r| r[seed] == "17").count(), 2);
    let tl = column(&head, "tl_bound");
    let distinct: std::collections::BTreeSet<&str> = rows.iter().map(|r| r[tl].as_str()).collect();
    assert!(distinct.len() > 1, "every seed gave the same bound");
    let md = read(&w.path("s/sweep.md"));
    assert!(md.contains("2 points × 32 seeds (1 … 32)") && md.contains("95 % CI") && md.contains("0/32"), "{md}");
    for f in ["sweep-bounds.svg", "sweep-bounds.png", "sweep-box.svg", "sweep-box.png"] {
        assert!(w.path(&format!("s/{f}")).exists(), "{f}");
    }
    // sweep-summary.csv is sweep.md's table unrounded (finding: mean, std
    // and CI were in the Markdown only).
    let (shead, srows) = table(&read(&w.path("s/sweep-summary.csv")));
    assert_eq!(srows.len(), 2);
    for r in &srows {
        let v = |name: &str| r[column(&shead, name)].parse::<f64>().unwrap();
        let cells = format!(
            "| {} | {:.4} | {:.4} | [{:.4}, {:.4}] | {:.4} | {:.4} | {:.4} | {:.4} | [{:.4}, {:.4}] | {:.4} | {:.4} | {}/{} |",
            r[0],
            v("tl_mean"),
            v("tl_std"),
            v("tl_ci95_low"),
            v("tl_ci95_high"),
            v("tl_min"),
            v("tl_max"),
            v("cpl_mean"),
            v("cpl_std"),
            v("cpl_ci95_low"),
            v("cpl_ci95_high"),
            v("cpl_min"),
            v("cpl_max"),
            r[column(&shead, "breakdowns")],
            r[column(&shead, "runs")],
        );
        assert!(md.contains(&cells), "sweep.md lacks {cells}\n{md}");
    }
}

/// The columns of schema 2 of `sweep.csv` after the varied fields, when no
/// run has detectors, before the per-follower bounds.
const SCHEMA_2: [&str; 29] = [
    "seed",
    "tl_bound",
    "cpl_bound",
    "tl_worst_follower",
    "cpl_worst_follower",
    "tl_rms",
    "cpl_rms",
    "dos_share",
    "dchi_error_rms",
    "dchi_error_max",
    "assumption_violations",
    "last_step",
    "breakdown_step",
    "breakdown_layer",
    "breakdown_follower",
    "breakdown_cause",
    "breakdown_quantity",
    "t1a",
    "t1a_holds",
    "t1b",
    "t1b_holds",
    "eq16_holds",
    "t2c",
    "t2c_holds",
    "r6",
    "r6_holds",
    "compensator",
    "compensator_holds",
    "conditions_hold",
];

/// Guards `sweep.csv`'s schema (findings: names made from prose such as
/// `the_compensator_s_gain_bound`, a column always empty, a broken-down run
/// with `tl_bound=910304.3`, the breakdown a sentence, no per-follower
/// bounds, no warning for an attack beyond d̄): the columns are schema 2's
/// exactly, then each follower's bounds; numbers parse, holds are true,
/// false or empty; a run that broke down has no bound and its breakdown as
/// fields; an attack beyond d̄ counts its warnings; the per-follower bounds'
/// greatest is the layer's bound, at the worst follower.
#[test]
fn the_sweep_tables_schema() {
    let w = Work::new();
    let o = w.run(&[
        "sweep",
        "paper",
        "--vary",
        "twin_control.gamma=0.6,0.9",
        "--vary",
        "twin_control.lambda=0.25,1",
        "--set",
        "agent_control.d_bar=0.005",
        "--out",
        "s",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (head, rows) = table(&read(&w.path("s/sweep.csv")));
    let mut want: Vec<String> = ["twin_control.gamma", "twin_control.lambda"].map(String::from).to_vec();
    want.extend(SCHEMA_2.map(String::from));
    for id in 1..=4 {
        want.extend([format!("tl_bound_{id}"), format!("cpl_bound_{id}")]);
    }
    assert_eq!(head, want, "the columns of schema 2");
    let c = |name: &str| column(&head, name);
    for r in &rows {
        for (name, cell) in head.iter().zip(r) {
            let truth = name.ends_with("_holds") || name == "conditions_hold";
            let numeric = !truth && (!name.starts_with("breakdown_") || name == "breakdown_step");
            if truth {
                assert!(["true", "false", ""].contains(&cell.as_str()), "{name} = {cell}");
            } else if numeric && !cell.is_empty() {
                assert!(cell.parse::<f64>().is_ok(), "{name} = {cell} is no number");
            }
        }
        let broke = !r[c("breakdown_step")].is_empty();
        if broke {
            for name in ["tl_bound", "cpl_bound", "tl_worst_follower", "tl_bound_1", "cpl_bound_4"] {
                assert_eq!(r[c(name)], "", "a run that broke down has {name} = {}", r[c(name)]);
            }
            assert!(["tl", "cpl", "leader", "attack"].contains(&r[c("breakdown_layer")].as_str()));
            assert!(["non-finite", "divergence", "denominator"].contains(&r[c("breakdown_cause")].as_str()));
        } else {
            let worst: usize = r[c("cpl_worst_follower")].parse().unwrap();
            let bound = r[c("cpl_bound")].as_str();
            assert_eq!(r[c(&format!("cpl_bound_{worst}"))], bound, "the worst follower's bound is the layer's");
            let most = (1..=4).map(|id| r[c(&format!("cpl_bound_{id}"))].parse::<f64>().unwrap()).fold(0.0, f64::max);
            assert_eq!(most.to_string(), bound);
        }
        // The paper's ramps have |Δχ| = 0.01 and 0.02 > d̄ = 0.005: Assumption 6 warns.
        assert!(r[c("assumption_violations")].parse::<u64>().unwrap() > 0, "no warning counted");
        assert_eq!(r[c("r6_holds")], "false", "η_c = 1");
    }
    assert!(rows.iter().any(|r| !r[c("breakdown_step")].is_empty()), "γ_t = 0.9, λ_t = 0.25 breaks down");
    let md = read(&w.path("s/sweep.md"));
    assert!(md.contains("A6: ") && md.contains("follow schema 2"), "{md}");
}

/// Guards bad sweeps: a grid leaving a field's valid range is refused
/// whole before anything runs, naming each bad point; a bad spec names
/// itself; nothing is written.
#[test]
fn bad_sweeps_are_refused() {
    let w = Work::new();
    let o = w.run(&["sweep", "paper", "--vary", "twin_control.eta=0:2:0.5", "--out", "s"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("2 of 5 runs of the sweep are invalid"), "{err}");
    assert!(err.contains("twin_control.eta = 0.0:") && err.contains("twin_control.eta = 2.0:"), "{err}");
    assert!(!w.path("s").exists());
    for (spec, says) in [
        ("gamma", "not PATH=VALUES"),
        ("x=1:0:0.5", "END is below START"),
        ("twin_control.gama=1,2", "did you mean `gamma`?"),
    ] {
        let o = w.run(&["sweep", "paper", "--vary", spec]);
        assert_eq!(o.status.code(), Some(2), "{spec}");
        assert!(stderr(&o).contains(says), "{spec}: {}", stderr(&o));
    }
    let o = w.run(&["sweep", "paper", "--vary", "steps=10", "--seeds", "5..1"]);
    assert_eq!(o.status.code(), Some(2));
    for (args, says) in [
        (&["sweep", "paper-random-dos", "--vary", "seed=1,2"][..], "varied by --seeds"),
        (&["sweep", "paper", "--vary", "mu=1,2", "--vary", "mu=3"][..], "varied twice"),
        (&["sweep", "paper", "--vary", "a=0:1:0.001", "--vary", "b=0:1:0.001"][..], "1001 × 1001 points is more than"),
    ] {
        let o = w.run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    }
    assert!(!w.path("sweeps").exists(), "a refused sweep made a folder");
}

/// Guards Ctrl-C: a long sweep interrupted keeps the runs done, says so in
/// `sweep.md`, and exits 4.
#[test]
fn an_interrupted_sweep_keeps_its_rows() {
    let w = Work::new();
    let mut child = w
        .command(&["sweep", "paper", "--vary", "agent_control.gamma=0.1:0.9:0.0005", "--steps", "4000", "--out", "s"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Once its workers run (the main thread and two more).
    let threads = |pid: u32| {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .ok()
            .and_then(|s| {
                s.lines().find_map(|l| l.strip_prefix("Threads:").map(|n| n.trim().parse::<u32>().unwrap_or(0)))
            })
            .unwrap_or(0)
    };
    assert!(eventually(Duration::from_secs(30), || threads(child.id()) >= 3), "the sweep's workers did not start");
    assert!(std::process::Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(4));
    let (_, rows) = table(&read(&w.path("s/sweep.csv")));
    assert!(rows.len() < 1601, "{} rows: the sweep was not interrupted", rows.len());
    assert!(read(&w.path("s/sweep.md")).contains("**Interrupted**"));
}

/// Asserts that `table`'s row `label` has the CPL bound of the run folder
/// `out` (a `sim` of the same variant) in it.
fn row_has_its_sims_bound(w: &Work, table: &str, label: &str, out: &str) {
    let m = &json(&w.path(&format!("{out}/summary.json")))["metrics"];
    let cpl = format!("{:.4}", m["cpl"]["max_abs_after"].as_f64().unwrap());
    let line = table.lines().find(|l| l.starts_with(&format!("| {label} |"))).expect(label);
    assert!(line.contains(&format!("| {cpl} |")), "{label}: {line} lacks {cpl}");
}

/// Guards `compare --ablation` (issue: the README's ablation table by one
/// command): the four variants simulated, one table whose numbers are each
/// variant's own `sim` summary, one figure per layer; and `sim --no-figures`
/// (which the ablations use) writes the record without figures.
#[test]
fn the_ablation_table_in_one_command() {
    let w = Work::new();
    let o = w.run(&["compare", "--ablation", "paper", "--out", "c"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = read(&w.path("c/compare.md"));
    assert!(stdout(&o).contains(&table), "the table is printed");
    for (label, set) in [
        ("double layer", None),
        ("compensator off", Some("agent_control.compensator=false")),
        ("twin layer off", Some("twin_layer=false")),
    ] {
        let mut args = vec!["-q", "sim", "paper", "--no-figures", "--out", label];
        if let Some(s) = set {
            args.extend(["--set", s]);
        }
        assert!(w.run(&args).status.success());
        assert!(!w.path(&format!("{label}/fig-cpl.svg")).exists(), "--no-figures drew figures");
        row_has_its_sims_bound(&w, &table, label, label);
    }
    assert!(table.contains("| both off |"));
    for f in ["compare.csv", "compare-tl.svg", "compare-tl.png", "compare-cpl.svg", "compare-cpl.png"] {
        assert!(w.path(&format!("c/{f}")).exists(), "{f}");
    }
    assert_eq!(read(&w.path("c/compare.csv")).lines().count(), 5);
}

/// Guards `compare --controllers` (DESIGN.md §11): the paper's law and the
/// four baselines simulated, each row's CPL bound that of its own `sim` with
/// the same law (the defaults written out by hand, not taken from compare),
/// the effort column, and one figure per layer.
#[test]
fn the_controllers_table_in_one_command() {
    let w = Work::new();
    let o = w.run(&["compare", "--controllers", "paper", "--out", "c"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = read(&w.path("c/compare.md"));
    assert!(table.contains("| TL Σũ² | CPL Σu² | TL sent |"), "{table}");
    let pid_tl = ["twin_control.law=pid", "twin_control.pid={ kp = 0.1, ki = 0.2 }"];
    let cases: [(&str, Vec<&str>); 4] = [
        ("dmfac (paper)", vec![]),
        ("single-layer dmfac", vec!["twin_layer=false"]),
        (
            "pid both layers",
            [&pid_tl[..], &["agent_control.law=pid", "agent_control.pid={ kp = 0.3, ki = 0.3 }"]].concat(),
        ),
        ("wmsr twin layer", vec!["twin_control.law=wmsr", "twin_control.wmsr={ trim = 1 }"]),
    ];
    for (i, (label, set)) in cases.iter().enumerate() {
        let out = format!("s{i}");
        let mut args = vec!["-q", "sim", "paper", "--no-figures", "--out", &out];
        for s in set {
            args.extend(["--set", s]);
        }
        assert!(w.run(&args).status.success(), "{label}");
        row_has_its_sims_bound(&w, &table, label, &out);
    }
    assert!(table.contains("| pid twin layer |"));
    assert!(table.lines().any(|l| l.starts_with("| dmfac event-triggered |")), "{table}");
    assert_eq!(read(&w.path("c/compare.csv")).lines().count(), 7);
    for f in ["compare-tl.svg", "compare-cpl.svg", "runs/3-pid-twin-layer/trajectory.csv"] {
        assert!(w.path(&format!("c/{f}")).exists(), "{f}");
    }
}

/// Guards `compare` of run folders: labels, chosen followers, and refusals
/// (a label count that does not match, a folder that is not a run, a
/// follower without rows).
#[test]
fn run_folders_side_by_side() {
    let w = Work::new();
    for (out, set) in [("a", "twin_control.gamma=0.6"), ("b", "twin_control.gamma=0.8")] {
        assert!(w.run(&["-q", "sim", "paper", "--no-figures", "--set", set, "--out", out]).status.success());
    }
    let o = w.run(&["compare", "a", "b", "--labels", "γ 0.6,γ 0.8", "--followers", "2", "--out", "c"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let svg = read(&w.path("c/compare-tl.svg"));
    assert!(svg.contains("γ 0.6: follower 2") && svg.contains("γ 0.8: follower 2"), "the legend");
    let refused = |args: &[&str], says: &str| {
        let o = w.run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    };
    refused(&["compare", "a", "b", "--labels", "one", "--out", "d"], "1 labels for 2 runs");
    refused(&["compare", "a", "c", "--out", "e"], "is not a run folder");
    refused(&["compare", "a", "--followers", "9", "--out", "f"], "follower 9 has no rows");
    refused(&["compare", "--ablation", "paper", "--labels", "a,b", "--out", "g"], "2 labels for the 4 ablations");
    refused(&["compare", "--ablation", "papr", "--out", "h"], "did you mean `paper`?");
    refused(&["compare", "--controllers", "paper", "--labels", "a", "--out", "i"], "1 labels for the 6 controllers");
    assert!(["d", "e", "f", "g", "h", "i"].iter().all(|d| !w.path(d).exists()), "a refused comparison left a folder");
}
