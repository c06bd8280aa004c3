//! `twinlayer leader|twin|agent|attacker`: one role of a running system, as
//! the orchestrator starts it (advanced usage: a person can start one by hand
//! the same way).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;
use twinlayer_bus::ipc::{IpcEndpoint, RunBus};
use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::{Member, Role};
use twinlayer_bus::role::{Grants, RoleError};
use twinlayer_core::scenario::{self, Overrides};

use crate::Exit;
use crate::cli::RoleArgs;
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
    let (mut s, mut index) = load(&args.scenario)?;
    let bus = RunBus::new(&args.run)?;
    let ep = IpcEndpoint::open(bus.node(me)?, me, args.incarnation, runtime::max_payload(&s))?;
    let mut mb = Mailbox::new(ep, Duration::from_millis(100));
    mb.keep_history(args.window + 3);
    mb.set_epoch(args.epoch);

    let terminate = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&terminate))?;
    let parent = std::os::unix::process::parent_id();
    // Only the first incarnation misbehaves: a respawned member runs normally.
    let fault = if args.incarnation == 0 { fault_for(me) } else { None };
    let mut go_on = || !terminate.load(Ordering::Relaxed) && std::os::unix::process::parent_id() == parent;
    if let Some(f) = &fault {
        tracing::warn!(member = %f.member, step = f.step, hang = f.hang, "test fault armed");
    }
    let mut faulty = FaultyMailbox { mb: &mut mb, fault };
    loop {
        let grants = Grants::new(args.window > 1);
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
