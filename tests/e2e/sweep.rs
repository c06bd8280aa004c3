//! `twinlayer sweep`: grids over fields and seeds, their files and figures.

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
    assert_eq!(row[column(&head, "theorem_1_a_holds")], "true");
    // Some points break down (γ_t large, λ_t small), said in the row.
    assert!(rows.iter().any(|r| !r[column(&head, "breakdown_step")].is_empty()));
    let heat = read(&w.path("s/sweep-heat-tl.svg"));
    assert!(heat.contains("where Theorem 1") && heat.contains("claimed 0.32"), "the heat map's notes");
    for f in ["sweep-heat-tl.png", "sweep-heat-cpl.svg", "sweep-heat-cpl.png", "sweep.md", "scenario.toml"] {
        assert!(std::fs::metadata(w.path(&format!("s/{f}"))).is_ok_and(|m| m.len() > 0), "{f}");
    }
    let md = read(&w.path("s/sweep.md"));
    assert!(md.contains("| 0.6 | 1 | 0.4925 | 0.5857 | 0/1 |"), "{md}");
    let mut one = vec!["sweep", "paper", "--jobs", "1", "--no-figures", "--out", "one"];
    one.extend(grid);
    assert!(w.run(&one).status.success());
    assert!(read(&w.path("one/sweep.csv")) == csv, "one job and two give other rows");
    assert!(!w.path("one/sweep-heat-tl.svg").exists(), "--no-figures drew figures");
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
