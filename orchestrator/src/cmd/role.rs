//! `twinlayer leader|twin|agent|attacker`: one role of a running system, as
//! the orchestrator starts it (advanced usage: a person can start one by hand
//! the same way).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use twinlayer_bus::ipc::{IpcEndpoint, RunBus};
use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::mailbox::WaitError;
use twinlayer_bus::msg::{Member, Role};
use twinlayer_bus::role::{Grants, RoleError};
use twinlayer_core::scenario::{self, Overrides};

use crate::Exit;
use crate::cli::RoleArgs;
use crate::control::{Answer, Command, Join, JoinPart};
use crate::runtime;

/// Test hook: `TWINLAYER_FAULT=hang:agent-2:5` makes that member hang before
/// computing step 5 (`crash:…` makes it exit). Used by the end-to-end tests
/// of deadlines and dead members; never set in normal use.
pub const FAULT_ENV: &str = "TWINLAYER_FAULT";

struct Fault {
    hang: bool,
    member: Member,
    step: u64,
}

fn fault_for(me: Member) -> Option<Fault> {
    let spec = std::env::var(FAULT_ENV).ok()?;
    let mut parts = spec.split(':');
    let hang = match parts.next()? {
        "hang" => true,
        "crash" => false,
        _ => return None,
    };
    let member: Member = parts.next()?.parse().ok()?;
    let step = parts.next()?.parse().ok()?;
    (member == me).then_some(Fault { hang, member, step })
}

/// Runs one role until the orchestrator stops it, or exits when the
/// orchestrator is gone (its parent changed) or on SIGTERM.
pub fn run(role: Role, args: &RoleArgs) -> anyhow::Result<Exit> {
    let me = match role {
        Role::Twin | Role::Agent => {
            let id = args.id.ok_or_else(|| crate::Invalid(format!("`twinlayer {}` needs --id", role.name())))?;
            Member { role, id }
        }
        _ => Member { role, id: 0 },
    };
    let load = |path: &std::path::Path| -> anyhow::Result<(scenario::Scenario, Option<usize>)> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scenario {}", path.display()))?;
        let s = scenario::load(&path.display().to_string(), &text, &Overrides::default())?;
        let index = match role {
            Role::Twin | Role::Agent => Some(
                s.topology
                    .index_of(me.id)
                    .ok_or_else(|| crate::Invalid(format!("follower {} is not in the scenario", me.id)))?,
            ),
            _ => None,
        };
        Ok((s, index))
    };
    let terminate = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&terminate))?;
    // Only the first incarnation misbehaves: a respawned member runs normally.
    let fault = if args.incarnation == 0 { fault_for(me) } else { None };
    if let Some(f) = &fault {
        tracing::warn!(member = %f.member, step = f.step, hang = f.hang, "test fault armed");
    }
    let (bus, mut mb, window, mut go_on): (RunBus, Mailbox<IpcEndpoint>, u64, Box<dyn FnMut() -> bool>);
    let (mut s, mut index);
    if args.join {
        // Started by hand: announce, then wait to be admitted. The
        // orchestrator is not our parent, so we watch its pid.
        let run = crate::cmd::ctl::find(Some(&args.run))?;
        bus = RunBus::new(&run.run)?;
        announce(&run, me, args)?;
        let ep = IpcEndpoint::open(bus.node(me)?, me, 0, JOINER_MAX_PAYLOAD)?;
        mb = Mailbox::new(ep, Duration::from_millis(100));
        window = run.window;
        let (terminate, pid) = (Arc::clone(&terminate), run.pid);
        go_on = Box::new(move || !terminate.load(Ordering::Relaxed) && crate::runtime::alive(pid));
        eprintln!("{me}: announced to run {}; waiting to be admitted at a step boundary", run.folder);
        let epoch = match mb.wait_match(None, &|_| false, &mut *go_on) {
            Err(WaitError::Reload { epoch, .. }) => epoch,
            Err(WaitError::Stopped) => {
                return Err(
                    crate::Invalid(format!("{me} was not admitted (the orchestrator refused its follower)")).into()
                );
            }
            Err(WaitError::Orphaned) => anyhow::bail!("{me}: the run ended before admitting it"),
            Err(e) => return Err(e.into()),
            Ok(_) => unreachable!("nothing is wanted"),
        };
        (s, index) = load(&runtime::epoch_scenario_path(&bus, epoch))?;
        eprintln!("{me}: admitted (epoch {epoch})");
    } else {
        let path = args.scenario.as_deref().expect("clap requires --scenario without --join");
        (s, index) = load(path)?;
        bus = RunBus::new(&args.run)?;
        let ep = IpcEndpoint::open(bus.node(me)?, me, args.incarnation, runtime::max_payload(&s))?;
        mb = Mailbox::new(ep, Duration::from_millis(100));
        mb.set_epoch(args.epoch);
        window = args.window;
        let parent = std::os::unix::process::parent_id();
        let terminate = Arc::clone(&terminate);
        go_on = Box::new(move || !terminate.load(Ordering::Relaxed) && std::os::unix::process::parent_id() == parent);
    }
    mb.keep_history(window + 3);
    let mut faulty = FaultyMailbox { mb: &mut mb, fault };
    loop {
        let grants = Grants::new(window > 1);
        let result = match (role, index) {
            (Role::Leader, _) => twinlayer_leader::run(&s, grants, faulty.get(), &mut go_on),
            (Role::Attacker, _) => twinlayer_attacker::run(&s, grants, faulty.get(), &mut go_on),
            (Role::Twin, Some(i)) => twinlayer_twin::run(&s, i, grants, faulty.get(), &mut go_on),
            (Role::Agent, Some(i)) => twinlayer_agent::run(&s, i, grants, faulty.get(), &mut go_on),
            _ => unreachable!("checked above"),
        };
        match result {
            // The model changed: the same process, mailbox and all, goes on
            // under the new epoch's scenario from the state handed back.
            Err(RoleError::Reload { epoch, from }) => {
                tracing::debug!(member = %me, epoch, from, "loading the changed scenario");
                (s, index) = load(&runtime::epoch_scenario_path(&bus, epoch))?;
            }
            // SIGTERM: stopped as asked.
            Err(_) if terminate.load(Ordering::Relaxed) => return Ok(Exit::Ok),
            r => {
                r.with_context(|| format!("{me} stopped"))?;
                return Ok(Exit::Ok);
            }
        }
    }
}

/// The longest payload a joiner sends (its state, one output): small, fixed.
const JOINER_MAX_PAYLOAD: usize = 64;

/// Tells the run's orchestrator that `me` was started by hand to join it.
fn announce(run: &crate::runtime::RunInfo, me: Member, args: &RoleArgs) -> anyhow::Result<()> {
    let need = |what: &str, v: &Option<String>| {
        v.clone().ok_or_else(|| crate::Invalid(format!("`twinlayer {} --join` needs --{what}", me.role.name())))
    };
    let part = match me.role {
        Role::Twin => JoinPart::Twin {
            model: need("model", &args.model)?,
            hears: args.hears.clone(),
            pinned: args.pinned,
            y0: args.y0,
        },
        Role::Agent => JoinPart::Agent {
            plant: need("plant", &args.plant)?,
            y0: args.y0,
            hears: args.hears.clone(),
            pinned: args.pinned,
        },
        _ => {
            return Err(crate::Invalid(format!(
                "only twins and agents join a running system, not the {}",
                me.role.name()
            ))
            .into());
        }
    };
    let session = crate::cmd::ctl::Session::open(run.clone(), &format!("join-{me}"))?;
    let join = Command::Join(Join { member: me.to_string(), pid: std::process::id(), part });
    match session.request(&join, Duration::from_secs(10))? {
        Ok(Answer::Accepted { effect, .. }) => {
            eprintln!("{me}: {effect}");
            Ok(())
        }
        Ok(other) => anyhow::bail!("unexpected reply to a join: {other:?}"),
        Err(why) => Err(crate::Invalid(format!("{me} cannot join: {why}")).into()),
    }
}

/// Arms the test fault at the start of its step.
struct FaultyMailbox<'a> {
    mb: &'a mut Mailbox<IpcEndpoint>,
    fault: Option<Fault>,
}

impl FaultyMailbox<'_> {
    fn get(&mut self) -> &mut Mailbox<IpcEndpoint> {
        if let Some(f) = self.fault.take() {
            let (hang, step) = (f.hang, f.step);
            self.mb.on_step(Box::new(move |k| {
                if k == step {
                    if hang {
                        loop {
                            std::thread::sleep(Duration::from_secs(3600));
                        }
                    }
                    std::process::exit(70);
                }
            }));
        }
        self.mb
    }
}
