//! `twinlayer ctl`: talks to a running orchestrator over its control service.
//!
//! Runs are found through the `run.json` each orchestrator writes into its
//! run's private folder under `/tmp/twinlayer-<uid>/` — owner-only, like the
//! run's shared memory, so only the user who started a run can reach it.

use std::path::Path;
use std::time::Duration;

use twinlayer_bus::control::codec::{decode_reply, encode_command};
use twinlayer_bus::control::{Answer, Command, ControlClient, Reply, Status};
use twinlayer_bus::ipc::{RunBus, RunNode};
use twinlayer_bus::registry::{RunInfo, alive, running};
use twinlayer_bus::transport::CallError;
use twinlayer_core::live::{Change, NewFollower};

use crate::cli::{AaAction, AddWhat, CtlAction, CtlArgs, DosAction};
use crate::{Exit, Invalid};

/// The run `wanted` names (its id, its folder's name or path), or the only one.
pub fn find(wanted: Option<&str>) -> anyhow::Result<RunInfo> {
    Ok(twinlayer_bus::registry::find(wanted)?)
}

/// A connection to a running orchestrator's control service, for as many
/// requests as its user makes (`ctl`, `monitor`, a joining role).
pub struct Session {
    run: RunInfo,
    // Dropped before the node it was opened on.
    client: ControlClient,
    _node: RunNode,
}

impl Session {
    /// Connects to `run` with a node named `name`.
    pub fn open(run: RunInfo, name: &str) -> anyhow::Result<Self> {
        let bus = RunBus::new(&run.run)?;
        let node = bus.named_node(name)?;
        let client = ControlClient::open(&node).map_err(|e| match e {
            CallError::NotRunning => {
                anyhow::anyhow!("run {} is not serving control requests (is it ending?)", run.folder)
            }
            e => e.into(),
        })?;
        Ok(Self { run, client, _node: node })
    }

    /// Sends `command` and returns its reply.
    pub fn request(&self, command: &Command, timeout: Duration) -> anyhow::Result<Reply> {
        let (folder, pid) = (&self.run.folder, self.run.pid);
        let bytes = self.client.call(&encode_command(command), timeout).map_err(|e| match e {
            CallError::Timeout(t) if !alive(pid) => {
                anyhow::anyhow!("no reply within {t:?}: the run's orchestrator (pid {pid}) is gone")
            }
            CallError::Timeout(t) => anyhow::anyhow!(
                "no reply within {t:?}: the orchestrator (pid {pid}) answers at step boundaries; is a step hanging?"
            ),
            CallError::NotRunning => anyhow::anyhow!("run {folder} ended before it replied"),
            e => e.into(),
        })?;
        Ok(decode_reply(&bytes)?)
    }
}

/// Runs `twinlayer ctl`.
pub fn run(args: &CtlArgs) -> anyhow::Result<Exit> {
    if matches!(args.action, CtlAction::Ls) {
        let runs = running();
        if runs.is_empty() {
            crate::say!("no twinlayer run is running");
        }
        for r in runs {
            crate::say!(
                "{}  {}  pid {}  {}",
                Path::new(&r.folder).file_name().map_or(r.folder.clone(), |n| n.to_string_lossy().into_owned()),
                r.scenario,
                r.pid,
                r.folder
            );
        }
        return Ok(Exit::Ok);
    }
    let command = match &args.action {
        CtlAction::Ls => unreachable!("answered above"),
        CtlAction::Status { .. } => Command::Status,
        CtlAction::Pause => Command::Pause,
        CtlAction::Resume => Command::Resume,
        CtlAction::Step { n } => Command::Step { steps: *n },
        CtlAction::Rate { hz } => Command::Rate { hz: hz.0 },
        CtlAction::Stop => Command::Stop,
        CtlAction::Kill { role, id } => Command::Kill {
            member: match (role.as_str(), id) {
                ("leader" | "attacker", None) => role.clone(),
                ("leader" | "attacker", Some(_)) => return Err(Invalid(format!("the {role} has no id")).into()),
                (_, Some(id)) => format!("{role}-{id}"),
                (_, None) => {
                    return Err(Invalid(format!("which {role}? give its follower id: `ctl kill {role} ID`")).into());
                }
            },
        },
        CtlAction::Dos { action: DosAction::Start { links, steps } } => {
            Command::Change(Change::DosStart { links: (!links.is_empty()).then(|| links.clone()), steps: *steps })
        }
        CtlAction::Dos { action: DosAction::Stop } => Command::Change(Change::DosStop),
        CtlAction::Aa { action: AaAction::Set { id, expr } } => {
            Command::Change(Change::AaSet { follower: *id, signal: expr.clone() })
        }
        CtlAction::Aa { action: AaAction::Clear { id } } => Command::Change(Change::AaClear { follower: *id }),
        CtlAction::Add { what: AddWhat::Follower(a) } => Command::Change(Change::AddFollower(NewFollower {
            id: a.id,
            plant: a.plant.clone(),
            twin: a.twin.clone(),
            hears: a.hears.clone(),
            pinned: a.pinned,
            y0: a.y0,
            twin_y0: a.twin_y0,
        })),
    };
    let run = find(args.run.as_deref())?;
    let session = Session::open(run, &format!("ctl-{}", std::process::id()))?;
    match session.request(&command, Duration::from_secs_f64(args.timeout))? {
        Ok(Answer::Status(status)) => {
            if matches!(args.action, CtlAction::Status { json: true }) {
                crate::say!("{}", serde_json::to_string_pretty(&status)?);
            } else {
                crate::say_raw!("{}", render_status(&status));
            }
            Ok(Exit::Ok)
        }
        Ok(Answer::Accepted { step, effect, warnings }) => {
            crate::say!("k = {step}: {effect}");
            for w in warnings {
                eprintln!("warning: {w}");
            }
            Ok(Exit::Ok)
        }
        Err(why) => Err(Invalid(format!("refused `{command}`: {why}")).into()),
    }
}

/// `ctl status` for a person.
pub fn render_status(s: &Status) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let pace = match s.rate {
        Some(hz) => format!("paced at {hz} steps/s"),
        None => "as fast as it goes".to_owned(),
    };
    let _ = writeln!(out, "run      {} ({} scenario, orchestrator pid {})", s.folder, s.scenario, s.pid);
    let _ = writeln!(
        out,
        "step     {} of {}, {}, {pace} (measured {:.1} steps/s), window {}, epoch {}",
        s.step,
        s.steps,
        if s.paused { "PAUSED" } else { "running" },
        s.measured_rate,
        s.window,
        s.epoch
    );
    let _ = writeln!(
        out,
        "attacks  {}",
        if s.attacks.is_empty() { "none".to_owned() } else { s.attacks.join("\n         ") }
    );
    if !s.pending.is_empty() {
        let _ = writeln!(out, "pending  {}", s.pending.join("\n         "));
    }
    let _ = writeln!(out, "\n{:<12} {:>8} {:>12} {:>10}", "member", "pid", "incarnation", "last step");
    for m in &s.members {
        let _ = writeln!(out, "{:<12} {:>8} {:>12} {:>10}", m.member, m.pid, m.incarnation, m.last_step);
    }
    if !s.events.is_empty() {
        let _ = writeln!(out, "\nlast events\n  {}", s.events.join("\n  "));
    }
    out
}
