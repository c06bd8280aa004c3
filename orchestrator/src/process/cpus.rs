//! The run's processes on this host's CPUs ([`crate::cpus`] decides where):
//! each member as it is started (and started again), the clock (the calling
//! thread) from when the run opens until the supervisor is dropped; the
//! placements the clock times, one after the other, and the one it keeps;
//! and the wake-ups the processes made, which the placement is about.

use tracing::{info, warn};
use twinlayer_wire::msg::Member;

use super::ProcessSupervisor;
use super::children::Process;
use crate::cpus::CpuPlan;
use crate::supervisor::CpuPlacement;

impl ProcessSupervisor {
    /// Places the run's processes on this host's CPUs as the first of
    /// `plans` says: each member as it is started (and started again), the
    /// clock (the calling thread) from when the run opens until the
    /// supervisor is dropped. With more than one, the clock times each and
    /// the fastest is kept ([`CpuPlacement::placements`]).
    pub fn on_cpus(mut self, mut plans: Vec<CpuPlan>) -> Self {
        if let Some(first) = plans.first() {
            self.cpus = first.clone();
        }
        if plans.len() < 2 {
            plans.clear();
        }
        self.candidates = plans;
        self
    }

    /// Where the processes ran on the CPUs, and why.
    pub fn cpu_plan(&self) -> &CpuPlan {
        &self.cpus
    }

    /// Puts the clock thread on its CPU, keeping the CPUs it had to give back.
    pub(super) fn pin_clock(&mut self) {
        if let Some(cpu) = self.cpus.cpu_of(Member::ORCHESTRATOR) {
            self.clock_cpus = self.clock_cpus.take().or_else(crate::cpus::current);
            if let Err(e) = crate::cpus::pin(None, cpu) {
                warn!(cpu, "cannot place the clock on its CPU: {e}");
            }
        }
    }

    /// Puts `member`'s process `pid` on its CPU, if it has one.
    pub(super) fn pin_member(&self, member: Member, pid: u32) {
        if let Some(cpu) = self.cpus.cpu_of(member)
            && let Err(e) = crate::cpus::pin(Some(pid), cpu)
        {
            warn!(member = %member, cpu, "cannot place it on its CPU: {e}");
        }
    }

    /// Gives the clock and every member process started here back every
    /// CPU the run may use: a placement the operating system makes, timed
    /// after one that pinned them.
    fn unpin(&self) {
        let all = crate::cpus::allowed();
        if let Some(set) = &self.clock_cpus {
            crate::cpus::restore(set);
        }
        for (m, p) in &self.procs {
            if let Process::Child(c, _) = p
                && let Err(e) = crate::cpus::pin_to(Some(c.id()), &all)
            {
                warn!(member = %m, "cannot give it back every CPU: {e}");
            }
        }
    }

    /// Puts the clock thread and every member process started here where `self.cpus` says.
    fn repin(&mut self) {
        if !self.cpus.pins() {
            return self.unpin();
        }
        if let Some(cpu) = self.cpus.cpu_of(Member::ORCHESTRATOR)
            && let Err(e) = crate::cpus::pin(None, cpu)
        {
            warn!(cpu, "cannot place the clock on its CPU: {e}");
        }
        for (m, p) in &self.procs {
            if let Process::Child(c, _) = p {
                self.pin_member(*m, c.id());
            }
        }
    }
}

impl CpuPlacement for ProcessSupervisor {
    fn placements(&self) -> usize {
        self.candidates.len().max(1)
    }

    fn use_placement(&mut self, i: usize) {
        if let Some(plan) = self.candidates.get(i) {
            self.cpus = plan.clone();
            self.repin();
        }
    }

    fn keep_placement(&mut self, i: usize, rates: &[f64]) {
        if let Some(plan) = self.candidates.get(i) {
            self.cpus = plan.clone();
            self.cpus.why = crate::cpus::timed(&self.candidates, i, rates, crate::clock::TRIAL_STEPS);
            info!("processes: {}", self.cpus.why);
        }
    }

    fn wakeups(&self) -> u64 {
        let own = std::fs::read_to_string("/proc/self/status").map_or(0, |s| voluntary_switches_of(&s));
        own + self
            .procs
            .iter()
            .map(|(_, p)| {
                std::fs::read_to_string(format!("/proc/{}/status", p.id())).map_or(0, |s| voluntary_switches_of(&s))
            })
            .sum::<u64>()
    }
}

/// The voluntary context switches a `/proc/PID/status` counts.
fn voluntary_switches_of(status: &str) -> u64 {
    status
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0)
}
