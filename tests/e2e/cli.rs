//! End-to-end tests of the `twinlayer` binary: the real executable, run in a
//! fresh temporary folder per test, as a user would run it.

use std::path::{Path, PathBuf};

use crate::common::{Work, json, read, serial, stderr, stdout};

/// Guards the main job: `twinlayer` with no arguments simulates the paper's
/// example into `runs/paper-…` with all four files, prints the table, and
/// gives the same trajectory as an explicit `sim paper`.
#[test]
fn default_run_is_the_paper_example() {
    let _g = serial();
    let w = Work::new();
    let o = w.run(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("paper — 4 followers, 1000 of 1000 steps"), "{out}");
    assert!(out.contains("TL ") && out.contains("CPL "), "{out}");
    let runs: Vec<PathBuf> = std::fs::read_dir(w.path("runs")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(runs.len(), 1);
    let name = runs[0].file_name().unwrap().to_string_lossy().into_owned();
    assert!(name.starts_with("paper-") && name.len() == "paper-20261213T082023Z-abcd".len(), "{name}");
    for f in ["scenario.toml", "trajectory.csv", "events.jsonl", "summary.json"] {
        assert!(runs[0].join(f).is_file(), "{f}");
    }
    let csv = read(&runs[0].join("trajectory.csv"));
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("k,id,y0,dos,yt,ut,Phit,y,u,ubar,phi,dchi_hat,chi,et,e"));
    assert_eq!(lines.count(), 1001 * 4);

    let o = w.run(&["sim", "paper", "--out", "again"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read(&w.path("again/trajectory.csv")), csv, "same scenario, same seed, same bytes");
}

/// Guards summary.json: metrics near DESIGN.md's, provenance (the command
/// line and its overrides, start time, host, CPU, crates), theorem conditions;
/// and `verify`: the folder re-runs to the byte, a changed byte is found.
#[test]
fn summary_json_has_metrics_and_provenance() {
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--set", "seed=1", "--out", "r"]).status.success());
    let s = json(&w.path("r/summary.json"));
    assert_eq!(s["complete"], true);
    assert_eq!(s["last_step"], 1000);
    let tl = s["metrics"]["tl"]["max_abs_after"].as_f64().unwrap();
    let cpl = s["metrics"]["cpl"]["max_abs_after"].as_f64().unwrap();
    assert!((tl - 0.49).abs() < 0.01 && (cpl - 0.59).abs() < 0.01, "{tl} {cpl}");
    assert_eq!(s["provenance"]["csv_schema_version"], 1);
    assert_eq!(s["provenance"]["scenario_sha256"].as_str().unwrap().len(), 64);
    assert!(s["provenance"]["git_revision"].is_string());
    let p = &s["provenance"];
    assert_eq!(p["command"], serde_json::json!(["-q", "sim", "--set", "seed=1", "--out", "r"]));
    assert_eq!(p["overrides"], serde_json::json!(["--set seed=1"]));
    assert!(p["started_utc"].as_str().unwrap().ends_with('Z') && !p["host"].as_str().unwrap().is_empty());
    assert!(p["cpu"].is_string() && p["git_dirty"].is_boolean());
    assert!(p["crates"]["iceoryx2"].is_string() && p["crates"]["zenoh"].is_string(), "{p}");
    assert!(s["theorem_conditions"]["conditions"].as_array().unwrap().len() >= 4);
    assert_eq!(s["metrics"]["followers"].as_array().unwrap().len(), 4);
    let o = w.run(&["verify", "r"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("every byte of trajectory.csv agrees: 4005 lines"), "{}", stdout(&o));
    let traj = read(&w.path("r/trajectory.csv"));
    let nudged = traj.replacen("0.2,", "0.3,", 1);
    assert_ne!(nudged, traj);
    w.write("r/trajectory.csv", &nudged);
    let o = w.run(&["verify", "r"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("differs from a re-run of its scenario, first at line"), "{}", stderr(&o));
}

/// Guards the run folder rules: a non-empty --out is refused (exit 2) unless --force.
#[test]
fn out_folder_must_be_empty_unless_forced() {
    let w = Work::new();
    w.write("keep.txt", "mine");
    let o = w.run(&["sim", "--out", "."]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("exists and is not empty"), "{}", stderr(&o));
    assert!(!w.path("trajectory.csv").exists());
    let o = w.run(&["-q", "sim", "--out", ".", "--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(w.path("trajectory.csv").exists() && w.path("keep.txt").exists());
}

/// Guards what a user sees for an invalid scenario file: exit 2, every problem
/// with file:line:col and field, nothing written.
#[test]
fn invalid_scenario_is_reported_with_location() {
    let w = Work::new();
    let paper = stdout(&w.run(&["scenarios", "show", "paper"]));
    let bad = paper.replace("gamma = 0.6", "gamma = 0.6\nstep = 2").replace("pinned = [1, 3]", "pinned = [1, 9]");
    w.write("bad.toml", &bad);
    let o = w.run(&["sim", "bad.toml", "--out", "r"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("bad.toml:"), "{err}");
    assert!(err.contains("unknown field `step`"), "{err}");
    assert!(!w.path("r").exists(), "nothing is created for an invalid scenario");
    let fixed = bad.replace("step = 2\n", "");
    w.write("bad.toml", &fixed);
    let o = w.run(&["check", "bad.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("topology.pinned[1]: follower 9 is not defined (followers: 1, 2, 3, 4)"),
        "{}",
        stderr(&o)
    );
}

/// Guards models that validation once passed and that then panicked or
/// overflowed the stack: a plant whose derivative is too deep, a twin
/// nested 10 000 signs deep, a flat sum of 7 000 terms. Each is refused
/// with the file, line and field (exit 2), before anything runs.
#[test]
fn models_too_deep_are_refused_with_location() {
    let w = Work::new();
    let paper = stdout(&w.run(&["scenarios", "show", "paper"]));
    let plant = "plant = \"abs(y)*u/(1+abs(y)^2) + 0.2*u\"";
    assert!(paper.contains(plant));
    let nested = (0..30).fold("y".to_owned(), |acc, i| format!("max(u, min(y + {i}, {acc}))"));
    for (model, says) in [
        (nested, "derivative"),
        ("-".repeat(10_000) + "u", "nested more than"),
        (vec!["u"; 7_000].join("+"), "more than"),
    ] {
        w.write("deep.toml", &paper.replacen(plant, &format!("plant = \"{model}\""), 1));
        let o = w.run(&["sim", "deep.toml", "--out", "r"]);
        assert_eq!(o.status.code(), Some(2), "{says}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains("deep.toml:") && err.contains(".plant") && err.contains(says), "{err}");
        assert!(!w.path("r").exists(), "nothing is created for an invalid scenario");
    }
}

/// Guards a full filesystem (as root: a 300 KB tmpfs in a mount namespace of
/// the test's own): the run stops at once with the reason (exit 4), the
/// folder stays marked INCOMPLETE, and the lines written before are the
/// sim's (the record was once computed whole, then written and cut off).
#[test]
fn a_full_disk_stops_the_run_and_keeps_what_was_written() {
    if !rustix::process::geteuid().is_root() {
        eprintln!("skipped: mounting a small filesystem needs root");
        return;
    }
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "paper", "--out", "sim"]).status.success());
    std::fs::create_dir_all(w.path("small")).unwrap();
    let small = w.path("small");
    let script = format!(
        "mount -t tmpfs -o size=300k tmpfs {0} && {1} -q sim paper --out {0}/r; code=$?; cp -r {0}/r {2}/kept; exit $code",
        small.display(),
        crate::common::BIN,
        w.path("").display()
    );
    let o = std::process::Command::new("unshare").args(["--mount", "sh", "-c", &script]).output().unwrap();
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("No space left on device"), "{}", stderr(&o));
    assert!(w.path("kept/INCOMPLETE").exists());
    let whole = read(&w.path("kept/trajectory.csv"));
    assert!(whole.ends_with('\n'), "a torn last row is left");
    assert!(whole.len() > 100_000, "little was written: {} bytes", whole.len());
    assert!(read(&w.path("sim/trajectory.csv")).starts_with(&whole), "the lines written are not the sim's");
}

/// Guards a scenario file that is not UTF-8: exit 2 with the file, line and
/// column (it was exit 1 without a place).
#[test]
fn a_file_that_is_not_utf8_is_named_with_its_line() {
    let w = Work::new();
    std::fs::write(w.path("bad.toml"), b"name = \"x\"\nsteps = 5\n  \xff\xfe\n").unwrap();
    let o = w.run(&["sim", "bad.toml", "--out", "r"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("bad.toml:3:3: not UTF-8"), "{}", stderr(&o));
}

/// Guards `check`'s words and `--strict`: values read as values (not
/// "< 1 = 0.9419"), no raw LaTeX label, and with `--strict` a condition that
/// does not hold (the paper's η_c = 1) is exit 1 naming it; without, exit 0.
#[test]
fn check_reads_well_and_strict_fails_on_a_condition() {
    let w = Work::new();
    let o = w.run(&["check", "paper"]);
    assert_eq!(o.status.code(), Some(0));
    let out = stdout(&o);
    assert!(out.contains("< 1 (value 0.9419)") && !out.contains("< 1 = "), "{out}");
    assert!(!out.contains("control_compensattion") && !out.contains("control_u1"), "{out}");
    let o = w.run(&["check", "paper", "--strict"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("theorem conditions not met (--strict): Theorem 2, proof (R6)"), "{}", stderr(&o));
    let o = w.run(&["check", "paper", "--strict", "--set", "agent_control.eta=0.9"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// Guards unknown scenario names and unreadable files.
#[test]
fn unknown_scenario() {
    let w = Work::new();
    let o = w.run(&["sim", "nope"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o)
            .contains("no scenario `nope`: it is not a file, and the embedded scenarios are paper, paper-as-printed")
    );
    let o = w.run(&["sim", "missing.toml"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("cannot read scenario file missing.toml"), "{}", stderr(&o));
}

/// Guards "did you mean" for a scenario's name and fields, in a file and
/// in `--set`, and its silence when nothing is close.
#[test]
fn slips_get_a_suggestion() {
    let w = Work::new();
    let said = |args: &[&str]| {
        let o = w.run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        stderr(&o)
    };
    assert!(said(&["check", "paper-random-doss"]).contains("did you mean `paper-random-dos`?"));
    assert!(said(&["check", "paper", "--set", "stesp=3"]).contains("unknown field `stesp`"));
    assert!(said(&["check", "paper", "--set", "stesp=3"]).contains("did you mean `steps`?"));
    assert!(said(&["check", "paper", "--set", "twin_control.gama=3"]).contains("did you mean `gamma`?"));
    std::fs::write(w.path("slip.toml"), "name = \"x\"\nsteps = 10\n[leadr]\n").unwrap();
    let err = said(&["check", "slip.toml"]);
    assert!(err.contains("slip.toml:3:2: unknown field `leadr`") && err.contains("did you mean `leader`?"), "{err}");
    assert!(!said(&["check", "nothing-like-it"]).contains("did you mean"));
}

/// Guards the role subcommands' flags: each role's help lists only its own,
/// and a flag of another role is refused with its name (exit 2).
#[test]
fn each_role_takes_its_own_flags() {
    let w = Work::new();
    let help = |role: &str| stdout(&w.run(&[role, "--help"]));
    let (leader, twin, agent) = (help("leader"), help("twin"), help("agent"));
    for flag in ["--id", "--join", "--model", "--plant", "--hears", "--y0"] {
        assert!(!leader.contains(flag) && !help("attacker").contains(flag), "the leader's help lists {flag}");
    }
    assert!(twin.contains("--model") && !twin.contains("--plant") && twin.contains("--hears"), "{twin}");
    assert!(agent.contains("--plant") && !agent.contains("--model") && agent.contains("--id"), "{agent}");
    let refused = |args: &[&str]| {
        let o = w.run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        stderr(&o)
    };
    let err = refused(&["twin", "--run", "r", "--join", "--id", "5", "--plant", "u"]);
    assert!(err.contains("`twinlayer twin` takes no --plant (an agent's)"), "{err}");
    let err = refused(&["agent", "--run", "r", "--join", "--id", "5", "--model", "u"]);
    assert!(err.contains("`twinlayer agent` takes no --model (a twin's)"), "{err}");
    let err = refused(&["leader", "--run", "r", "--scenario", "s.toml", "--id", "3"]);
    assert!(err.contains("`twinlayer leader` takes no flags of twins and agents"), "{err}");
}

/// Guards a breakdown before the first step (a diverging initial value): exit
/// 3 with the report, for sim and run alike, and no panic on an empty record.
#[test]
fn breakdown_at_k0_exits_3() {
    let w = Work::new();
    let paper = stdout(&w.run(&["scenarios", "show", "paper"]));
    w.write("b0.toml", &paper.replacen("twin_y0 = 0.1", "twin_y0 = 1e9", 1));
    for cmd in ["sim", "run"] {
        let out = format!("r-{cmd}");
        let o = w.run(&[cmd, "b0.toml", "--out", &out]);
        assert_eq!(o.status.code(), Some(3), "{cmd}: {}", stderr(&o));
        assert!(stderr(&o).contains("breakdown at step 0, follower 1, TL"), "{cmd}: {}", stderr(&o));
        assert!(stdout(&o).contains("no step was recorded"), "{cmd}: {}", stdout(&o));
        assert_eq!(json(&w.path(&format!("{out}/summary.json")))["complete"], false);
        assert_eq!(read(&w.path(&format!("{out}/trajectory.csv"))).lines().count(), 1);
    }
}

/// Guards a breakdown end to end: exit 3, the report on stderr, the steps before
/// it written, summary.json marked incomplete with the report; its event line
/// has one `step` (a duplicate key once made `plot` and `replay` refuse every
/// folder whose run broke down), and both read the folder: `replay` breaks
/// down at the same step with the same rows.
#[test]
fn breakdown_exits_3_and_keeps_the_record() {
    let w = Work::new();
    let paper = stdout(&w.run(&["scenarios", "show", "paper"]));
    let broken = paper.replace("plant = \"abs(y)*u/(1+abs(y)^2) + 0.2*u\"", "plant = \"3*y*y + u + 0.1\"");
    w.write("broken.toml", &broken);
    let o = w.run(&["sim", "broken.toml", "--out", "r"]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("breakdown at step") && err.contains("follower 1, CPL"), "{err}");
    let s = json(&w.path("r/summary.json"));
    assert_eq!(s["complete"], false);
    let last = s["last_step"].as_u64().unwrap();
    assert_eq!(s["breakdown"]["step"].as_u64().unwrap(), last + 1);
    let csv = read(&w.path("r/trajectory.csv"));
    assert_eq!(csv.lines().count() as u64, 1 + (last + 1) * 4);
    assert!(!csv.contains("NaN") && !csv.contains("inf"));
    let events = read(&w.path("r/events.jsonl"));
    let line = events.lines().find(|l| l.contains("\"event\":\"breakdown\"")).expect("the breakdown's event");
    assert_eq!(line.matches("\"step\"").count(), 1, "{line}");
    assert!(w.run(&["-q", "plot", "r", "--out", "drawn"]).status.success(), "plot refused the folder");
    let o = w.run(&["-q", "replay", "r", "--out", "again"]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(read(&w.path("again/trajectory.csv")) == csv, "the replay's rows differ");
}

/// Guards that the literal reading of the paper is not silent: warnings name
/// Assumption 4, go to events.jsonl, and the table counts them.
#[test]
fn paper_as_printed_warns() {
    let w = Work::new();
    let o = w.run(&["sim", "paper-as-printed", "--out", "r"]);
    assert!(o.status.success());
    assert!(stderr(&o).contains("(Assumption 4)"), "{}", stderr(&o));
    assert!(stdout(&o).contains("assumption violations"), "{}", stdout(&o));
    assert!(read(&w.path("r/events.jsonl")).contains("\"assumption\":4"));
}

/// Guards `check`: the conditions with their values, and valid JSON.
#[test]
fn check_prints_the_conditions() {
    let w = Work::new();
    let o = w.run(&["check", "paper"]);
    assert!(o.status.success());
    let out = stdout(&o);
    assert!(out.contains("[ok  ] Theorem 1 (a)") && out.contains("(value 0.9419)"), "{out}");
    assert!(out.contains("[WARN] Theorem 2, proof (R6): 0 < η_c < 1"), "{out}");
    let o = w.run(&["check", "paper-as-printed", "--json"]);
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(!report["direction_problems"].as_array().unwrap().is_empty());
}

/// Guards `--steps`, `--seed` and `--set` on the command line, `--set` on a
/// list element chosen by a field, and a bad one naming itself.
#[test]
fn overrides() {
    let w = Work::new();
    let o = w.run(&[
        "-q",
        "sim",
        "paper-random-dos",
        "--steps",
        "30",
        "--seed",
        "7",
        "--set",
        "twin_control.gamma=0.5",
        "--out",
        "r",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read(&w.path("r/trajectory.csv")).lines().count(), 1 + 31 * 4);
    let resolved = read(&w.path("r/scenario.toml"));
    assert!(
        resolved.contains("steps = 30") && resolved.contains("seed = 7") && resolved.contains("gamma = 0.5"),
        "{resolved}"
    );
    let o = w.run(&["sim", "--steps", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = w.run(&["sim", "--set", "=3"]);
    assert_eq!(o.status.code(), Some(2));
    // List elements, by a field's value: the selector's `=` is the path's.
    let o = w.run(&["-q", "sim", "paper", "--steps", "3", "--set", "follower[id=3].y0=0.5", "--out", "e"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let row = read(&w.path("e/trajectory.csv")).lines().find(|l| l.starts_with("0,3,")).unwrap().to_owned();
    assert!(row.split(',').any(|c| c == "0.5"), "{row}");
    let o = w.run(&["check", "paper", "--set", "follower[id=9].y0=1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("follower[id=9].y0: no entry of `follower` has id = 9 (they have 1, 2, 3, 4)"));
}

/// Guards `scenarios`: the list and `show`, which prints the embedded file.
#[test]
fn scenarios_list_and_show() {
    let w = Work::new();
    let list = stdout(&w.run(&["scenarios"]));
    for name in ["paper ", "paper-as-printed", "paper-random-dos", "ring64"] {
        assert!(list.contains(name), "{list}");
    }
    let shown = stdout(&w.run(&["scenarios", "show", "paper"]));
    assert_eq!(shown, read(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper.toml"))));
    assert_eq!(w.run(&["scenarios", "show", "nope"]).status.code(), Some(2));
}

/// Guards the figures of a run folder: `sim` writes every figure (SVG,
/// PNG and PDF, not empty; the PDF's text drawn as outlines), `plot` draws the same SVGs again from the saved record
/// alone, draws a window of steps and followers, and refuses bad requests.
#[test]
fn figures_and_plot_round_trip() {
    let w = Work::new();
    assert!(w.run(&["sim", "paper", "--out", "s", "-q"]).status.success());
    let stems = ["fig-tl", "fig-tl-error", "fig-cpl", "fig-cpl-error", "fig-estimates"];
    for stem in stems {
        for ext in ["svg", "png", "pdf"] {
            let p = w.path(&format!("s/{stem}.{ext}"));
            assert!(std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0) > 2000, "{} missing or empty", p.display());
        }
    }
    // A PDF is a PDF, one page, and its text is drawn as outlines: no font,
    // no text operator, and at least a curve per letter of the SVG's text
    // (the plot's own lines are straight: a PDF that dropped the text has none).
    let pdf = std::fs::read(w.path("s/fig-tl.pdf")).unwrap();
    let text = String::from_utf8_lossy(&pdf);
    assert!(pdf.starts_with(b"%PDF-") && text.trim_end().ends_with("%%EOF"), "not a PDF");
    assert_eq!(text.matches("/Type /Page\n").count() + text.matches("/Type /Page ").count(), 1, "one page");
    assert!(!text.contains("/Font"), "the PDF needs a font");
    let ops = pdf_operators(&pdf);
    assert_eq!(ops.get("Tj").copied().unwrap_or(0) + ops.get("TJ").copied().unwrap_or(0), 0, "text left as text");
    let svg = read(&w.path("s/fig-tl.svg"));
    let letters: usize = svg
        .split("<text")
        .skip(1)
        .filter_map(|t| t.split_once('>').and_then(|(_, rest)| rest.split_once("</text>")))
        .map(|(inner, _)| inner.chars().filter(|c| !c.is_whitespace()).count())
        .sum();
    assert!(letters > 100, "the SVG has {letters} letters");
    let curves = ops.get("c").copied().unwrap_or(0);
    assert!(curves >= letters, "{curves} curves for {letters} letters: the text is not drawn");
    let md = read(&w.path("s/summary.md"));
    for text in
        ["## Tracking-error bounds", "| TL | 0.8296 | 0.4925 | 2 @ 909 |", "![", "fig-cpl-error.png", "Theorem 1 (a)"]
    {
        assert!(md.contains(text), "summary.md lacks {text:?}");
    }
    let detail = &json(&w.path("s/summary.json"))["followers_detail"][1];
    assert_eq!(detail["id"], 2);
    assert!(detail["attack_estimation_rms"].as_f64().is_some_and(|v| v > 0.0 && v < 0.05), "{detail}");
    let o = w.run(&["plot", "s", "--out", "again"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for stem in stems {
        assert_eq!(read(&w.path(&format!("again/{stem}.svg"))), read(&w.path(&format!("s/{stem}.svg"))), "{stem}");
    }
    let o = w.run(&["plot", "s", "--from", "150", "--to", "260", "--followers", "2,4", "--out", "window"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let svg = read(&w.path("window/fig-cpl.svg"));
    assert!(svg.contains("follower 2") && !svg.contains("follower 1"), "only the followers asked for");
    for (args, says) in [
        (&["plot", "s", "--from", "300", "--to", "200"][..], "--from 300 is after --to 200"),
        (&["plot", "s", "--followers", "9"][..], "follower 9 has no rows"),
        (&["plot", "nowhere"][..], "is not a run folder"),
        (&["plot", "s", "--from", "5000"][..], "no step of the run is in the window"),
    ] {
        let o = w.run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    }
}

/// How often each operator occurs in a PDF's content streams (those
/// compressed with Flate, inflated): its words that are no number.
fn pdf_operators(pdf: &[u8]) -> std::collections::BTreeMap<String, usize> {
    let mut ops = std::collections::BTreeMap::new();
    let mut rest = pdf;
    while let Some(at) = rest.windows(6).position(|w| w == b"stream") {
        let body = &rest[at + 6..];
        let body = body.strip_prefix(b"\r\n").or_else(|| body.strip_prefix(b"\n")).unwrap_or(body);
        let Some(end) = body.windows(9).position(|w| w == b"endstream") else { break };
        if let Ok(inflated) = miniz_oxide::inflate::decompress_to_vec_zlib(&body[..end]) {
            for word in String::from_utf8_lossy(&inflated).split_ascii_whitespace() {
                if word.parse::<f64>().is_err() {
                    *ops.entry(word.to_owned()).or_insert(0) += 1;
                }
            }
        }
        rest = &body[end + 9..];
    }
    ops
}

/// Guards drawing at the edges: values near f64::MAX (below a raised
/// divergence bound) once made the axis range infinite and the drawing spin
/// forever; a one-step window draws points. Both finish with their files.
#[test]
fn figures_at_the_edges() {
    let w = Work::new();
    let paper = stdout(&w.run(&["scenarios", "show", "paper"]));
    let huge =
        paper.replacen("plant = \"abs(y)*u/(1+abs(y)^2) + 0.2*u\"", "plant = \"1.5e308*sin(pi*k/2) + 0*u + 0*y\"", 1);
    w.write("huge.toml", &huge);
    let o = w.run(&["sim", "huge.toml", "--set", "breakdown.divergence_bound=1.7e308", "--out", "h", "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(w.path("h/fig-cpl.svg").exists() && w.path("h/summary.md").exists());
    assert!(w.run(&["sim", "paper", "--steps", "30", "--out", "s", "-q"]).status.success());
    let o = w.run(&["plot", "s", "--from", "12", "--to", "12", "--out", "one"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("one/fig-cpl.svg")).contains("<circle"), "a one-step window draws its points");
}

/// Guards findings 7 and 11 of issue 20 at the command line, each refused
/// at once with exit 2 and the limit: a file named `paper` in the working
/// folder does not stand in for the embedded scenario (not even for `check`
/// with no argument), `./paper` reads it; `/dev/zero` as a scenario is
/// refused at 16 MiB (it once filled the memory); a `--set` or `--vary`
/// path of 12 000 steps is refused by its count (once 3.5 GB, then a stack
/// overflow, exit 134); a hosts file likewise has a size limit.
#[test]
fn oversized_and_ambiguous_inputs_are_refused() {
    let w = Work::new();
    w.write("paper", "this is not TOML\n");
    let o = w.run(&["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("paper: valid"), "{}", stdout(&o));
    let o = w.run(&["check", "paper"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("give ./paper"), "{}", stderr(&o));
    let o = w.run(&["check", "./paper"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("./paper:1:"), "{}", stderr(&o));

    let o = w.run(&["check", "/dev/zero"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("larger than the 16 MiB a scenario file may have"), "{}", stderr(&o));

    let long = format!("x{}=1", ".a".repeat(12_000));
    for args in [&["check", "--set", &long][..], &["sweep", "paper", "--vary", &format!("{long},2")]] {
        let o = w.run(args);
        assert_eq!(o.status.code(), Some(2), "{}", args[0]);
        let why = stderr(&o);
        assert!(
            why.contains("12001 steps") && why.contains("at most 16"),
            "{}: {}",
            args[0],
            &why[..why.len().min(600)]
        );
    }

    let o = w.run(&["run", "paper", "--hosts", "/dev/zero", "--out", "r"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("larger than the 1 MiB a hosts file may have"), "{}", stderr(&o));
}
