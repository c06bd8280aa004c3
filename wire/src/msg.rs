//! Members, message kinds and the header every message carries.

use std::fmt;
use std::str::FromStr;

/// The roles of DESIGN.md §2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum Role {
    /// The clock, supervisor and recorder.
    Orchestrator = 0,
    /// y_0(k).
    Leader = 1,
    /// Twin i, on the twin layer.
    Twin = 2,
    /// Agent i: controller and plant, on the cyber-physical layer.
    Agent = 3,
    /// The adversary in the middle.
    Attacker = 4,
}

impl Role {
    /// The role with this wire number.
    /// The kind numbered `v` on the wire, if there is one.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::Orchestrator,
            1 => Self::Leader,
            2 => Self::Twin,
            3 => Self::Agent,
            4 => Self::Attacker,
            _ => return None,
        })
    }

    /// The lowercase name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Orchestrator => "orchestrator",
            Self::Leader => "leader",
            Self::Twin => "twin",
            Self::Agent => "agent",
            Self::Attacker => "attacker",
        }
    }
}

/// One process of a run: a role and, for twins and agents, a follower id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Member {
    /// The role.
    pub role: Role,
    /// The follower id (0 for the singletons).
    pub id: u32,
}

impl Member {
    /// The orchestrator.
    pub const ORCHESTRATOR: Self = Self { role: Role::Orchestrator, id: 0 };
    /// The leader.
    pub const LEADER: Self = Self { role: Role::Leader, id: 0 };
    /// The attacker.
    pub const ATTACKER: Self = Self { role: Role::Attacker, id: 0 };

    /// Twin `id`.
    pub fn twin(id: u32) -> Self {
        Self { role: Role::Twin, id }
    }

    /// Agent `id`.
    pub fn agent(id: u32) -> Self {
        Self { role: Role::Agent, id }
    }
}

impl fmt::Display for Member {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.role {
            Role::Twin | Role::Agent => write!(f, "{}-{}", self.role.name(), self.id),
            r => f.write_str(r.name()),
        }
    }
}

/// Why a text is not a member's name (`leader`, `attacker`, `twin-3`, `agent-1`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseMemberError {
    /// What follows the `-` is not a number.
    #[error("`{0}` is not a follower id")]
    NotAnId(String),
    /// What comes before the `-` (or the whole text) names no role.
    #[error("`{0}` is not a role (leader, twin, agent, attacker)")]
    NotARole(String),
    /// A twin or an agent without a follower id (or with id 0).
    #[error("{} needs a follower id, as in `{}-1`", .0.name(), .0.name())]
    NeedsId(Role),
    /// The leader, the attacker or the orchestrator with an id.
    #[error("{} takes no id", .0.name())]
    TakesNoId(Role),
}

impl FromStr for Member {
    type Err = ParseMemberError;

    fn from_str(s: &str) -> Result<Self, ParseMemberError> {
        let (role, id) = match s.split_once('-') {
            Some((r, id)) => (r, Some(id.parse::<u32>().map_err(|_| ParseMemberError::NotAnId(id.to_owned()))?)),
            None => (s, None),
        };
        let role = match role {
            "orchestrator" => Role::Orchestrator,
            "leader" => Role::Leader,
            "twin" => Role::Twin,
            "agent" => Role::Agent,
            "attacker" => Role::Attacker,
            _ => return Err(ParseMemberError::NotARole(role.to_owned())),
        };
        match (role, id) {
            (Role::Twin | Role::Agent, Some(id)) if id >= 1 => Ok(Self { role, id }),
            (Role::Twin | Role::Agent, _) => Err(ParseMemberError::NeedsId(role)),
            (_, None) => Ok(Self { role, id: 0 }),
            (_, Some(_)) => Err(ParseMemberError::TakesNoId(role)),
        }
    }
}

/// What a message is (DESIGN.md §3). The payload of each kind is in [`crate::payload`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum Kind {
    /// member → orchestrator: up, inbox open, waiting for its state.
    Hello = 1,
    /// orchestrator → member: the state to continue from (after step `k`).
    Restore = 2,
    /// orchestrator → member: step `k` may be computed.
    Tick = 3,
    /// orchestrator → member: exit now.
    Stop = 4,
    /// leader → attacker: y_0(k).
    LeaderOutput = 5,
    /// twin i → attacker: ỹ_i(k).
    TwinOutput = 6,
    /// attacker → twin i: the values that got through, and the mask.
    Delivery = 7,
    /// twin i → agent i: ỹ_i(k+1), ỹ_i(k).
    Reference = 8,
    /// agent i → attacker: u_i(k).
    Command = 9,
    /// attacker → agent i: ū_i(k) = u_i(k) + χ_i(k).
    Actuation = 10,
    /// member → orchestrator: step `k` done, with the state after it.
    Done = 11,
    /// member → orchestrator: step `k` broke down (the orchestrator reproduces the report).
    Failed = 12,
    /// agent i → attacker, single-layer mode: y_i(k).
    AgentOutput = 13,
    /// orchestrator → member: the member in the payload was respawned and
    /// redoes step `k`; resend it what was sent it for step `k` and later.
    Resend = 14,
    /// orchestrator → member: the model changed from step `k` on (a live
    /// command); load the scenario of the epoch in the payload, say hello
    /// again and take the state handed back.
    Reload = 15,
    /// agent i → attacker, readings through the adversary: y_i(k).
    Measurement = 16,
    /// attacker → agent i, readings through the adversary: what it reads at
    /// step k (its reference, or none, and its output).
    Readings = 17,
}

impl Kind {
    /// The kind numbered `v` on the wire, if there is one.
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            1 => Self::Hello,
            2 => Self::Restore,
            3 => Self::Tick,
            4 => Self::Stop,
            5 => Self::LeaderOutput,
            6 => Self::TwinOutput,
            7 => Self::Delivery,
            8 => Self::Reference,
            9 => Self::Command,
            10 => Self::Actuation,
            11 => Self::Done,
            12 => Self::Failed,
            13 => Self::AgentOutput,
            14 => Self::Resend,
            15 => Self::Reload,
            16 => Self::Measurement,
            17 => Self::Readings,
            _ => return None,
        })
    }
}

/// The header of every message: what it is, for which step, from whom.
/// (iceoryx2 carries it as `twinlayer_ipc::ShmHeader`, the same fields.)
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C)]
pub struct Header {
    /// [`Kind`] as u32.
    pub kind: u32,
    /// The sender's [`Role`] as u32.
    pub role: u32,
    /// The sender's follower id.
    pub id: u32,
    /// The sender's incarnation, bumped at each respawn.
    pub incarnation: u32,
    /// The step the message belongs to.
    pub k: u64,
    /// Membership/topology version.
    pub epoch: u64,
}

/// A received message, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// What it is.
    pub kind: Kind,
    /// Who sent it.
    pub from: Member,
    /// The sender's incarnation.
    pub incarnation: u32,
    /// Its step.
    pub k: u64,
    /// Membership version.
    pub epoch: u64,
    /// The values.
    pub payload: Values,
}

/// A message's values: up to [`INLINE`] of them in the message itself, so
/// that receiving the step's small messages (outputs, commands, actuations,
/// references, a sparse graph's deliveries) allocates nothing.
pub type Values = smallvec::SmallVec<[f64; INLINE]>;

/// Values a [`Message`] holds without allocating.
pub const INLINE: usize = 8;

/// A header that names no known kind or sender.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("malformed message header {0:?}")]
pub struct MalformedHeader(pub Header);

impl Header {
    /// The header of a message `kind` for step `k` from `from`.
    pub fn new(kind: Kind, from: Member, incarnation: u32, k: u64, epoch: u64) -> Self {
        Self { kind: kind as u32, role: from.role as u32, id: from.id, incarnation, k, epoch }
    }

    /// Checks the header and pairs it with its payload.
    pub fn message(&self, payload: &[f64]) -> Result<Message, MalformedHeader> {
        let kind = Kind::from_u32(self.kind).ok_or(MalformedHeader(*self))?;
        let role = Role::from_u32(self.role).ok_or(MalformedHeader(*self))?;
        Ok(Message {
            kind,
            from: Member { role, id: self.id },
            incarnation: self.incarnation,
            k: self.k,
            epoch: self.epoch,
            payload: Values::from_slice(payload),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards member names as they appear on the command line and in logs.
    #[test]
    fn member_names_round_trip() {
        for m in [Member::ORCHESTRATOR, Member::LEADER, Member::ATTACKER, Member::twin(3), Member::agent(64)] {
            assert_eq!(m.to_string().parse::<Member>().unwrap(), m);
        }
        assert_eq!("twin".parse::<Member>().unwrap_err().to_string(), "twin needs a follower id, as in `twin-1`");
        assert_eq!("leader-2".parse::<Member>().unwrap_err().to_string(), "leader takes no id");
        assert_eq!(
            "ghost-1".parse::<Member>().unwrap_err().to_string(),
            "`ghost` is not a role (leader, twin, agent, attacker)"
        );
        assert_eq!("twin-x".parse::<Member>().unwrap_err().to_string(), "`x` is not a follower id");
        assert!("twin-0".parse::<Member>().is_err());
    }

    /// Guards that unknown kinds and roles in a header are rejected, not misread.
    #[test]
    fn malformed_headers_are_rejected() {
        let good = Header::new(Kind::Tick, Member::ORCHESTRATOR, 0, 5, 0);
        assert_eq!(good.message(&[]).unwrap().kind, Kind::Tick);
        assert!(Header { kind: 99, ..good }.message(&[]).is_err());
        assert!(Header { role: 7, ..good }.message(&[]).is_err());
    }
}
