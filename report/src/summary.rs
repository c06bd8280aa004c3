//! `summary.json` and the table printed at the end of a run.

use serde::Serialize;
use sha2::{Digest, Sha256};
use twinlayer_core::breakdown::Breakdown;
use twinlayer_core::check::CheckReport;
use twinlayer_core::metrics::{LayerMetrics, Metrics};
use twinlayer_core::monitor::ViolationCounts;
use twinlayer_core::record::CSV_SCHEMA_VERSION;

/// Where a result came from.
#[derive(Debug, Clone, Serialize)]
pub struct Provenance {
    /// Always `twinlayer`.
    pub program: &'static str,
    /// The crate version.
    pub version: &'static str,
    /// The git revision built from (`-dirty` with uncommitted changes).
    pub git_revision: &'static str,
    /// Whether the build had uncommitted changes.
    pub git_dirty: bool,
    /// SHA-256 of the resolved `scenario.toml`.
    pub scenario_sha256: String,
    /// Version of the `trajectory.csv` columns.
    pub csv_schema_version: u32,
    /// The command line, after the program's name.
    pub command: Vec<String>,
    /// The overrides on it (`--set`, `--steps`, `--seed`), as given.
    pub overrides: Vec<String>,
    /// When the command started (UTC, RFC 3339).
    pub started_utc: String,
    /// The machine's host name.
    pub host: String,
    /// Its CPU (model, and how many this process may use).
    pub cpu: String,
    /// The versions of the crates that matter (Cargo.lock's).
    pub crates: std::collections::BTreeMap<&'static str, &'static str>,
}

static STARTED: std::sync::OnceLock<std::time::SystemTime> = std::sync::OnceLock::new();

/// Notes when the command started, for [`Provenance::started_utc`] (the
/// first call counts; without one, the provenance's making does).
pub fn mark_started() {
    STARTED.get_or_init(std::time::SystemTime::now);
}

/// The overrides in command line `args`: `--set X`, `--set=X`, `--steps N`, `--seed N`.
fn overrides_in(args: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        for flag in ["--set", "--steps", "--seed"] {
            if a == flag {
                if let Some(v) = it.next() {
                    out.push(format!("{flag} {v}"));
                }
            } else if let Some(v) = a.strip_prefix(&format!("{flag}=")) {
                out.push(format!("{flag} {v}"));
            }
        }
    }
    out
}

fn cpu() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find_map(|l| l.strip_prefix("model name").and_then(|r| r.split_once(':')).map(|(_, m)| m.trim().to_owned()))
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned());
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{model} × {n}")
}

impl Provenance {
    /// Provenance for a run of the resolved scenario text `scenario_toml`.
    pub fn new(scenario_toml: &str) -> Self {
        let command: Vec<String> = std::env::args_os().skip(1).map(|a| a.to_string_lossy().into_owned()).collect();
        let started = *STARTED.get_or_init(std::time::SystemTime::now);
        Self {
            program: "twinlayer",
            version: env!("CARGO_PKG_VERSION"),
            git_revision: env!("TWINLAYER_GIT_REVISION"),
            git_dirty: env!("TWINLAYER_GIT_REVISION").ends_with("-dirty"),
            scenario_sha256: format!("{:x}", Sha256::digest(scenario_toml.as_bytes())),
            csv_schema_version: CSV_SCHEMA_VERSION,
            overrides: overrides_in(&command),
            command,
            started_utc: humantime::format_rfc3339_seconds(started).to_string(),
            host: std::fs::read_to_string("/proc/sys/kernel/hostname")
                .map_or_else(|_| "unknown".into(), |h| h.trim().to_owned()),
            cpu: cpu(),
            crates: env!("TWINLAYER_CRATES").split(';').filter_map(|kv| kv.split_once('=')).collect(),
        }
    }
}

/// Throughput, measured on the wall clock (never part of the results).
#[derive(Debug, Clone, Serialize)]
pub struct Performance {
    /// Steps computed per second of wall time.
    pub steps_per_second: f64,
    /// Wall time of the stepping loop.
    pub wall_seconds: f64,
    /// Wall time of start-up (multi-process: spawning until every member is up).
    pub startup_seconds: f64,
    /// Faults the orchestrator caused itself (`ctl kill`, chaos mode): how
    /// fast each was detected and the member back, in milliseconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults: Option<FaultLatencies>,
    /// Where the processes ran on this host's CPUs, and why (`run --cpus`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpus: Option<String>,
}

/// Latencies of caused faults, in milliseconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FaultLatencies {
    /// How many.
    pub count: usize,
    /// Kill to detection: median and maximum.
    pub detection_ms: [f64; 2],
    /// Detection to the member restored and granted again: median and maximum.
    pub respawn_ms: [f64; 2],
}

impl FaultLatencies {
    /// The latencies of kills (`detection[i]`: kill to detection,
    /// `respawn[i]`: detection to restored), if there were any.
    pub fn of(detection: &[std::time::Duration], respawn: &[std::time::Duration]) -> Option<Self> {
        let stats = |v: &[std::time::Duration]| {
            let mut ms: Vec<f64> = v.iter().map(|d| d.as_secs_f64() * 1e3).collect();
            ms.sort_by(f64::total_cmp);
            [ms.get(ms.len() / 2).copied().unwrap_or(0.0), ms.last().copied().unwrap_or(0.0)]
        };
        (!detection.is_empty()).then(|| Self {
            count: detection.len(),
            detection_ms: stats(detection),
            respawn_ms: stats(respawn),
        })
    }
}

/// The contents of `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The scenario's name.
    pub scenario: String,
    /// `sim` (in process) or `processes` (one OS process per role).
    pub engine: &'static str,
    /// Processes that took part, the orchestrator included.
    pub processes: usize,
    /// The run id of a multi-process run (its iceoryx2 namespace and the
    /// name `ctl` finds it by).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run_id: Option<String>,
    /// Whether every step was computed.
    pub complete: bool,
    /// Why a multi-process run ended early (a member died or missed its
    /// deadline, an interrupt), when it did.
    pub stopped: Option<String>,
    /// Steps asked for.
    pub steps: u64,
    /// The last step recorded.
    pub last_step: u64,
    /// The seed.
    pub seed: u64,
    /// Number of followers at the start.
    pub followers: usize,
    /// Followers with rows in the record (more after joins).
    pub followers_recorded: usize,
    /// Whether the twin layer ran.
    pub twin_layer: bool,
    /// Why the run stopped early.
    pub breakdown: Option<Breakdown>,
    /// Tracking-error metrics.
    pub metrics: Metrics,
    /// Assumption-violation episodes seen by the monitor.
    pub assumption_violations: ViolationCounts,
    /// The theorem conditions.
    pub theorem_conditions: CheckReport,
    /// Per follower: when it entered the band, how well it estimated the attack.
    pub followers_detail: Vec<FollowerDetail>,
    /// What happened to the processes and the model while the run went on.
    pub faults_and_changes: Happenings,
    /// How the detectors did, per attack (absent when they are off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detection: Option<twinlayer_core::detect::DetectionReport>,
    /// Each twin's outputs sent, when some twin's transmission is
    /// event-triggered (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transmissions: Option<Vec<twinlayer_core::metrics::Transmissions>>,
    /// Throughput.
    pub performance: Performance,
    /// Where the result came from.
    pub provenance: Provenance,
}

/// What the summary adds per follower to the metrics.
#[derive(Debug, Clone, Serialize)]
pub struct FollowerDetail {
    /// The follower.
    pub id: u32,
    /// The first step from which its TL error stays within the layer's
    /// measured bound (after the transient) to the end.
    pub tl_in_band_from: Option<u64>,
    /// The same for the CPL error.
    pub cpl_in_band_from: Option<u64>,
    /// max |Δχ̂ − Δχ| for k ≥ transient (Δχ(k) = χ(k) − χ(k−1)).
    pub attack_estimation_max: Option<f64>,
    /// √mean (Δχ̂ − Δχ)² for k ≥ transient.
    pub attack_estimation_rms: Option<f64>,
}

/// Counts of the run's events that are not the model's own.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Happenings {
    /// Members killed on purpose (`ctl kill`, chaos).
    pub kills: usize,
    /// Members started again.
    pub respawns: usize,
    /// Live changes of the model (attacks, joins, drops).
    pub changes: usize,
    /// Followers that joined.
    pub joins: usize,
    /// Followers that left.
    pub drops: usize,
    /// Hosts lost (their members moved to the orchestrator's host).
    pub hosts_lost: usize,
}

impl Happenings {
    /// Counted from the run's events.
    pub fn of(events: &[twinlayer_core::record::Event]) -> Self {
        use twinlayer_core::live::Change;
        use twinlayer_core::record::EventKind;
        let mut h = Self::default();
        for e in events {
            match &e.kind {
                EventKind::Killed { .. } => h.kills += 1,
                EventKind::Respawned { .. } => h.respawns += 1,
                EventKind::HostLost { .. } => h.hosts_lost += 1,
                EventKind::Changed { change, .. } => {
                    h.changes += 1;
                    match change {
                        Change::AddFollower(_) => h.joins += 1,
                        Change::DropFollower { .. } => h.drops += 1,
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        h
    }
}

/// The per-follower details of `rows`, given the layers' bounds after the transient.
pub fn follower_details(rows: &[twinlayer_core::record::Row], m: &Metrics) -> Vec<FollowerDetail> {
    use std::collections::BTreeMap;
    let tl_bound = m.tl.as_ref().and_then(|l| l.max_abs_after);
    let cpl_bound = m.cpl.max_abs_after;
    let mut by_id: BTreeMap<u32, Vec<&twinlayer_core::record::Row>> = BTreeMap::new();
    for r in rows {
        by_id.entry(r.id).or_default().push(r);
    }
    by_id
        .into_iter()
        .map(|(id, rs)| {
            // The step after the last one outside the band (or the first row).
            let entry = |bound: Option<f64>, e: &dyn Fn(&twinlayer_core::record::Row) -> Option<f64>| {
                let bound = bound?;
                let last_out = rs.iter().rev().find(|r| e(r).is_some_and(|v| v.abs() > bound));
                Some(last_out.map_or(rs[0].k, |r| r.k + 1))
            };
            let errs: Vec<f64> = rs
                .windows(2)
                .filter(|w| w[1].k == w[0].k + 1 && w[1].k >= m.transient)
                .map(|w| w[1].dchi_hat - (w[1].chi - w[0].chi))
                .collect();
            FollowerDetail {
                id,
                tl_in_band_from: entry(tl_bound, &|r| r.et()),
                cpl_in_band_from: entry(cpl_bound, &|r| Some(r.e())),
                attack_estimation_max: (!errs.is_empty()).then(|| errs.iter().map(|e| e.abs()).fold(0.0, f64::max)),
                attack_estimation_rms: (!errs.is_empty())
                    .then(|| (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt()),
            }
        })
        .collect()
}

impl Summary {
    /// Pretty JSON with a final newline.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("summaries always serialise");
        s.push('\n');
        s
    }

    /// `summary.md`: the summary for a person, with those of the run's
    /// figures whose PNG is among `written` (the files the figures wrote;
    /// none, no figure section).
    pub fn markdown(&self, written: &[std::path::PathBuf]) -> String {
        let mut o = String::new();
        self.md_head(&mut o);
        self.md_bounds(&mut o);
        self.md_theorems(&mut o);
        self.md_detection(&mut o);
        self.md_transmissions(&mut o);
        self.md_faults_and_speed(&mut o);
        self.md_figures(&mut o, written);
        o
    }

    /// The title, what ran, and why it stopped early if it did.
    fn md_head(&self, o: &mut String) {
        use std::fmt::Write as _;
        let _ = writeln!(
            o,
            "# {} — run summary
",
            self.scenario
        );
        let how = if self.engine == "sim" {
            "in one process (`twinlayer sim`)".to_owned()
        } else {
            format!("as {} processes (`twinlayer run`)", self.processes)
        };
        let _ = writeln!(
            o,
            "{} followers{}{}, seed {}, {how}: {} of {} steps{}.\n",
            self.followers,
            if self.followers_recorded != self.followers {
                format!(" at the start, {} in the record (joins and drops)", self.followers_recorded)
            } else {
                String::new()
            },
            if self.twin_layer { " with their twins" } else { " (single layer, no twins)" },
            self.seed,
            self.last_step,
            self.steps,
            if self.complete { "" } else { " — **incomplete**" }
        );
        if let Some(b) = &self.breakdown {
            let _ = writeln!(
                o,
                "**Breakdown:** {b}
"
            );
        }
        if let Some(why) = &self.stopped {
            let _ = writeln!(
                o,
                "**Stopped:** {why}
"
            );
        }
    }

    /// The tracking-error bounds per layer and per follower.
    fn md_bounds(&self, o: &mut String) {
        use std::fmt::Write as _;
        let m = &self.metrics;
        let _ = writeln!(
            o,
            "## Tracking-error bounds
"
        );
        if m.followers.is_empty() {
            let _ = writeln!(
                o,
                "No step was recorded.
"
            );
        } else {
            let after = format!("k ≥ {}", m.transient);
            let _ = writeln!(o, "| layer | max \\|e\\| (all k) | max \\|e\\| ({after}) | worst (follower @ k) | RMS |");
            let _ = writeln!(o, "|---|---|---|---|---|");
            let mut layer = |name: &str, l: &LayerMetrics| {
                let _ = writeln!(
                    o,
                    "| {name} | {:.4} | {} | {} @ {} | {:.4} |",
                    l.max_abs,
                    l.max_abs_after.map_or("not reached".into(), |v| format!("{v:.4}")),
                    l.worst_follower,
                    l.worst_step,
                    l.rms
                );
            };
            if let Some(tl) = &m.tl {
                layer("TL", tl);
            }
            layer("CPL", &m.cpl);
            let _ = writeln!(
                o,
                "
| follower | TL max ({after}) | TL in band from k | CPL max ({after}) | CPL in band from k | max \\|Δχ̂ − Δχ\\| | RMS Δχ̂ − Δχ | DoS share |"
            );
            let _ = writeln!(o, "|---|---|---|---|---|---|---|---|");
            let num = |v: Option<f64>| v.map_or("–".to_owned(), |v| format!("{v:.4}"));
            let step = |v: Option<u64>| v.map_or("–".to_owned(), |v| v.to_string());
            for (f, d) in m.followers.iter().zip(&self.followers_detail) {
                let _ = writeln!(
                    o,
                    "| {} | {} | {} | {} | {} | {} | {} | {:.1}% |",
                    f.id,
                    num(f.tl.as_ref().and_then(|s| s.max_abs_after)),
                    step(d.tl_in_band_from),
                    num(f.cpl.max_abs_after),
                    step(d.cpl_in_band_from),
                    num(d.attack_estimation_max),
                    num(d.attack_estimation_rms),
                    100.0 * f.dos_share
                );
            }
            let _ = writeln!(
                o,
                "\n*In band from k*: the first step from which the follower's error stays within its layer's bound above (the largest error of any follower after the transient), to the end — so at most the transient: it says how early each follower was already within the final bound.\n"
            );
        }
    }

    /// The theorem conditions and the assumption monitor's counts.
    fn md_theorems(&self, o: &mut String) {
        use std::fmt::Write as _;
        let _ = writeln!(
            o,
            "## Theorem conditions (sufficient, not necessary)
"
        );
        for c in &self.theorem_conditions.conditions {
            let mark = match c.holds {
                Some(true) => "holds",
                Some(false) => "**does not hold**",
                None => "not evaluated",
            };
            let value = c.value.map_or(String::new(), |v| format!(" = {v:.4}"));
            let _ = writeln!(o, "- {}: `{}`{value} — {mark} ({})", c.source, c.condition, c.note);
        }
        for n in &self.theorem_conditions.notes {
            let _ = writeln!(o, "- {n}");
        }
        let v = &self.assumption_violations;
        let _ = writeln!(
            o,
            "
Assumption monitor (episodes): control direction CPL {} / TL {}, Lipschitz CPL {} / TL {}, |Δχ| ≥ d̄ {}.
",
            v.control_direction, v.twin_control_direction, v.lipschitz, v.twin_lipschitz, v.attack_rate
        );
    }

    /// The twins' transmissions, when some are event-triggered.
    fn md_transmissions(&self, o: &mut String) {
        use std::fmt::Write as _;
        let Some(t) = &self.transmissions else { return };
        let (sent, steps) = t.iter().fold((0, 0), |(a, b), n| (a + n.sent, b + n.steps));
        let _ = writeln!(o, "## Event-triggered transmission\n");
        let _ = writeln!(
            o,
            "The twins sent {sent} of their {steps} outputs ({:.1} %); each goes to every twin that hears the sender.\n",
            100.0 * sent as f64 / steps.max(1) as f64
        );
        let _ = writeln!(o, "| follower | δ | sent | of |\n|---|---|---|---|");
        for n in t {
            let delta = n.trigger.map_or("–".to_owned(), |d| d.to_string());
            let _ = writeln!(o, "| {} | {delta} | {} | {} |", n.id, n.sent, n.steps);
        }
        o.push('\n');
    }

    /// The detectors against the attacks, when they ran.
    fn md_detection(&self, o: &mut String) {
        use std::fmt::Write as _;
        let Some(d) = &self.detection else { return };
        let _ = writeln!(
            o,
            "## Detectors
"
        );
        let _ = writeln!(
            o,
            "{} alarms raised; {} false (outside every attack window), {} of them before the first attack; {} of {} attack windows missed.\n",
            d.alarms,
            d.false_alarms,
            d.false_alarms_before_first,
            d.missed,
            d.attacks.len()
        );
        if d.attacks.is_empty() {
            return;
        }
        let _ = writeln!(o, "| attack | steps | detected after | first alarm |\n|---|---|---|---|");
        for a in &d.attacks {
            let until = a.until.map_or_else(|| "…".to_owned(), |u| u.to_string());
            let delay = a.delay.map_or_else(|| "missed".to_owned(), |d| format!("{d} steps"));
            let _ =
                writeln!(o, "| {} | [{}, {until}) | {delay} | {} |", a.attack, a.from, a.by.as_deref().unwrap_or("–"));
        }
        let _ = writeln!(o);
    }

    /// Faults, live changes and speed.
    fn md_faults_and_speed(&self, o: &mut String) {
        use std::fmt::Write as _;
        let h = &self.faults_and_changes;
        let _ = writeln!(
            o,
            "## Faults and live changes
"
        );
        let _ = writeln!(
            o,
            "{} kills, {} respawns, {} live changes ({} joins, {} drops){}; every one is in `events.jsonl` with its step.",
            h.kills,
            h.respawns,
            h.changes,
            h.joins,
            h.drops,
            match h.hosts_lost {
                0 => String::new(),
                1 => ", 1 host lost".to_owned(),
                n => format!(", {n} hosts lost"),
            }
        );
        if let Some(f) = &self.performance.faults {
            let _ = writeln!(
                o,
                "Kills detected in {:.1} ms (median; max {:.1}); members back in {:.1} ms (median; max {:.1}).",
                f.detection_ms[0], f.detection_ms[1], f.respawn_ms[0], f.respawn_ms[1]
            );
        }
        let p = &self.performance;
        let _ = writeln!(o, "\n## Speed\n");
        let _ = writeln!(
            o,
            "{:.0} steps/s ({:.3} s of stepping{}).
",
            p.steps_per_second,
            p.wall_seconds,
            if self.engine == "sim" { String::new() } else { format!(", start-up {:.3} s", p.startup_seconds) }
        );
        if let Some(cpus) = &p.cpus {
            let _ = writeln!(o, "Processes: {cpus}.\n");
        }
    }

    /// The figures written, and the provenance line.
    fn md_figures(&self, o: &mut String, written: &[std::path::PathBuf]) {
        use std::fmt::Write as _;
        let png = |stem: &str| written.iter().any(|p| p.file_name().is_some_and(|n| *n == *format!("{stem}.png")));
        let figs: &[(&str, &str)] = &[
            ("fig-tl", "Twin layer: leader and twins, DoS shaded (the paper's Fig. 3)"),
            ("fig-tl-error", "Twin-layer tracking errors with the measured bound (Fig. 4)"),
            ("fig-cpl", "Cyber-physical layer: leader and followers (Fig. 5)"),
            ("fig-cpl-error", "CPL tracking errors with the measured bound (Fig. 6)"),
            ("fig-estimates", "PPD estimates, and the attack increment estimated against the true one"),
        ];
        let drawn: Vec<_> = figs.iter().filter(|(stem, _)| png(stem)).collect();
        if !drawn.is_empty() {
            let _ = writeln!(o, "## Figures\n");
        }
        for (stem, caption) in drawn {
            let _ = writeln!(o, "**{caption}**\n\n![{caption}]({stem}.png)\n");
        }
        let p = &self.provenance;
        let _ = writeln!(
            o,
            "---
twinlayer {} ({}), scenario hash `{}`.  
`twinlayer {}`, started {} on {} ({}).  
`twinlayer verify` on this folder re-runs it and compares every byte of trajectory.csv.",
            p.version,
            p.git_revision,
            p.scenario_sha256,
            p.command.join(" "),
            p.started_utc,
            p.host,
            p.cpu
        );
    }

    /// The table printed at the end of a run.
    pub fn table(&self) -> String {
        let m = &self.metrics;
        let mut out = String::new();
        if m.followers.is_empty() {
            return "no step was recorded\n".to_owned();
        }
        let after = if m.reaches_transient {
            format!("k ≥ {}", m.transient)
        } else {
            format!("k ≥ {} (not reached)", m.transient)
        };
        out.push_str(&format!(
            "{:<5} {:>12} {:>14} {:>16} {:>12}\n",
            "layer",
            "max|e| all",
            format!("max|e| {}", if m.reaches_transient { after.as_str() } else { "after" }),
            "worst (id @ k)",
            "RMS"
        ));
        let line = |name: &str, l: &LayerMetrics| {
            format!(
                "{:<5} {:>12.4} {:>14} {:>16} {:>12.4}\n",
                name,
                l.max_abs,
                l.max_abs_after.map_or("-".into(), |v| format!("{v:.4}")),
                format!("{} @ {}", l.worst_follower, l.worst_step),
                l.rms
            )
        };
        if let Some(tl) = &m.tl {
            out.push_str(&line("TL", tl));
        }
        out.push_str(&line("CPL", &m.cpl));
        if !m.reaches_transient {
            out.push_str(&format!("(the run ends at k = {} before the transient ends at {after})\n", m.last_step));
        }
        out.push('\n');
        out.push_str(&format!("{:<4} {:>12} {:>12} {:>10}\n", "id", "TL max", "CPL max", "DoS share"));
        for f in &m.followers {
            let pick = |s: &twinlayer_core::metrics::ErrorStats| s.max_abs_after.unwrap_or(s.max_abs);
            out.push_str(&format!(
                "{:<4} {:>12} {:>12.4} {:>9.1}%\n",
                f.id,
                f.tl.as_ref().map_or("-".into(), |s| format!("{:.4}", pick(s))),
                pick(&f.cpl),
                100.0 * f.dos_share
            ));
        }
        let v = &self.assumption_violations;
        let total = v.control_direction + v.twin_control_direction + v.lipschitz + v.twin_lipschitz + v.attack_rate;
        if total > 0 {
            out.push_str(&format!(
                "\nassumption violations (episodes): control direction CPL {} / TL {}, Lipschitz CPL {} / TL {}, |Δχ| ≥ d̄ {}\n",
                v.control_direction, v.twin_control_direction, v.lipschitz, v.twin_lipschitz, v.attack_rate
            ));
        }
        let failing: Vec<&str> = self
            .theorem_conditions
            .conditions
            .iter()
            .filter(|c| c.holds == Some(false))
            .map(|c| c.source.as_str())
            .collect();
        if !failing.is_empty() {
            out.push_str(&format!("theorem conditions not met: {} (see `twinlayer check`)\n", failing.join(", ")));
        }
        out
    }
}
