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
    /// SHA-256 of the resolved `scenario.toml`.
    pub scenario_sha256: String,
    /// Version of the `trajectory.csv` columns.
    pub csv_schema_version: u32,
}

impl Provenance {
    /// Provenance for a run of the resolved scenario text `scenario_toml`.
    pub fn new(scenario_toml: &str) -> Self {
        Self {
            program: "twinlayer",
            version: env!("CARGO_PKG_VERSION"),
            git_revision: env!("TWINLAYER_GIT_REVISION"),
            scenario_sha256: format!("{:x}", Sha256::digest(scenario_toml.as_bytes())),
            csv_schema_version: CSV_SCHEMA_VERSION,
        }
    }
}

/// Throughput, measured on the wall clock (never part of the results).
#[derive(Debug, Clone, Copy, Serialize)]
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
    /// The latencies of `t`, if it has any.
    pub fn of(t: &crate::runtime::FaultTimes) -> Option<Self> {
        let stats = |v: &[std::time::Duration]| {
            let mut ms: Vec<f64> = v.iter().map(|d| d.as_secs_f64() * 1e3).collect();
            ms.sort_by(f64::total_cmp);
            [ms.get(ms.len() / 2).copied().unwrap_or(0.0), ms.last().copied().unwrap_or(0.0)]
        };
        (!t.detection.is_empty()).then(|| Self {
            count: t.detection.len(),
            detection_ms: stats(&t.detection),
            respawn_ms: stats(&t.respawn),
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
    /// Number of followers.
    pub followers: usize,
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
    /// Throughput.
    pub performance: Performance,
    /// Where the result came from.
    pub provenance: Provenance,
}

impl Summary {
    /// Pretty JSON with a final newline.
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).expect("summaries always serialise");
        s.push('\n');
        s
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
