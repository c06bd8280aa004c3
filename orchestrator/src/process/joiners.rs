//! Processes a person started by hand (`twinlayer ROLE --run … --join`)
//! that joined the run: admitted by their pid once it is checked to be a
//! live joiner of the role it announced, then watched by that pid like a
//! child (a zombie or a missing `/proc/<pid>` is its end), and killed by it.

use twinlayer_ipc::registry::alive;
use twinlayer_wire::msg::Member;

use super::ProcessSupervisor;
use super::children::Process;
use crate::supervisor::{JoinerError, Joiners};

impl Joiners for ProcessSupervisor {
    fn python_plant(&mut self, id: u32, spec: String) {
        self.python_plants.insert(id, spec);
    }

    fn adopt(&mut self, member: Member, pid: u32) -> Result<(), JoinerError> {
        self.joiner_alive(member, pid)?;
        self.procs.push((member, Process::External(pid)));
        Ok(())
    }

    fn is_external(&self, member: Member) -> bool {
        self.procs.iter().any(|(m, p)| *m == member && matches!(p, Process::External(_)))
    }

    fn joiner_alive(&self, member: Member, pid: u32) -> Result<(), JoinerError> {
        // The pid will be watched and may be killed: it must be the joiner's.
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
        if !alive(pid) || !args.contains(&&b"--join"[..]) || !args.contains(&member.role.name().as_bytes()) {
            return Err(JoinerError::NotAJoiner { pid, role: member.role.name() });
        }
        Ok(())
    }
}
