//! How a member process is started: the one definition of its flags. The
//! orchestrator and the host daemons write them ([`Flags::command`]); the
//! role process reads them back with the same struct (a clap `Args`), so
//! the two cannot drift, and the window is checked by the protocol on both
//! sides ([`parse_window`]).

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::protocol::{BadWindow, Protocol};

use crate::supervisor::Start;

/// Why a `--window` is refused. (Its text is all a command line shows: the
/// cause is in it.)
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WindowError {
    /// Not a whole number.
    #[error("not a whole number of steps: {0}")]
    NotANumber(std::num::ParseIntError),
    /// A number of steps the protocol does not run.
    #[error(transparent)]
    Bad(#[from] BadWindow),
}

/// A grant window W, as the protocol takes it (1: strict lockstep).
pub fn parse_window(text: &str) -> Result<u64, WindowError> {
    let w: u64 = text.parse().map_err(WindowError::NotANumber)?;
    // The window's bounds do not depend on the layers.
    Ok(Protocol::new(w, true)?.window())
}

/// What a member process runs: an executable and the arguments before the
/// role (`twinlayer agent …`, or `python3 -m twinlayer agent …` for the
/// Python package's members), and after its flags (`--python-plant F`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Program {
    /// The executable.
    pub exe: PathBuf,
    /// Arguments before the role's name.
    pub prefix: Vec<OsString>,
    /// Arguments after the role's flags.
    pub suffix: Vec<OsString>,
}

/// Environment variable naming the executable to start roles with (tests
/// set it to the built binary: in a test, the current executable is the
/// harness; the Python package sets it to its interpreter).
pub const ROLE_EXE_ENV: &str = "TWINLAYER_ROLE_EXE";

/// Environment variable with the arguments that come before the role's
/// name, split at whitespace (the Python package: `-m twinlayer`).
pub const ROLE_ARGS_ENV: &str = "TWINLAYER_ROLE_ARGS";

/// Environment variable naming the Python interpreter that runs members
/// whose model is a Python function (default `python3`, as found on PATH).
pub const PYTHON_ENV: &str = "TWINLAYER_PYTHON";

impl Program {
    /// An executable run as it is.
    pub fn exe(exe: PathBuf) -> Self {
        Self { exe, prefix: Vec::new(), suffix: Vec::new() }
    }

    /// The program that runs roles: `$TWINLAYER_ROLE_EXE` with
    /// `$TWINLAYER_ROLE_ARGS` before the role, else this executable.
    pub fn roles() -> std::io::Result<Self> {
        let Some(exe) = std::env::var_os(ROLE_EXE_ENV) else {
            return Ok(Self::exe(std::env::current_exe()?));
        };
        let prefix = std::env::var(ROLE_ARGS_ENV).unwrap_or_default().split_whitespace().map(OsString::from).collect();
        Ok(Self { exe: PathBuf::from(exe), prefix, suffix: Vec::new() })
    }

    /// The Python package's member whose model comes from `spec`
    /// (`FILE[:FUNCTION]`): `$TWINLAYER_PYTHON -m twinlayer ROLE …
    /// --python-plant SPEC` (`python3` by default; `python -m twinlayer`
    /// sets it to its own interpreter).
    pub fn python_plant(spec: &str) -> Self {
        let exe = std::env::var_os(PYTHON_ENV).map_or_else(|| PathBuf::from("python3"), PathBuf::from);
        Self { exe, prefix: vec!["-m".into(), "twinlayer".into()], suffix: vec!["--python-plant".into(), spec.into()] }
    }
}

/// How a member reaches the others.
#[derive(Debug, Clone, Copy)]
pub enum Via<'a> {
    /// iceoryx2 on one host, quiet sends as the protocol says.
    Ipc,
    /// iceoryx2 on host `host` (not the orchestrator's), whose gateway
    /// carries what goes to other hosts: every send rings
    /// ([`twinlayer_wire::protocol::Placement::Alone`]).
    Host(&'a str),
    /// Zenoh, every message, through the router at `router`: a Unix socket
    /// in the run's owner-only folder (`run --transport zenoh`).
    Zenoh {
        /// The router's endpoint.
        router: &'a str,
    },
}

/// The flags a member process is started with (`twinlayer ROLE …`).
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct Flags {
    /// The run id (the orchestrator passes it); for a twin or agent that
    /// joins by hand, also the run folder's name or path, as for `ctl --run`.
    #[arg(long)]
    pub run: String,
    /// The run's resolved scenario file (the orchestrator passes it; a twin
    /// or agent that joins by hand gets it from the run).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// The follower id (twins and agents).
    #[arg(long)]
    pub id: Option<u32>,
    /// This process's incarnation (bumped at each respawn).
    #[arg(long, default_value_t = 0)]
    pub incarnation: u32,
    /// The run's grant window W (1: strict lockstep).
    #[arg(long, value_name = "W", default_value_t = 1, value_parser = parse_window)]
    pub window: u64,
    /// The model's epoch the scenario file is of (0: the run's start).
    #[arg(long, default_value_t = 0)]
    pub epoch: u64,
    /// Talk over Zenoh through the router at this endpoint (the
    /// orchestrator's Unix socket, `unixsock-stream/PATH`, in the run's
    /// owner-only folder) instead of iceoryx2.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh: Option<String>,
    /// Started by the daemon of host NAME (`twinlayer host`): the run's
    /// iceoryx2 namespace is that host's, and every send rings the
    /// receiver's bell, quiet ones too (the host's gateway, which carries
    /// what goes to other hosts, is woken only by a ring).
    #[arg(long, value_name = "NAME", conflicts_with = "zenoh")]
    pub host: Option<String>,
}

impl Flags {
    /// The flags of `member` of run `run`, started `how` from `scenario`,
    /// reaching the others `via`.
    pub fn new(run: &str, scenario: &Path, member: Member, how: Start, via: Via<'_>) -> Self {
        let (zenoh, host) = match via {
            Via::Ipc => (None, None),
            Via::Host(name) => (None, Some(name.to_owned())),
            Via::Zenoh { router } => (Some(router.to_owned()), None),
        };
        Self {
            run: run.to_owned(),
            scenario: Some(scenario.to_owned()),
            id: matches!(member.role, Role::Twin | Role::Agent).then_some(member.id),
            incarnation: how.incarnation,
            window: how.window,
            epoch: how.epoch,
            zenoh,
            host,
        }
    }

    /// The flags, as [`Flags`] parses them back.
    pub fn argv(&self) -> Vec<OsString> {
        let mut argv: Vec<OsString> = vec!["--run".into(), self.run.clone().into()];
        let mut flag = |name: &str, value: OsString| {
            argv.push(format!("--{name}").into());
            argv.push(value);
        };
        if let Some(s) = &self.scenario {
            flag("scenario", s.clone().into());
        }
        if let Some(id) = self.id {
            flag("id", id.to_string().into());
        }
        flag("incarnation", self.incarnation.to_string().into());
        flag("window", self.window.to_string().into());
        flag("epoch", self.epoch.to_string().into());
        if let Some(z) = &self.zenoh {
            flag("zenoh", z.clone().into());
        }
        if let Some(h) = &self.host {
            flag("host", h.clone().into());
        }
        argv
    }

    /// The command that starts `role` with these flags from `program`, in a
    /// process group of its own: a terminal's Ctrl-C reaches the
    /// orchestrator only, which then stops everyone in order.
    pub fn command(&self, program: &Program, role: Role) -> Command {
        use std::os::unix::process::CommandExt as _;
        let mut cmd = Command::new(&program.exe);
        cmd.args(&program.prefix).arg(role.name()).args(self.argv()).args(&program.suffix);
        cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::inherit()).process_group(0);
        cmd
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser as _;

    use super::*;

    #[derive(clap::Parser)]
    struct Role {
        #[command(flatten)]
        launch: Flags,
    }

    fn parse(argv: &[OsString]) -> Result<Flags, clap::Error> {
        let args = std::iter::once(OsString::from("role")).chain(argv.iter().cloned());
        Role::try_parse_from(args).map(|r| r.launch)
    }

    /// Guards the one definition: whatever the orchestrator or a host
    /// daemon writes, the role process reads back as it was meant.
    #[test]
    fn what_is_written_is_read_back() {
        let path = Path::new("/run/x/scenario-1.toml");
        let members = [Member::LEADER, Member::ATTACKER, Member::twin(7), Member::agent(1 << 20)];
        let vias = [Via::Ipc, Via::Host("b"), Via::Zenoh { router: "unixsock-stream//run/x/zenoh.sock" }];
        for m in members {
            for via in vias {
                for (incarnation, epoch, window) in [(0, 0, 1), (3, 2, 8), (u32::MAX, u64::MAX, 64)] {
                    let launch = Flags::new("r-1", path, m, Start { incarnation, epoch, window }, via);
                    assert_eq!(parse(&launch.argv()).unwrap(), launch, "{m} via {via:?}");
                }
            }
        }
    }

    /// Guards the window's one check: the protocol's bounds, read from argv too.
    #[test]
    fn a_window_the_protocol_refuses_is_refused_on_the_command_line() {
        for w in ["0", "65", "-1", "eight"] {
            let argv: Vec<OsString> = ["--run", "r", "--window", w].map(OsString::from).to_vec();
            assert!(parse(&argv).is_err(), "--window {w} was taken");
        }
        let argv: Vec<OsString> = ["--run", "r", "--window", "64"].map(OsString::from).to_vec();
        assert_eq!(parse(&argv).unwrap().window, 64);
    }
}
