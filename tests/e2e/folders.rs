//! The folders commands write into (issue 20, findings 4, 10 and 11): safe
//! against other local users and against links, whole files on a full disk,
//! `--force` that leaves nothing of the run before, a refused run that
//! leaves nothing at all.

use std::os::unix::fs::PermissionsExt as _;
use std::path::Path;

use crate::common::{OtherUser, Work, json, read, serial, stderr};

/// The names in folder `p`, sorted.
fn names(p: &Path) -> Vec<String> {
    let mut n: Vec<String> =
        std::fs::read_dir(p).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    n.sort();
    n
}

/// The commands that write into `--out`, each asked to write into `out`
/// (`s` is a finished run folder of the test's).
fn writers(out: &str) -> Vec<Vec<&str>> {
    vec![
        vec!["-q", "sim", "paper", "--steps", "20", "--out", out],
        vec!["-q", "sim", "paper", "--steps", "20", "--out", out, "--force"],
        vec!["-q", "run", "paper", "--steps", "20", "--out", out, "--force"],
        vec!["-q", "replay", "s", "--out", out, "--force"],
        vec!["-q", "plot", "s", "--out", out],
        vec!["-q", "sweep", "paper", "--steps", "20", "--vary", "twin_control.eta=0.5:1:0.5", "--out", out, "--force"],
        vec!["-q", "compare", "s", "s", "--out", out, "--force"],
    ]
}

/// Guards `--out` against links and folders others can write (finding 4,
/// without a second user): a folder of this user's that every user may
/// write in (mode 777), and a link to a folder, are refused by every
/// command that writes there — exit 2 with the reason and what to do —
/// and nothing is written in them or through them.
#[test]
fn a_folder_others_can_write_or_a_link_is_refused() {
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "paper", "--steps", "20", "--out", "s"]).status.success());
    std::fs::create_dir(w.path("open")).unwrap();
    std::fs::set_permissions(w.path("open"), std::fs::Permissions::from_mode(0o777)).unwrap();
    std::fs::create_dir(w.path("target")).unwrap();
    std::os::unix::fs::symlink(w.path("target"), w.path("link")).unwrap();
    for (out, says) in [("open", "can be written by other users (mode 777)"), ("link", "is a symbolic link")] {
        for args in writers(out) {
            let o = w.run(&args);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
            assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
        }
    }
    assert!(stderr(&w.run(&["sim", "--out", "open"])).contains("`chmod go-w open`"), "what to do");
    assert_eq!(names(&w.path("open")), Vec::<String>::new());
    assert_eq!(names(&w.path("target")), Vec::<String>::new());
}

/// Guards `--out` against another local user (finding 4; as root, with a
/// user made for the test): that user's empty folder, with links planted
/// under the names a run writes last (and, for `--force`, under
/// trajectory.csv and events.jsonl) pointing at a file of this user's, is
/// refused by every command that writes into a folder — exit 2, saying
/// whose it is and what to do — and the file the links point at is
/// unchanged (the run once overwrote it through them).
#[test]
fn another_users_folder_is_refused() {
    let Some(other) = OtherUser::for_test() else { return };
    let w = Work::new();
    std::fs::set_permissions(w.path(""), std::fs::Permissions::from_mode(0o755)).unwrap();
    assert!(w.run(&["-q", "sim", "paper", "--steps", "20", "--out", "s"]).status.success());
    let victim = w.write("victim", "this user's own file\n");
    let theirs = w.path("theirs");
    std::fs::create_dir(&theirs).unwrap();
    rustix::fs::chown(&theirs, Some(rustix::process::Uid::from_raw(other.uid)), None).unwrap();
    let planted = [".summary.json.tmp", ".summary.md.tmp", "fig-tl.svg", "trajectory.csv", "events.jsonl"];
    for name in planted {
        let o = other.command("ln", &["-s", victim.to_str().unwrap(), theirs.join(name).to_str().unwrap()]).output();
        assert!(o.unwrap().status.success(), "planting {name}");
    }
    for args in writers("theirs") {
        let o = w.run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains(&format!("belongs to uid {}", other.uid)), "{args:?}: {err}");
        assert!(err.contains("choose a folder of your own"), "{args:?}: {err}");
    }
    assert_eq!(read(&victim), "this user's own file\n", "a run wrote through the other user's links");
    let mut want: Vec<String> = planted.iter().map(|n| (*n).to_owned()).collect();
    want.sort();
    assert_eq!(names(&theirs), want, "something was written into the other user's folder");
}

/// Guards `--force` (finding 11, and finding 4's links): a run into a
/// folder of an earlier run removes that run's files — its figures too,
/// under `--no-figures` — and not the user's other files; links there
/// under the names it writes, and under its temporary names, are replaced
/// rather than written through; `summary.md` links no figure, since none
/// was drawn; and no temporary file is left.
#[test]
fn force_removes_the_earlier_record_and_follows_no_link() {
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "paper", "--steps", "40", "--out", "r"]).status.success());
    assert!(w.path("r/fig-cpl.png").exists() && w.path("r/fig-estimates.pdf").exists());
    w.write("r/notes.txt", "the user's own");
    let victim = w.write("victim", "this user's own file\n");
    for name in ["trajectory.csv", "events.jsonl", ".summary.json.tmp", "fig-tl.svg"] {
        let _ = std::fs::remove_file(w.path("r").join(name));
        std::os::unix::fs::symlink(&victim, w.path("r").join(name)).unwrap();
    }
    let o = w.run(&["-q", "sim", "paper", "--steps", "30", "--out", "r", "--force", "--no-figures"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read(&victim), "this user's own file\n", "a run wrote through a link");
    assert_eq!(
        names(&w.path("r")),
        ["events.jsonl", "notes.txt", "scenario.toml", "summary.json", "summary.md", "trajectory.csv"]
    );
    assert!(!std::fs::symlink_metadata(w.path("r/trajectory.csv")).unwrap().file_type().is_symlink());
    assert_eq!(read(&w.path("r/trajectory.csv")).lines().count(), 1 + 31 * 4);
    let md = read(&w.path("r/summary.md"));
    assert!(!md.contains(".png") && !md.contains("## Figures"), "summary.md links figures not drawn:\n{md}");
    assert_eq!(json(&w.path("r/summary.json"))["steps"], 30);
}

/// Guards a disk that fills while the figures are drawn (finding 10; the
/// run's files limited in size by RLIMIT_FSIZE, between the record's
/// largest file and the largest figure): the run exits 4 saying which file
/// could not be written and why, the folder stays marked INCOMPLETE, every
/// figure there is whole (the same bytes as without the limit: none cut
/// short), no temporary file is left, and no `summary.md` links a figure
/// that is not there.
#[test]
fn a_full_disk_while_figures_are_drawn_exits_4_with_whole_files() {
    let w = Work::new();
    let args = |out: &'static str| ["-q", "sim", "paper", "--steps", "60", "--out", out];
    assert!(w.run(&args("ref")).status.success());
    let size = |name: &String| std::fs::metadata(w.path("ref").join(name)).unwrap().len();
    let (figures, record): (Vec<String>, Vec<String>) =
        names(&w.path("ref")).into_iter().partition(|n| n.starts_with("fig-"));
    // A margin for the summary, whose times and speeds differ from run to run.
    let limit = record.iter().map(size).max().unwrap() + 4096;
    assert!(figures.iter().any(|f| size(f) > limit), "no figure is larger than the record's files: {limit} bytes");
    let Some(o) = w.run_with_file_limit(limit, &args("full")) else {
        eprintln!("skipped: no prlimit here");
        return;
    };
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("File too large") && stderr(&o).contains("fig-"), "{}", stderr(&o));
    assert!(w.path("full/INCOMPLETE").exists(), "the folder says it is complete");
    assert!(w.path("full/summary.json").exists(), "what fitted was not kept");
    let here = names(&w.path("full"));
    assert!(here.iter().all(|n| !n.ends_with(".tmp")), "a temporary file is left: {here:?}");
    for f in here.iter().filter(|n| n.starts_with("fig-")) {
        assert!(
            std::fs::read(w.path("full").join(f)).unwrap() == std::fs::read(w.path("ref").join(f)).unwrap(),
            "{f} is cut short"
        );
    }
    assert!(here.len() < names(&w.path("ref")).len(), "every figure was written: {here:?}");
    if let Ok(md) = std::fs::read_to_string(w.path("full/summary.md")) {
        for link in md.split("](").skip(1).filter_map(|l| l.split(')').next()) {
            assert!(w.path("full").join(link).exists(), "summary.md links {link}, which is not there");
        }
    }
    // Once there is room, plot draws them all.
    let o = w.run(&["-q", "plot", "full"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("full/fig-estimates.svg")) == read(&w.path("ref/fig-estimates.svg")));
}

/// Guards the record on a full disk (finding 11; the run's files limited in
/// size by RLIMIT_FSIZE to half the trajectory, mid-line): the run exits 4,
/// and `trajectory.csv` and `events.jsonl` end on a whole line (a torn last
/// row was once left), the trajectory's lines being the sim's; `verify`
/// re-runs the incomplete record and agrees with every byte.
#[test]
fn a_full_disk_leaves_whole_lines_only() {
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "paper", "--out", "ref", "--no-figures"]).status.success());
    let want = read(&w.path("ref/trajectory.csv"));
    let mut limit = want.len() / 2;
    while want.as_bytes()[limit - 1] == b'\n' {
        limit += 1;
    }
    let Some(o) = w.run_with_file_limit(limit as u64, &["-q", "sim", "paper", "--out", "full", "--no-figures"]) else {
        eprintln!("skipped: no prlimit here");
        return;
    };
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("File too large"), "{}", stderr(&o));
    assert!(w.path("full/INCOMPLETE").exists());
    let got = read(&w.path("full/trajectory.csv"));
    assert!(got.ends_with('\n'), "a torn last row is left: {:?}", &got[got.len().saturating_sub(80)..]);
    assert!(got.len() <= limit && got.len() > limit / 2, "{} bytes of {limit} kept", got.len());
    assert!(want.starts_with(&got), "the lines kept are not the sim's");
    let events = read(&w.path("full/events.jsonl"));
    assert!(events.is_empty() || events.ends_with('\n'), "a torn event line is left");
    let o = w.run(&["verify", "full"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Guards a `--hosts` run refused before it starts (finding 11; its host
/// not reached): it leaves nothing in its `--out` — a folder it made is
/// removed, an empty one given stays empty — so the same command run again
/// is refused for the same reason, not because the folder is not empty.
/// The host is a closed TCP port (a QUIC host that does not answer:
/// runtime.rs and security.rs); each run waits out the connect timeout, so
/// the two folders are tried at once.
#[test]
fn a_run_refused_before_it_starts_leaves_the_folder_as_it_was() {
    let _g = serial();
    let w = Work::new();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    w.write(
        "hosts.toml",
        &format!("[[host]]\nname = \"edge\"\nendpoint = \"tcp/127.0.0.1:{port}\"\nmembers = [\"agent-*\"]\n"),
    );
    std::fs::create_dir(w.path("given")).unwrap();
    std::thread::scope(|s| {
        for out in ["made", "given"] {
            let w = &w;
            s.spawn(move || {
                for _ in 0..2 {
                    let args =
                        ["-q", "run", "paper", "--steps", "20", "--hosts", "hosts.toml", "--insecure", "--out", out];
                    let o = w.run(&args);
                    assert_eq!(o.status.code(), Some(1), "{out}: {}", stderr(&o));
                    assert!(
                        stderr(&o).contains("host edge") && stderr(&o).contains("cannot be reached"),
                        "{}",
                        stderr(&o)
                    );
                }
            });
        }
    });
    assert!(!w.path("made").exists(), "the folder made for a refused run is left");
    assert_eq!(names(&w.path("given")), Vec::<String>::new());
}
