//! Where a run's processes go on this host's CPUs (DESIGN.md §8).
//!
//! A wake-up between two processes on the same vCPU costs a few µs here;
//! one that crosses to another vCPU costs tens (it wakes an idle vCPU). A
//! small system therefore runs fastest on one vCPU; a large one, whose
//! processes together need more CPU than one vCPU has, on all of them with
//! each follower's twin beside its agent, so that few wake-ups cross.
//! `--cpus auto` measures both hop costs on the machine at start and
//! predicts a step's time under each placement from the step's wake-ups
//! ([`wakeups`]); `--cpus LIST` places over the CPUs given; `--cpus os`
//! leaves it to the operating system.

use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rustix::thread::{CpuSet, sched_getaffinity, sched_setaffinity};
use serde::Serialize;
use twinlayer_core::scenario::Scenario;
use twinlayer_ipc::doorbell::{Doorbell, Woken};
use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::protocol::Protocol;

/// How a run places its processes on CPUs.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Cpus {
    /// Chosen by measurement at start ([`plan`]).
    #[default]
    Auto,
    /// Wherever the operating system puts them.
    Os,
    /// Over these CPUs: all on it if there is one; else the orchestrator,
    /// the leader and the adversary on the first, the followers spread over
    /// all, each twin beside its agent.
    List(Vec<usize>),
}

/// Why a `--cpus` is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CpusError {
    /// A part of the list is neither a CPU number nor a range of them.
    #[error("`{part}` is not a CPU number or range (say `auto`, `os`, or a list like 0,2-3)")]
    Syntax {
        /// The part, as given.
        part: String,
    },
    /// A CPU this process may not run on (its affinity excludes it).
    #[error("CPU {cpu} is not one this process may run on (it may run on {})", ranges(allowed))]
    NotAllowed {
        /// The CPU.
        cpu: usize,
        /// The CPUs it may run on.
        allowed: Vec<usize>,
    },
}

impl FromStr for Cpus {
    type Err = CpusError;

    /// `auto`, `os`, or a list of CPUs and ranges: `1`, `0,2`, `0-3`.
    fn from_str(s: &str) -> Result<Self, CpusError> {
        match s.trim() {
            "auto" => return Ok(Self::Auto),
            "os" => return Ok(Self::Os),
            _ => {}
        }
        let bad = |part: &str| CpusError::Syntax { part: part.to_owned() };
        let mut cpus = Vec::new();
        for part in s.split(',').map(str::trim) {
            let (from, to) = match part.split_once('-') {
                Some((a, b)) => (a.trim().parse().map_err(|_| bad(part))?, b.trim().parse().map_err(|_| bad(part))?),
                None => {
                    let c: usize = part.parse().map_err(|_| bad(part))?;
                    (c, c)
                }
            };
            if from > to || to >= CpuSet::MAX_CPU {
                return Err(bad(part));
            }
            for c in from..=to {
                if !cpus.contains(&c) {
                    cpus.push(c);
                }
            }
        }
        Ok(Self::List(cpus))
    }
}

impl Cpus {
    /// Refuses CPUs this process may not run on (before anything is started).
    pub fn check(&self) -> Result<(), CpusError> {
        let Self::List(list) = self else { return Ok(()) };
        let allowed = allowed();
        match list.iter().find(|c| !allowed.contains(c)) {
            Some(&cpu) => Err(CpusError::NotAllowed { cpu, allowed }),
            None => Ok(()),
        }
    }
}

/// The CPUs this process may run on.
pub fn allowed() -> Vec<usize> {
    match sched_getaffinity(None) {
        Ok(set) => (0..CpuSet::MAX_CPU).filter(|&c| set.is_set(c)).collect(),
        Err(_) => Vec::new(),
    }
}

/// What one hop costs: a message and its wake-up between two processes.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Hops {
    /// On the same vCPU, seconds.
    pub same: f64,
    /// From one vCPU to another, seconds.
    pub cross: f64,
}

/// A placement: each process's CPU.
#[derive(Debug, Clone, Serialize)]
pub struct CpuPlan {
    /// The CPU of the orchestrator, the leader and the adversary (`None`:
    /// the operating system's choice for every process).
    pub hub: Option<usize>,
    /// The followers' CPUs, taken in turn by follower id.
    pub followers: Vec<usize>,
    /// What it is, in a few words ("every process on CPU 1").
    pub what: String,
    /// What was chosen and why, in a sentence.
    pub why: String,
}

impl CpuPlan {
    /// Every process where the operating system puts it.
    pub fn os(why: impl Into<String>) -> Self {
        let what = "where the operating system puts them".to_owned();
        Self { hub: None, followers: Vec::new(), why: why.into(), what }
    }

    fn over(cpus: &[usize], why: String) -> Self {
        let what = match cpus {
            [one] => format!("every process on CPU {one}"),
            _ => format!("the hubs on CPU {}, the followers over CPUs {}", cpus[0], ranges(cpus)),
        };
        Self { hub: cpus.first().copied(), followers: cpus.to_vec(), what, why }
    }

    /// The CPU `m` runs on (`None`: anywhere).
    pub fn cpu_of(&self, m: Member) -> Option<usize> {
        match m.role {
            Role::Twin | Role::Agent if !self.followers.is_empty() => {
                // Followers 1, 2, … start on the CPU after the hub's, which is busiest.
                let n = self.followers.len();
                Some(self.followers[(m.id as usize) % n])
            }
            _ => self.hub,
        }
    }

    /// Whether it places anything.
    pub fn pins(&self) -> bool {
        self.hub.is_some()
    }
}

/// Puts process `pid` (`None`: the calling thread) on `cpu`.
pub fn pin(pid: Option<u32>, cpu: usize) -> std::io::Result<()> {
    pin_to(pid, &[cpu])
}

/// Lets process `pid` (`None`: the calling thread) run on `cpus` only.
pub fn pin_to(pid: Option<u32>, cpus: &[usize]) -> std::io::Result<()> {
    let mut set = CpuSet::new();
    for &cpu in cpus {
        set.set(cpu);
    }
    let pid = match pid {
        Some(p) => Some(rustix::process::Pid::from_raw(p as i32).ok_or(std::io::ErrorKind::InvalidInput)?),
        None => None,
    };
    sched_setaffinity(pid, &set).map_err(std::io::Error::from)
}

/// The calling thread's CPUs, to give back with [`restore`].
pub fn current() -> Option<CpuSet> {
    sched_getaffinity(None).ok()
}

/// Gives the calling thread back the CPUs [`current`] returned.
pub fn restore(set: &CpuSet) {
    let _ = sched_setaffinity(None, set);
}

/// The messages of one step in strict lockstep that wake their receiver,
/// as (sender, receiver) ([`Protocol::wakeups`]): 3N + 4 with the twin layer.
pub fn wakeups(s: &Scenario) -> Vec<(Member, Member)> {
    Protocol::strict(s.twin_layer).with_readings(s.attack.cpl.through_adversary).wakeups(s.topology.ids())
}

/// The hops of the critical path of follower `id`'s step in strict
/// lockstep ([`Protocol::critical_path`]).
pub fn critical_path(s: &Scenario, id: u32) -> Vec<(Member, Member)> {
    Protocol::strict(s.twin_layer).with_readings(s.attack.cpl.through_adversary).critical_path(id)
}

/// A step's predicted time under `plan`: the busiest CPU's wake-ups at the
/// same-vCPU cost, plus what the critical path's crossings add. With one
/// CPU that is every wake-up in turn; spread, the CPUs share the wake-ups
/// but the step waits for the hops that cross.
pub fn predicted_step(s: &Scenario, plan: &CpuPlan, hops: Hops) -> f64 {
    let wakes = wakeups(s);
    let cpu = |m: Member| plan.cpu_of(m);
    let mut busy: std::collections::BTreeMap<Option<usize>, f64> = std::collections::BTreeMap::new();
    for &(_, to) in &wakes {
        *busy.entry(cpu(to)).or_default() += hops.same;
    }
    let busiest = busy.values().copied().fold(0.0, f64::max);
    let crossings = s
        .topology
        .ids()
        .iter()
        .map(|&id| critical_path(s, id).iter().filter(|(f, t)| cpu(*f) != cpu(*t)).count())
        .max()
        .unwrap_or(0);
    busiest + crossings as f64 * (hops.cross - hops.same).max(0.0)
}

/// Wake-ups of a step that cross from one CPU to another under `plan`.
pub fn crossings(s: &Scenario, plan: &CpuPlan) -> usize {
    wakeups(s).iter().filter(|(f, t)| plan.cpu_of(*f) != plan.cpu_of(*t)).count()
}

/// Decides where `s`'s processes run.
pub fn plan(s: &Scenario, cpus: &Cpus) -> Result<CpuPlan, CpusError> {
    Ok(candidates(s, cpus)?.swap_remove(0))
}

/// The placements to try for `s`, the predicted best first: one but for
/// `--cpus auto` on more than one CPU, where the clock times each (one CPU,
/// spread, and where the operating system puts them) and keeps the fastest.
pub fn candidates(s: &Scenario, cpus: &Cpus) -> Result<Vec<CpuPlan>, CpusError> {
    let allowed = allowed();
    let list = match cpus {
        Cpus::Os => return Ok(vec![CpuPlan::os("where the operating system puts them (--cpus os)")]),
        Cpus::List(list) => list,
        Cpus::Auto => return Ok(auto(s, &allowed)),
    };
    cpus.check()?;
    let why = match list.len() {
        1 => format!("every process on CPU {} (--cpus)", list[0]),
        _ => format!(
            "the orchestrator, leader and adversary on CPU {}, the followers over CPUs {}, each twin beside its agent (--cpus)",
            list[0],
            ranges(list)
        ),
    };
    Ok(vec![CpuPlan::over(list, why)])
}

/// `plan`'s sentence once the clock timed the candidates: `rates` their steps/s.
pub fn timed(plans: &[CpuPlan], best: usize, rates: &[f64], steps: u64) -> String {
    let each: Vec<String> = plans.iter().zip(rates).map(|(p, r)| format!("{r:.0} steps/s: {}", p.what)).collect();
    format!("{} (--cpus auto, timed {steps} steps each, by the median step: {})", plans[best].what, each.join("; "))
}

/// `--cpus auto`: measures the hop on each CPU and between two, and puts
/// the placement with the shorter predicted step first.
fn auto(s: &Scenario, allowed: &[usize]) -> Vec<CpuPlan> {
    if allowed.len() < 2 {
        let why = format!("where the operating system puts them: this process may run on {}", ranges(allowed));
        return vec![CpuPlan::os(why)];
    }
    let budget = Duration::from_millis(4);
    // The least busy CPU is the one whose hop is cheapest now.
    let same: Vec<(usize, f64)> = allowed.iter().filter_map(|&c| probe(c, c, budget).map(|h| (c, h))).collect();
    let unmeasured = || vec![CpuPlan::os("where the operating system puts them: the hop could not be measured")];
    let Some(&(best, same_cost)) = same.iter().min_by(|a, b| a.1.total_cmp(&b.1)) else {
        return unmeasured();
    };
    let other = allowed.iter().copied().find(|&c| c != best).unwrap_or(best);
    let Some(cross) = probe(best, other, budget * 4) else {
        return unmeasured();
    };
    let hops = Hops { same: same_cost, cross };
    // Spread with the hub on the least busy CPU.
    let mut spread = vec![best];
    spread.extend(allowed.iter().copied().filter(|&c| c != best));
    let (mut one, mut many) = (CpuPlan::over(&[best], String::new()), CpuPlan::over(&spread, String::new()));
    let (t_one, t_many) = (predicted_step(s, &one, hops), predicted_step(s, &many, hops));
    let us = |t: f64| t * 1e6;
    let predicted = format!(
        "a hop costs {:.1} µs on one CPU, {:.1} µs across; predicted from the wake-ups alone: {:.0} µs a step on one CPU, {:.0} spread over {}",
        us(hops.same),
        us(hops.cross),
        us(t_one),
        us(t_many),
        ranges(&spread)
    );
    one.why = format!("{} (--cpus auto: {predicted})", one.what);
    many.why = format!("{} (--cpus auto: {predicted})", many.what);
    // The operating system's placement is timed too, last: pinned, a CPU
    // idles while the other's processes wait on the hubs (at N = 256, 46
    // steps/s pinned against 62 where the system put them), so auto is
    // never slower than `os` by more than the timing's noise.
    let os = CpuPlan::os(format!("where the operating system puts them (--cpus auto: {predicted})"));
    if t_one <= t_many { vec![one, many, os] } else { vec![many, one, os] }
}

/// `0-3,5` for [0, 1, 2, 3, 5].
pub fn ranges(cpus: &[usize]) -> String {
    let mut sorted = cpus.to_vec();
    sorted.sort_unstable();
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[j] + 1 {
            j += 1;
        }
        out.push(if i == j { sorted[i].to_string() } else { format!("{}-{}", sorted[i], sorted[j]) });
        i = j + 1;
    }
    if out.is_empty() { "no CPU".into() } else { out.join(",") }
}

/// The mean hop (half a round trip) of a doorbell ping-pong between a
/// thread on CPU `a` and one on CPU `b`, for about `budget` (at most 400
/// round trips); `None` if it could not be set up.
pub fn probe(a: usize, b: usize, budget: Duration) -> Option<f64> {
    let name = |side: &str| {
        std::path::PathBuf::from(twinlayer_ipc::SHM).join(format!(
            "tlprobe{}_{a}_{b}_{side}_{:x}",
            std::process::id(),
            fastrand::u64(..)
        ))
    };
    let bell = |side| {
        let path = name(side);
        let bell = Doorbell::create(&path).ok();
        // Mapped: the file is not needed any more (nothing is left behind).
        let _ = std::fs::remove_file(&path);
        bell
    };
    let (ping, pong) = (bell("ping")?, bell("pong")?);
    let stop = Arc::new(AtomicBool::new(false));
    let echo = {
        let (ping, pong, stop) = (ping.clone(), pong.clone(), Arc::clone(&stop));
        // Read before the first ping can be sent: one sent before the echo
        // thread runs is then not missed.
        let mut seen = ping.seq();
        std::thread::spawn(move || {
            let _ = pin(None, b);
            while !stop.load(Ordering::Relaxed) {
                if ping.wait(seen, Duration::from_millis(50)) == Woken::Rung {
                    seen = ping.seq();
                    pong.ring();
                }
            }
        })
    };
    let result = std::thread::scope(|scope| {
        scope
            .spawn(|| {
                pin(None, a).ok()?;
                let (mut trips, mut started) = (0u32, Instant::now());
                let warm = 20;
                loop {
                    if trips == warm {
                        started = Instant::now();
                    }
                    let seen = pong.seq();
                    ping.ring();
                    let give_up = Instant::now() + Duration::from_millis(500);
                    while pong.seq() == seen {
                        if Instant::now() > give_up {
                            return None;
                        }
                        pong.wait(seen, Duration::from_millis(50));
                    }
                    trips += 1;
                    if trips >= warm + 400 || (trips > warm + 10 && started.elapsed() > budget) {
                        break;
                    }
                }
                Some(started.elapsed().as_secs_f64() / f64::from(2 * (trips - warm)))
            })
            .join()
            .ok()
            .flatten()
    });
    stop.store(true, Ordering::Relaxed);
    ping.ring();
    let _ = echo.join();
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        let text = twinlayer_core::scenario::embedded("paper").unwrap().text;
        twinlayer_core::scenario::load("paper", text, &Default::default()).unwrap()
    }

    /// Guards the option's syntax and its refusals.
    #[test]
    fn cpus_parse() {
        assert_eq!("auto".parse::<Cpus>(), Ok(Cpus::Auto));
        assert_eq!("os".parse::<Cpus>(), Ok(Cpus::Os));
        assert_eq!("1".parse::<Cpus>(), Ok(Cpus::List(vec![1])));
        assert_eq!("0,2-4,2".parse::<Cpus>(), Ok(Cpus::List(vec![0, 2, 3, 4])));
        for bad in ["", "x", "3-1", "1,,2", "99999"] {
            let e = bad.parse::<Cpus>().unwrap_err().to_string();
            assert!(e.contains("not a CPU number or range"), "{bad}: {e}");
        }
        assert_eq!(ranges(&[5, 0, 1, 2, 3]), "0-3,5");
    }

    /// Guards the step's wake-ups (the count `bench` compares with the
    /// measured one) and where they land: on one CPU nothing crosses; spread
    /// over two, a twin is beside its agent and the hubs share a CPU.
    #[test]
    fn wakeups_and_crossings() {
        let s = paper();
        assert_eq!(wakeups(&s).len(), 3 * 4 + 4);
        let one = CpuPlan::over(&[1], String::new());
        assert_eq!(crossings(&s, &one), 0);
        let two = CpuPlan::over(&[0, 1], String::new());
        for id in 1..=4 {
            assert_eq!(two.cpu_of(Member::twin(id)), two.cpu_of(Member::agent(id)));
        }
        assert_eq!(two.cpu_of(Member::LEADER), Some(0));
        assert_eq!(two.cpu_of(Member::ATTACKER), Some(0));
        assert_eq!(two.cpu_of(Member::agent(1)), Some(1));
        // Followers 1 and 3 on CPU 1: their deliveries and actuations cross
        // (the last command and done are follower 4's, on CPU 0).
        assert_eq!(crossings(&s, &two), 2 * 2);
        let hops = Hops { same: 3e-6, cross: 35e-6 };
        let (t1, t2) = (predicted_step(&s, &one, hops), predicted_step(&s, &two, hops));
        assert!((t1 - 16.0 * 3e-6).abs() < 1e-12, "{t1}");
        assert!(t2 > t1, "small systems are faster on one CPU: {t2} vs {t1}");
    }

    /// Guards the probe: it measures something positive between two threads.
    #[test]
    fn the_probe_measures_a_hop() {
        let cpus = allowed();
        let h = probe(cpus[0], cpus[cpus.len() - 1], Duration::from_millis(2)).unwrap();
        assert!(h > 0.0 && h < 0.1, "{h}");
    }

    /// Guards the refusal of CPUs the process may not use.
    #[test]
    fn foreign_cpus_are_refused() {
        let e = plan(&paper(), &Cpus::List(vec![CpuSet::MAX_CPU - 1])).unwrap_err().to_string();
        assert!(e.contains("is not one this process may run on"), "{e}");
    }
}
