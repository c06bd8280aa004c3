//! The record of a run: `trajectory.csv` rows and `events.jsonl` events
//! (DESIGN.md §6). Rows are assembled from the roles' states — never
//! re-derived — and formatted by the one formatter every writer uses.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::agent::AgentState;
use crate::attacker::AttackerState;
use crate::breakdown::{Breakdown, Layer};
use crate::leader::LeaderState;
use crate::topology::FollowerId;
use crate::twin::TwinState;

/// Version of the `trajectory.csv` columns, recorded in `summary.json`.
pub const CSV_SCHEMA_VERSION: u32 = 1;

/// The header of `trajectory.csv`.
pub const CSV_HEADER: &str = "k,id,y0,dos,yt,ut,Phit,y,u,ubar,phi,dchi_hat,chi,et,e";

/// One row: follower `id` at step `k` — outputs at k and inputs computed at k.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Step.
    pub k: u64,
    /// Follower id.
    pub id: FollowerId,
    /// y_0(k).
    pub y0: f64,
    /// Some link into twin i (agent i with the twin layer off) was cut at k.
    pub dos: bool,
    /// ỹ(k), ũ(k), Φ̂(k) — absent with the twin layer off.
    pub twin: Option<TwinColumns>,
    /// y(k).
    pub y: f64,
    /// u(k).
    pub u: f64,
    /// ū(k) = u(k) + χ(k).
    pub ubar: f64,
    /// φ̂(k).
    pub phi: f64,
    /// Δχ̂(k).
    pub dchi_hat: f64,
    /// χ(k).
    pub chi: f64,
}

/// The twin layer's columns of a row.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwinColumns {
    /// ỹ(k).
    pub yt: f64,
    /// ũ(k).
    pub ut: f64,
    /// Φ̂(k).
    pub phit: f64,
}

impl Row {
    /// Assembles follower index `i`'s row for step k from the states after k.
    pub fn assemble(
        id: FollowerId,
        i: usize,
        leader: &LeaderState,
        twin: Option<&TwinState>,
        agent: &AgentState,
        attacker: &AttackerState,
    ) -> Self {
        debug_assert!(agent.k == leader.k && attacker.k == leader.k && twin.is_none_or(|t| t.k == leader.k));
        Self {
            k: leader.k,
            id,
            y0: leader.y0,
            dos: twin.map_or(agent.dos, |t| t.dos),
            twin: twin.map(|t| TwinColumns { yt: t.y, ut: t.u, phit: t.phi_hat }),
            y: agent.y,
            u: agent.u,
            ubar: agent.ubar,
            phi: agent.phi_hat,
            dchi_hat: agent.dchi_hat,
            chi: attacker.chi[i],
        }
    }

    /// ẽ(k) = y_0(k) − ỹ(k), the TL tracking error.
    pub fn et(&self) -> Option<f64> {
        self.twin.map(|t| self.y0 - t.yt)
    }

    /// e(k) = y_0(k) − y(k), the CPL tracking error.
    pub fn e(&self) -> f64 {
        self.y0 - self.y
    }

    /// Appends the row as one CSV line (with `\n`) in the column order of
    /// [`CSV_HEADER`]. Absent twin values are empty fields.
    pub fn write_csv(&self, out: &mut String) {
        let opt = |out: &mut String, v: Option<f64>| {
            if let Some(v) = v {
                push_f64(out, v);
            }
            out.push(',');
        };
        let _ = write!(out, "{},{},", self.k, self.id);
        push_f64(out, self.y0);
        out.push_str(if self.dos { ",1," } else { ",0," });
        opt(out, self.twin.map(|t| t.yt));
        opt(out, self.twin.map(|t| t.ut));
        opt(out, self.twin.map(|t| t.phit));
        for v in [self.y, self.u, self.ubar, self.phi, self.dchi_hat, self.chi] {
            push_f64(out, v);
            out.push(',');
        }
        opt(out, self.et());
        push_f64(out, self.e());
        out.push('\n');
    }
}

/// The one float formatter of every record: shortest round-trip digits
/// (Rust's `{}` for f64), so a value read back is the same bits.
pub fn push_f64(out: &mut String, v: f64) {
    let _ = write!(out, "{v}");
}

/// Why a `trajectory.csv` text is not a record.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CsvError {
    /// The text is empty: not even a header.
    #[error("empty file: no header")]
    Empty,
    /// The first line is not [`CSV_HEADER`].
    #[error("line 1: the header is `{found}`, not `{CSV_HEADER}` (schema {CSV_SCHEMA_VERSION})")]
    Header {
        /// The first line as found.
        found: String,
    },
    /// A line is not a row.
    #[error("line {line}: {row}")]
    Row {
        /// Its number, from 1 (the header's).
        line: usize,
        /// What is wrong with it.
        row: RowError,
    },
}

/// Why a line of `trajectory.csv` is not a row.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RowError {
    /// Not the 15 fields of [`CSV_HEADER`].
    #[error("{0} fields, not 15")]
    FieldCount(usize),
    /// A field that should be a number is not.
    #[error("field {field} `{text}` is not a number")]
    NotANumber {
        /// Which field, from 1.
        field: usize,
        /// Its text.
        text: String,
    },
    /// Some of the twin's three columns are empty and some not.
    #[error("the twin columns are partly empty")]
    TwinPartlyEmpty,
    /// The step k is not a whole number.
    #[error("step `{0}` is not a whole number")]
    Step(String),
    /// The follower id is not a whole number.
    #[error("id `{0}` is not a whole number")]
    Id(String),
    /// The DoS flag is not 0 or 1.
    #[error("dos `{0}` is not 0 or 1")]
    Dos(String),
}

/// Rows from `trajectory.csv` text (what [`csv`] wrote): the same values, bit
/// for bit. An error names the line and what is wrong with it.
pub fn parse_csv(text: &str) -> Result<Vec<Row>, CsvError> {
    let mut lines = text.lines();
    match lines.next() {
        Some(h) if h == CSV_HEADER => {}
        Some(h) => return Err(CsvError::Header { found: h.to_owned() }),
        None => return Err(CsvError::Empty),
    }
    lines
        .enumerate()
        .filter(|(_, l)| !l.is_empty())
        .map(|(n, l)| Row::parse_csv(l).map_err(|row| CsvError::Row { line: n + 2, row }))
        .collect()
}

impl Row {
    /// One line of `trajectory.csv`, without its newline.
    pub fn parse_csv(line: &str) -> Result<Self, RowError> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 15 {
            return Err(RowError::FieldCount(f.len()));
        }
        let num =
            |i: usize| f[i].parse::<f64>().map_err(|_| RowError::NotANumber { field: i + 1, text: f[i].to_owned() });
        let opt = |i: usize| if f[i].is_empty() { Ok(None) } else { num(i).map(Some) };
        let twin = match (opt(4)?, opt(5)?, opt(6)?) {
            (Some(yt), Some(ut), Some(phit)) => Some(TwinColumns { yt, ut, phit }),
            (None, None, None) => None,
            _ => return Err(RowError::TwinPartlyEmpty),
        };
        Ok(Self {
            k: f[0].parse().map_err(|_| RowError::Step(f[0].to_owned()))?,
            id: f[1].parse().map_err(|_| RowError::Id(f[1].to_owned()))?,
            y0: num(2)?,
            dos: match f[3] {
                "0" => false,
                "1" => true,
                d => return Err(RowError::Dos(d.to_owned())),
            },
            twin,
            y: num(7)?,
            u: num(8)?,
            ubar: num(9)?,
            phi: num(10)?,
            dchi_hat: num(11)?,
            chi: num(12)?,
        })
    }
}

/// `trajectory.csv` for `rows`, header included.
pub fn csv(rows: &[Row]) -> String {
    let mut out = String::with_capacity(64 + rows.len() * 160);
    out.push_str(CSV_HEADER);
    out.push('\n');
    for r in rows {
        r.write_csv(&mut out);
    }
    out
}

/// Something that happened during a run, for `events.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "EventLine")]
pub struct Event {
    /// The step it happened at (or took effect at).
    pub step: u64,
    /// What happened.
    #[serde(flatten)]
    pub kind: EventKind,
}

/// The kinds of event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum EventKind {
    /// DoS started cutting links.
    DosStart,
    /// DoS stopped.
    DosStop,
    /// An attack on links began acting (false data, replay, delay, loss).
    AttackStart {
        /// What it does, on which links (`fdi on 2->1: v + 0.2`).
        attack: String,
    },
    /// An attack on links stopped acting.
    AttackStop {
        /// What it did, as at its start.
        attack: String,
    },
    /// A detector's statistic went over its threshold (DESIGN.md §10).
    Alarm {
        /// Which statistic.
        statistic: crate::detect::Statistic,
        /// Where the detector runs: TL (a twin, on its links) or CPL (an agent).
        layer: Layer,
        /// The follower whose twin or agent raised it.
        follower: FollowerId,
        /// The link watched, absent for the residual r = y − ỹ.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        link: Option<crate::attacker::Link>,
        /// The statistic's value at the step.
        value: f64,
        /// Its threshold.
        threshold: f64,
    },
    /// A detector's statistic is back at or under its threshold.
    AlarmCleared {
        /// Which statistic.
        statistic: crate::detect::Statistic,
        /// Where.
        layer: Layer,
        /// Whose.
        follower: FollowerId,
        /// The link watched, absent for the residual.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        link: Option<crate::attacker::Link>,
    },
    /// An assumption of the paper stopped holding (a warning).
    AssumptionViolated {
        /// Its number in the paper (3, 4, 6, 7).
        assumption: u8,
        /// Which layer.
        layer: Layer,
        /// Which follower.
        follower: FollowerId,
        /// What was seen.
        message: String,
    },
    /// An assumption holds again.
    AssumptionRestored {
        /// Its number.
        assumption: u8,
        /// Which layer.
        layer: Layer,
        /// Which follower.
        follower: FollowerId,
    },
    /// The run stopped with a breakdown (its step is the event's: written
    /// once, not again inside).
    #[serde(serialize_with = "breakdown_line::write", deserialize_with = "breakdown_line::read")]
    Breakdown(Breakdown),
    /// A live change to the model took effect (a `ctl` command); `replay`
    /// applies it again at the same step.
    Changed {
        /// The change.
        change: crate::live::Change,
        /// What took effect, in words.
        effect: String,
        /// What it breaks of the paper's assumptions.
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        warnings: Vec<String>,
    },
    /// A control command that does not change the model (pause, rate, kill, …).
    Command {
        /// The command as the user would type it.
        command: String,
    },
    /// A member's process was killed on purpose (`ctl kill`, chaos mode).
    Killed {
        /// Which member.
        member: String,
        /// Who killed it: `ctl` or `chaos`.
        by: String,
    },
    /// A host that ran members was lost (its daemon gone, or cut off); its
    /// members start on the orchestrator's host from now on.
    HostLost {
        /// Its name in the hosts file.
        host: String,
        /// How it was noticed.
        why: String,
        /// Its members running when it was lost (started again elsewhere).
        members: Vec<String>,
    },
    /// A member's process died or hung and was started again; it redid the step.
    Respawned {
        /// Which member (`twin-3`, `attacker`, …).
        member: String,
        /// Its new incarnation.
        incarnation: u32,
        /// What happened to the old one.
        cause: String,
    },
}

/// An event as read: the breakdown's step is the line's.
#[derive(Deserialize)]
struct EventLine {
    step: u64,
    #[serde(flatten)]
    kind: EventKind,
}

impl From<EventLine> for Event {
    fn from(line: EventLine) -> Self {
        let mut kind = line.kind;
        if let EventKind::Breakdown(b) = &mut kind {
            b.step = line.step;
        }
        Self { step: line.step, kind }
    }
}

/// A breakdown in an event line: its fields but the step.
mod breakdown_line {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::breakdown::{Breakdown, Cause, Layer};
    use crate::topology::FollowerId;

    #[derive(Serialize, Deserialize)]
    struct Fields {
        follower: Option<FollowerId>,
        layer: Layer,
        cause: Cause,
    }

    pub fn write<S: Serializer>(b: &Breakdown, s: S) -> Result<S::Ok, S::Error> {
        Fields { follower: b.follower, layer: b.layer, cause: b.cause.clone() }.serialize(s)
    }

    pub fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Breakdown, D::Error> {
        let f = Fields::deserialize(d)?;
        Ok(Breakdown { step: 0, follower: f.follower, layer: f.layer, cause: f.cause })
    }
}

impl Event {
    /// One line of `events.jsonl` (without the newline).
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(self).expect("events always serialise")
    }
}

/// An alarm raised and not cleared yet: where, and since which step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlarmUp {
    /// The step it was raised at.
    pub since: u64,
    /// Which statistic.
    pub statistic: crate::detect::Statistic,
    /// Whose detector: TL (a twin) or CPL (an agent).
    pub layer: Layer,
    /// The follower whose twin or agent raised it.
    pub follower: FollowerId,
    /// The link watched, `None` for the residual r = y − ỹ.
    pub link: Option<crate::attacker::Link>,
}

impl std::fmt::Display for AlarmUp {
    /// `chi2 on 0->1 (TL) since 400`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let site = crate::detect::alarm_site(self.statistic, self.layer, self.follower, self.link);
        write!(f, "{site} since {}", self.since)
    }
}

/// The alarms up at the end of a record, read from its events (each
/// [`EventKind::Alarm`] raises one, its [`EventKind::AlarmCleared`] ends it)
/// as they are appended: each call reads only the events new since the last.
#[derive(Debug, Clone, Default)]
pub struct AlarmsUp {
    read: usize,
    up: Vec<AlarmUp>,
}

impl AlarmsUp {
    /// Reads the events of `events` past those read before (`events` grows
    /// only: it is the same record each time).
    pub fn follow(&mut self, events: &[Event]) {
        for e in events.get(self.read..).unwrap_or_default() {
            match e.kind {
                EventKind::Alarm { statistic, layer, follower, link, .. } => {
                    self.up.push(AlarmUp { since: e.step, statistic, layer, follower, link });
                }
                EventKind::AlarmCleared { statistic, layer, follower, link } => {
                    self.up
                        .retain(|a| (a.statistic, a.layer, a.follower, a.link) != (statistic, layer, follower, link));
                }
                _ => {}
            }
        }
        self.read = self.read.max(events.len());
    }

    /// The alarms up, oldest first (in the record's order at one step).
    pub fn up(&self) -> &[AlarmUp] {
        &self.up
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards the alarms up: raised by an alarm event, ended by its
    /// clearing (another site's clearing ends nothing), read incrementally
    /// from a growing record, oldest first.
    #[test]
    fn alarms_up_follow_their_rises_and_falls() {
        use crate::attacker::Link;
        use crate::detect::Statistic;
        let link = Some(Link { from: 0, to: 1 });
        let alarm = |step, statistic, layer, follower, link| Event {
            step,
            kind: EventKind::Alarm { statistic, layer, follower, link, value: 30.0, threshold: 25.0 },
        };
        let cleared = |step, statistic, layer, follower, link| Event {
            step,
            kind: EventKind::AlarmCleared { statistic, layer, follower, link },
        };
        let mut events = vec![
            alarm(400, Statistic::Chi2, Layer::Tl, 1, link),
            alarm(400, Statistic::Cusum, Layer::Tl, 1, link),
            Event { step: 401, kind: EventKind::DosStart },
            alarm(402, Statistic::Chi2, Layer::Cpl, 3, None),
        ];
        let mut up = AlarmsUp::default();
        up.follow(&events);
        let shown: Vec<String> = up.up().iter().map(ToString::to_string).collect();
        assert_eq!(
            shown,
            ["chi2 on 0->1 (TL) since 400", "cusum on 0->1 (TL) since 400", "chi2 on r3 (CPL) since 402"]
        );
        events.push(cleared(405, Statistic::Chi2, Layer::Tl, 1, link));
        events.push(cleared(405, Statistic::Chi2, Layer::Tl, 2, link));
        up.follow(&events);
        up.follow(&events);
        let shown: Vec<String> = up.up().iter().map(ToString::to_string).collect();
        assert_eq!(shown, ["cusum on 0->1 (TL) since 400", "chi2 on r3 (CPL) since 402"]);
        events.push(alarm(410, Statistic::Chi2, Layer::Tl, 1, link));
        up.follow(&events);
        assert_eq!(up.up().last().unwrap().to_string(), "chi2 on 0->1 (TL) since 410", "raised again, since anew");
    }

    /// Guards the breakdown's line in `events.jsonl`: its step once (a
    /// duplicate key made `plot` and `replay` refuse every folder whose run
    /// broke down), and read back whole, the step included.
    #[test]
    fn a_breakdown_event_has_one_step_and_reads_back() {
        let b = Breakdown {
            step: 583,
            follower: Some(2),
            layer: Layer::Cpl,
            cause: crate::breakdown::Cause::NonFinite { quantity: "y".into() },
        };
        let e = Event { step: 583, kind: EventKind::Breakdown(b) };
        let line = e.to_json_line();
        assert_eq!(line.matches("\"step\"").count(), 1, "{line}");
        let back: Event = serde_json::from_str(&line).unwrap();
        assert_eq!(back, e);
    }

    /// Guards reading the record back: every row of the paper's run parses
    /// to the same bits, with and without the twin layer; bad lines are named.
    #[test]
    fn csv_round_trip() {
        let e = crate::scenario::embedded("paper").unwrap();
        for set in [vec![], vec![("twin_layer".to_owned(), "false".to_owned())]] {
            let overrides = crate::scenario::Overrides { set, ..Default::default() };
            let s = crate::scenario::load(e.name, e.text, &overrides).unwrap();
            let rows = crate::sim::simulate(&s).rows;
            let back = parse_csv(&csv(&rows)).unwrap();
            assert_eq!(back.len(), rows.len());
            for (a, b) in back.iter().zip(&rows) {
                assert_eq!(format!("{a:?}"), format!("{b:?}"));
                assert_eq!(a.y.to_bits(), b.y.to_bits());
            }
        }
        assert!(parse_csv("k,id\n").unwrap_err().to_string().contains("line 1"));
        let bad = format!("{CSV_HEADER}\n1,2,x,0,,,,1,1,1,1,0,0,,0\n");
        assert!(parse_csv(&bad).unwrap_err().to_string().contains("line 2: field 3 `x`"));
    }

    /// Guards the CSV column order and the float format (shortest round-trip, `-0`, no exponent).
    #[test]
    fn row_format() {
        let row = Row {
            k: 3,
            id: 2,
            y0: 0.5,
            dos: true,
            twin: Some(TwinColumns { yt: 0.1, ut: -0.0, phit: 1.0 }),
            y: 1e-7,
            u: 2.0,
            ubar: 2.06,
            phi: 0.3333333333333333,
            dchi_hat: 0.0,
            chi: 0.06,
        };
        let mut s = String::new();
        row.write_csv(&mut s);
        assert_eq!(s, "3,2,0.5,1,0.1,-0,1,0.0000001,2,2.06,0.3333333333333333,0,0.06,0.4,0.4999999\n");
        assert_eq!(CSV_HEADER.split(',').count(), s.trim_end().split(',').count());
        let no_twin = Row { twin: None, dos: false, ..row };
        let mut s = String::new();
        no_twin.write_csv(&mut s);
        assert_eq!(s, "3,2,0.5,0,,,,0.0000001,2,2.06,0.3333333333333333,0,0.06,,0.4999999\n");
    }

    /// Guards that every value written reads back to the same bits.
    #[test]
    fn floats_round_trip() {
        for v in [0.1, 1.0 / 3.0, -2.5e-300, 1.7976931348623157e308, 5e-324, 0.30000000000000004] {
            let mut s = String::new();
            push_f64(&mut s, v);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        }
    }
}
