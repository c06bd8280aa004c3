//! `twinlayer ctl`: talks to a running orchestrator over its control service.
//!
//! Runs are found through the `run.json` each orchestrator writes into its
//! run's private folder under the runs' root (`/dev/shm/twinlayer-<uid>/`
//! unless `$XDG_RUNTIME_DIR` is set: see `twinlayer_ipc::root_base`) — owner-only, like the
//! run's shared memory, so only the user who started a run can reach it.

use std::path::Path;
use std::time::Duration;

use clap::{Args, Subcommand};
use twinlayer_control::ControlClient;
use twinlayer_core::attacker::Link;
use twinlayer_core::live::{Change, LinkTamper, NewFollower, READING_ATTACK_KINDS, ReadingTamper};
use twinlayer_ipc::registry::{RunInfo, alive, running};
use twinlayer_ipc::{RunBus, RunNode};
use twinlayer_wire::control::codec::{decode_reply, encode_command};
use twinlayer_wire::control::{Answer, Command, Reply, Status};
use twinlayer_wire::transport::CallError;

use crate::cli::BadValue;
use crate::cmd::run::parse_rate;
use crate::{Exit, Invalid};

/// `twinlayer ctl`.
#[derive(Debug, Clone, Args)]
pub struct CtlArgs {
    /// The run: its id, its folder's name or its folder's path (default: the
    /// only one running; `ctl ls` lists them).
    #[arg(long, global = true)]
    pub run: Option<String>,
    /// Seconds to wait for the orchestrator's reply.
    #[arg(long, global = true, default_value_t = 5.0, value_parser = parse_timeout)]
    pub timeout: f64,
    /// The command.
    #[command(subcommand)]
    pub action: CtlAction,
}

fn parse_timeout(s: &str) -> Result<f64, BadValue> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 3600.0 => Ok(v),
        _ => Err(BadValue::Timeout(s.to_owned())),
    }
}

/// What `twinlayer ctl` asks.
#[derive(Debug, Clone, Subcommand)]
pub enum CtlAction {
    /// List this user's running systems.
    Ls,
    /// The members (role, id, pid, incarnation, last step), step, rate,
    /// attacks in force, the detectors' alarms up and the last events.
    Status {
        /// Print it as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Stop granting steps at the next boundary.
    Pause,
    /// Go on after `pause`.
    Resume,
    /// Compute N steps, then pause.
    Step {
        /// How many steps.
        #[arg(value_parser = clap::value_parser!(u64).range(1..))]
        n: u64,
    },
    /// Pace the run: HZ steps per second, or `max` for as fast as it goes.
    Rate {
        /// Steps per second, or `max`.
        #[arg(value_parser = parse_live_rate)]
        hz: LiveRate,
    },
    /// End the run at the next boundary; the record so far is written (exit 0).
    Stop,
    /// Kill a member's process with SIGKILL; the fault policy (`--on-fault`)
    /// then respawns it, or ends the run.
    Kill {
        /// leader, attacker, twin or agent.
        #[arg(value_parser = ["leader", "attacker", "twin", "agent"])]
        role: String,
        /// The follower id (twin and agent).
        id: Option<u32>,
    },
    /// DoS on the twin layer's links, from the next step not yet granted.
    Dos {
        /// Start or stop.
        #[command(subcommand)]
        action: DosAction,
    },
    /// Actuation attacks χ_i, from the next step not yet granted.
    Aa {
        /// Set or clear.
        #[command(subcommand)]
        action: AaAction,
    },
    /// Attacks on links beyond the paper — false data, replay, delay,
    /// random loss — from the next step not yet granted, e.g.
    /// `ctl attack fdi --links 0->1 --value 'v + 0.3' --for 200`.
    Attack {
        /// Which attack, or stop.
        #[command(subcommand)]
        action: AttackAction,
    },
    /// Add a member to the running system, from the next step not yet granted.
    Add {
        /// What to add.
        #[command(subcommand)]
        what: AddWhat,
    },
}

/// `ctl add`.
#[derive(Debug, Clone, Subcommand)]
pub enum AddWhat {
    /// A follower: its twin and agent processes are started, it hears the
    /// followers given (and the leader with --pinned), and its rows appear in
    /// trajectory.csv from its first step.
    Follower(AddFollowerArgs),
}

/// `ctl add follower`.
#[derive(Debug, Clone, Args)]
pub struct AddFollowerArgs {
    /// Its id (not in the run).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub id: u32,
    /// Its plant y(k+1) = f(y, u, k).
    #[arg(long)]
    pub plant: String,
    /// Its twin's model ỹ(k+1) = f̃(y, u, k) (needed with the twin layer).
    #[arg(long)]
    pub twin: Option<String>,
    /// The followers it hears, comma-separated (the leader: --pinned).
    #[arg(long, value_delimiter = ',')]
    pub hears: Vec<u32>,
    /// It hears the leader.
    #[arg(long)]
    pub pinned: bool,
    /// y at the step it joins (its first recorded value).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub y0: f64,
    /// ỹ at the step it joins (its first recorded value).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub twin_y0: f64,
    /// Run its twin and agent on this host of the run's hosts file (by
    /// default: where the file's globs put `twin-ID` and `agent-ID`, else
    /// the orchestrator's host).
    #[arg(long, value_name = "NAME")]
    pub host: Option<String>,
}

/// A pace: so many steps per second, or as fast as the system goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveRate(pub Option<f64>);

fn parse_live_rate(s: &str) -> Result<LiveRate, BadValue> {
    if s == "max" {
        return Ok(LiveRate(None));
    }
    parse_rate(s).map(|hz| LiveRate(Some(hz)))
}

/// `ctl dos`.
#[derive(Debug, Clone, Subcommand)]
pub enum DosAction {
    /// Start DoS: on every link (the paper's), or on the links given. With an
    /// energy bound in the scenario it lasts at most what Assumption 5 allows.
    Start {
        /// Only these links, as J->I (follower I hears J; 0 is the leader), comma-separated.
        #[arg(long, value_delimiter = ',', value_parser = str::parse::<twinlayer_core::attacker::Link>)]
        links: Vec<twinlayer_core::attacker::Link>,
        /// For N steps (default: to the end of the run).
        #[arg(long = "for", value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
    },
    /// Stop every DoS on at the next step (scheduled ones later stay).
    Stop,
}

/// The links and the length of a `ctl attack`.
#[derive(Debug, Clone, Args)]
pub struct AttackOn {
    /// The links, as J->I (follower I hears J; 0 is the leader), comma-separated; quote them in a shell.
    #[arg(long, value_delimiter = ',', value_parser = str::parse::<Link>, required = true)]
    links: Vec<Link>,
    /// For N steps (default: to the end of the run).
    #[arg(long = "for", value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    lasting: Option<u64>,
}

/// The followers and the length of a `ctl attack sensor|reference`.
#[derive(Debug, Clone, Args)]
pub struct ReadingsOn {
    /// Whose readings: follower ids, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    followers: Vec<u32>,
    /// For N steps (default: to the end of the run).
    #[arg(long = "for", value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    lasting: Option<u64>,
}

/// Every kind `ctl attack stop --kind` takes.
fn attack_kinds() -> Vec<&'static str> {
    let live = twinlayer_core::live::LINK_ATTACK_KINDS.iter();
    live.chain(twinlayer_core::live::READING_ATTACK_KINDS).copied().collect()
}

/// `ctl attack`.
#[derive(Debug, Clone, Subcommand)]
pub enum AttackAction {
    /// False data: the links carry VALUE instead, an expression in `v` (the
    /// true value), `k` and `t` (steps since it began): 'v + 0.3', '1.5*v'.
    Fdi {
        /// The links and how long.
        #[command(flatten)]
        on: AttackOn,
        /// a(k, t, v).
        #[arg(long)]
        value: String,
    },
    /// Replay: the links carry again what they carried over FROM:UNTIL
    /// (steps before now), once, or over and over with --loop.
    Replay {
        /// The links and how long.
        #[command(flatten)]
        on: AttackOn,
        /// The recorded steps FROM:UNTIL.
        #[arg(long, value_parser = parse_record)]
        record: [u64; 2],
        /// Play the recording over and over.
        #[arg(long = "loop")]
        looped: bool,
    },
    /// Delay: the links' values arrive STEPS late: a whole number, or an
    /// expression in `k`, `t` whose value is one ('2 + 3*step(t - 50)').
    Delay {
        /// The links and how long.
        #[command(flatten)]
        on: AttackOn,
        /// d(k, t), 0 to 1000.
        #[arg(long)]
        steps: String,
    },
    /// Random loss: each message of the links dropped with probability P
    /// (drawn from the seed, link and step: the same in a replay).
    Loss {
        /// The links and how long.
        #[command(flatten)]
        on: AttackOn,
        /// The probability, 0 to 1.
        #[arg(long, value_parser = parse_probability)]
        p: f64,
    },
    /// Sensor attack: the controllers of the followers read VALUE instead of
    /// their output, an expression in `y` (the true output), `k` and `t`
    /// ('y + 0.1'); their plants are untouched. The run must pass readings
    /// through the adversary (`through_adversary = true` under [attack]).
    Sensor {
        /// The followers and how long.
        #[command(flatten)]
        on: ReadingsOn,
        /// s(k, t, y).
        #[arg(long)]
        value: String,
    },
    /// Attack on twin i's reference to agent i (the TL→CPL link): false data
    /// (--value, in `v`, `k`, `t`) or nothing at all (--cut: the agent holds
    /// its last reference). The run must pass readings through the adversary.
    Reference {
        /// The followers and how long.
        #[command(flatten)]
        on: ReadingsOn,
        /// a(k, t, v).
        #[arg(long, required_unless_present = "cut", conflicts_with = "cut")]
        value: Option<String>,
        /// Nothing arrives.
        #[arg(long)]
        cut: bool,
    },
    /// End attacks on now: on links (every one, of one kind, or on the links
    /// given), or on readings (--kind sensor|reference, --followers, or --readings for both).
    Stop {
        /// Only attacks of this kind.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(attack_kinds()))]
        kind: Option<String>,
        /// Only on these links, comma-separated.
        #[arg(long, value_delimiter = ',', value_parser = str::parse::<Link>, conflicts_with_all = ["followers", "readings"])]
        links: Vec<Link>,
        /// Only the attacks on these followers' readings, comma-separated.
        #[arg(long, value_delimiter = ',')]
        followers: Vec<u32>,
        /// Every attack on readings (sensors and references).
        #[arg(long, conflicts_with = "kind")]
        readings: bool,
    },
}

fn parse_record(s: &str) -> Result<[u64; 2], BadValue> {
    let bad = || BadValue::Record(s.to_owned());
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    match (a.trim().parse::<u64>(), b.trim().parse::<u64>()) {
        (Ok(a), Ok(b)) if 1 <= a && a < b => Ok([a, b]),
        _ => Err(bad()),
    }
}

fn parse_probability(s: &str) -> Result<f64, BadValue> {
    match s.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        _ => Err(BadValue::Probability(s.to_owned())),
    }
}

impl AttackAction {
    /// The change it asks for.
    fn change(&self) -> Change {
        let attack = |attack, on: &AttackOn| Change::Attack { attack, links: on.links.clone(), steps: on.lasting };
        let reading =
            |attack, on: &ReadingsOn| Change::Reading { attack, followers: on.followers.clone(), steps: on.lasting };
        match self {
            Self::Fdi { on, value } => attack(LinkTamper::Fdi { value: value.clone() }, on),
            Self::Replay { on, record, looped } => attack(LinkTamper::Replay { record: *record, looped: *looped }, on),
            Self::Delay { on, steps } => attack(LinkTamper::Delay { steps: steps.clone() }, on),
            Self::Loss { on, p } => attack(LinkTamper::Loss { p: *p }, on),
            Self::Sensor { on, value } => reading(ReadingTamper::Sensor { value: value.clone() }, on),
            Self::Reference { on, value: Some(value), .. } => {
                reading(ReadingTamper::Reference { value: value.clone() }, on)
            }
            Self::Reference { on, value: None, .. } => reading(ReadingTamper::Cut, on),
            Self::Stop { kind, links, followers, readings } => {
                let on_readings = kind.as_deref().is_some_and(|k| READING_ATTACK_KINDS.contains(&k));
                if on_readings || *readings || !followers.is_empty() {
                    Change::ReadingStop {
                        kind: kind.clone(),
                        followers: (!followers.is_empty()).then(|| followers.clone()),
                    }
                } else {
                    Change::AttackStop { kind: kind.clone(), links: (!links.is_empty()).then(|| links.clone()) }
                }
            }
        }
    }
}

/// `ctl aa`.
#[derive(Debug, Clone, Subcommand)]
pub enum AaAction {
    /// From the next step on, χ_ID = EXPR, in `k` (the step) and `t` (steps
    /// since this command took effect), e.g. '0.05*t' or '0.2*sin(t/10)'.
    Set {
        /// The follower.
        id: u32,
        /// The signal.
        expr: String,
        /// θ, a multiplicative attack beside χ (beyond the paper): ū = (1 + θ)·u + χ,
        /// an expression in `k` and `t`, e.g. '0.001*t'.
        #[arg(long)]
        gain: Option<String>,
    },
    /// From the next step on, no actuation attack on follower ID.
    Clear {
        /// The follower.
        id: u32,
    },
}

/// The run `wanted` names (its id, its folder's name or path), or the only one.
pub fn find(wanted: Option<&str>) -> anyhow::Result<RunInfo> {
    // Runs are found only in a folder of this user's own.
    twinlayer_ipc::secure_root()?;
    Ok(twinlayer_ipc::registry::find(wanted)?)
}

/// How long a `ctl` waits for a client slot of the control service.
const CLIENT_SLOT_WAIT: Duration = Duration::from_secs(5);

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
        // Every client slot taken (as many `ctl`s at once as the service
        // holds): slots free as those calls end, so it tries again a while.
        let until = std::time::Instant::now() + CLIENT_SLOT_WAIT;
        let opened = loop {
            match ControlClient::open(&node) {
                Err(CallError::TooManyClients(_)) if std::time::Instant::now() < until => {
                    std::thread::sleep(Duration::from_millis(10 + u64::from(std::process::id() % 20)));
                }
                other => break other,
            }
        };
        let client = match opened {
            Ok(c) => c,
            Err(CallError::NotRunning) => {
                // The run ended as this node was made: what the node made of
                // the run's files (iceoryx2's node counter) is removed again
                // once nothing of the run is alive.
                drop(node);
                if !bus.in_use() {
                    bus.remove_files();
                }
                anyhow::bail!("run {} is not serving control requests (is it ending?)", run.folder);
            }
            Err(e) => return Err(e.into()),
        };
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
        return list();
    }
    match ask(args)? {
        Answer::Status(status) => {
            if matches!(args.action, CtlAction::Status { json: true }) {
                crate::say!("{}", serde_json::to_string_pretty(&status)?);
            } else {
                crate::say_raw!("{}", render_status(&status));
            }
        }
        Answer::Accepted { step, effect, warnings } => {
            crate::say!("k = {step}: {effect}");
            for w in warnings {
                eprintln!("warning: {w}");
            }
        }
    }
    Ok(Exit::Ok)
}

/// Sends the command of `args` (any but `ls`) to its run and returns the
/// answer; a refusal is the error (the Python package's `Run` asks this way).
pub fn ask(args: &CtlArgs) -> anyhow::Result<Answer> {
    let command = match &args.action {
        CtlAction::Ls => return Err(Invalid("`ls` asks no run: it lists them".into()).into()),
        action => command(action)?,
    };
    let run = find(args.run.as_deref())?;
    let session = Session::open(run, &format!("ctl-{}", std::process::id()))?;
    if let CtlAction::Add { what: AddWhat::Follower(AddFollowerArgs { id, host: Some(host), .. }) } = &args.action {
        let place = Command::Place { follower: *id, host: host.clone() };
        if let Err(why) = session.request(&place, Duration::from_secs_f64(args.timeout))? {
            return Err(Invalid(format!("refused `{place}`: {why}")).into());
        }
    }
    session
        .request(&command, Duration::from_secs_f64(args.timeout))?
        .map_err(|why| Invalid(format!("refused `{command}`: {why}")).into())
}

/// `ctl ls`: this user's running systems, one a line.
fn list() -> anyhow::Result<Exit> {
    twinlayer_ipc::secure_root()?;
    let runs = running();
    if runs.is_empty() {
        crate::say!("no twinlayer run is running");
    }
    for r in runs {
        let hosts = if r.hosts.is_empty() { String::new() } else { format!("  hosts {}", r.hosts.join(",")) };
        crate::say!(
            "{}  {}  pid {}  {}{hosts}",
            Path::new(&r.folder).file_name().map_or(r.folder.clone(), |n| n.to_string_lossy().into_owned()),
            r.scenario,
            r.pid,
            r.folder
        );
    }
    Ok(Exit::Ok)
}

/// The control command `action` sends (any but `ls`, which sends none).
fn command(action: &CtlAction) -> Result<Command, Invalid> {
    Ok(match action {
        CtlAction::Ls => unreachable!("ls sends no command"),
        CtlAction::Status { .. } => Command::Status,
        CtlAction::Pause => Command::Pause,
        CtlAction::Resume => Command::Resume,
        CtlAction::Step { n } => Command::Step { steps: *n },
        CtlAction::Rate { hz } => Command::Rate { hz: hz.0 },
        CtlAction::Stop => Command::Stop,
        CtlAction::Kill { role, id } => Command::Kill {
            member: match (role.as_str(), id) {
                ("leader" | "attacker", None) => role.clone(),
                ("leader" | "attacker", Some(_)) => return Err(Invalid(format!("the {role} has no id"))),
                (_, Some(id)) => format!("{role}-{id}"),
                (_, None) => return Err(Invalid(format!("which {role}? give its follower id: `ctl kill {role} ID`"))),
            },
        },
        CtlAction::Dos { action: DosAction::Start { links, steps } } => {
            Command::Change(Change::DosStart { links: (!links.is_empty()).then(|| links.clone()), steps: *steps })
        }
        CtlAction::Dos { action: DosAction::Stop } => Command::Change(Change::DosStop),
        CtlAction::Aa { action: AaAction::Set { id, expr, gain } } => {
            Command::Change(Change::AaSet { follower: *id, signal: expr.clone(), gain: gain.clone() })
        }
        CtlAction::Aa { action: AaAction::Clear { id } } => Command::Change(Change::AaClear { follower: *id }),
        CtlAction::Attack { action } => Command::Change(action.change()),
        CtlAction::Add { what: AddWhat::Follower(a) } => Command::Change(Change::AddFollower(NewFollower {
            id: a.id,
            plant: a.plant.clone(),
            twin: a.twin.clone(),
            hears: a.hears.clone(),
            pinned: a.pinned,
            y0: a.y0,
            twin_y0: a.twin_y0,
        })),
    })
}

/// How many alarms `ctl status` lists one by one (`--json` has them all).
const STATUS_ALARMS: usize = 4;

/// The first `shown` of the alarms up, then `+N more` for the rest.
pub fn alarms_shown(alarms: &[String], shown: usize) -> Vec<String> {
    let mut out: Vec<String> = alarms.iter().take(shown).cloned().collect();
    if alarms.len() > shown {
        out.push(format!("+{} more", alarms.len() - shown));
    }
    out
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
    if !s.alarms.is_empty() {
        let _ = writeln!(out, "alarms   {}", alarms_shown(&s.alarms, STATUS_ALARMS).join("\n         "));
    }
    if !s.pending.is_empty() {
        let _ = writeln!(out, "pending  {}", s.pending.join("\n         "));
    }
    // The host column only for a run placed on several hosts.
    let hosts = s.members.iter().any(|m| m.host.is_some());
    let host =
        |h: &Option<String>| if hosts { format!("  {}", h.as_deref().unwrap_or("(here)")) } else { String::new() };
    let _ = writeln!(
        out,
        "\n{:<12} {:>8} {:>12} {:>10}{}",
        "member",
        "pid",
        "incarnation",
        "last step",
        if hosts { "  host" } else { "" }
    );
    for m in &s.members {
        let _ =
            writeln!(out, "{:<12} {:>8} {:>12} {:>10}{}", m.member, m.pid, m.incarnation, m.last_step, host(&m.host));
    }
    if !s.events.is_empty() {
        let _ = writeln!(out, "\nlast events\n  {}", s.events.join("\n  "));
    }
    out
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory, Parser};

    use super::*;
    use crate::cli::{Cli, Command as Cmd};

    /// Guards the command line's definition as clap checks it (two options
    /// of one id once made `ctl attack delay` unusable).
    #[test]
    fn the_command_line_is_well_formed() {
        Cli::command().debug_assert();
    }

    /// The change `twinlayer ctl ARGS` asks for.
    fn change(args: &[&str]) -> Change {
        let cli =
            Cli::try_parse_from([&["twinlayer", "ctl"], args].concat()).unwrap_or_else(|e| panic!("{args:?}: {e}"));
        match cli.command {
            Some(Cmd::Ctl(CtlArgs { action: CtlAction::Attack { action }, .. })) => action.change(),
            Some(Cmd::Ctl(CtlArgs { action: CtlAction::Aa { action: AaAction::Set { id, expr, gain } }, .. })) => {
                Change::AaSet { follower: id, signal: expr, gain }
            }
            other => panic!("{other:?}"),
        }
    }

    /// Guards each `ctl attack` form: what it parses to, and that its
    /// change reads back from its own words (events.jsonl shows them).
    #[test]
    fn ctl_attack_forms_parse_to_their_changes() {
        let l = |s: &str| s.parse::<Link>().unwrap();
        let cases = [
            (
                &["attack", "fdi", "--links", "0->1,3->2", "--value", "v + 0.3", "--for", "20"][..],
                Change::Attack {
                    attack: LinkTamper::Fdi { value: "v + 0.3".into() },
                    links: vec![l("0->1"), l("3->2")],
                    steps: Some(20),
                },
            ),
            (
                &["attack", "replay", "--links", "0->1", "--record", "100:200", "--loop"],
                Change::Attack {
                    attack: LinkTamper::Replay { record: [100, 200], looped: true },
                    links: vec![l("0->1")],
                    steps: None,
                },
            ),
            (
                &["attack", "delay", "--links", "4->1", "--steps", "3", "--for", "100"],
                Change::Attack {
                    attack: LinkTamper::Delay { steps: "3".into() },
                    links: vec![l("4->1")],
                    steps: Some(100),
                },
            ),
            (
                &["attack", "loss", "--links", "4->1", "--p", "0.25"],
                Change::Attack { attack: LinkTamper::Loss { p: 0.25 }, links: vec![l("4->1")], steps: None },
            ),
            (
                &["attack", "stop", "--kind", "delay", "--links", "4->1"],
                Change::AttackStop { kind: Some("delay".into()), links: Some(vec![l("4->1")]) },
            ),
            (&["attack", "stop"], Change::AttackStop { kind: None, links: None }),
            (
                &["attack", "sensor", "--followers", "3", "--value", "y + 0.1", "--for", "150"],
                Change::Reading {
                    attack: ReadingTamper::Sensor { value: "y + 0.1".into() },
                    followers: vec![3],
                    steps: Some(150),
                },
            ),
            (
                &["attack", "reference", "--followers", "2,4", "--value", "v + 0.2"],
                Change::Reading {
                    attack: ReadingTamper::Reference { value: "v + 0.2".into() },
                    followers: vec![2, 4],
                    steps: None,
                },
            ),
            (
                &["attack", "reference", "--followers", "4", "--cut", "--for", "50"],
                Change::Reading { attack: ReadingTamper::Cut, followers: vec![4], steps: Some(50) },
            ),
            (
                &["attack", "stop", "--kind", "sensor", "--followers", "3"],
                Change::ReadingStop { kind: Some("sensor".into()), followers: Some(vec![3]) },
            ),
            (&["attack", "stop", "--followers", "2"], Change::ReadingStop { kind: None, followers: Some(vec![2]) }),
            (&["attack", "stop", "--readings"], Change::ReadingStop { kind: None, followers: None }),
            (
                &["aa", "set", "2", "0.02*k", "--gain", "0.001*t"],
                Change::AaSet { follower: 2, signal: "0.02*k".into(), gain: Some("0.001*t".into()) },
            ),
        ];
        for (args, want) in cases {
            assert_eq!(change(args), want, "{args:?}");
            let words = want.to_string();
            let again: Vec<String> = shell_words(&words);
            let again: Vec<&str> = again.iter().map(String::as_str).collect();
            assert_eq!(change(&again), want, "{words}");
        }
        for bad in [
            &["attack", "replay", "--links", "0->1", "--record", "200:100"][..],
            &["attack", "loss", "--links", "0->1", "--p", "1.5"],
            &["attack", "fdi", "--value", "v"],
            &["attack", "stop", "--kind", "dos"],
            &["attack", "reference", "--followers", "2"],
            &["attack", "reference", "--followers", "2", "--cut", "--value", "v"],
            &["attack", "sensor", "--value", "y"],
            &["attack", "stop", "--links", "0->1", "--followers", "1"],
        ] {
            assert!(Cli::try_parse_from([&["twinlayer", "ctl"], bad].concat()).is_err(), "{bad:?} was taken");
        }
    }

    /// Splits a change's words as a shell would, for the quoting its
    /// `Display` uses (single quotes).
    fn shell_words(s: &str) -> Vec<String> {
        let mut out = Vec::new();
        let mut word = String::new();
        let mut quoted = false;
        for c in s.chars() {
            match c {
                '\'' => quoted = !quoted,
                ' ' if !quoted => {
                    if !word.is_empty() {
                        out.push(std::mem::take(&mut word));
                    }
                }
                c => word.push(c),
            }
        }
        if !word.is_empty() {
            out.push(word);
        }
        out
    }
}
