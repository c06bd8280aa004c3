//! What messages carry, typed: one struct per message kind ([`Payload`]) and
//! the role states that travel in `Restore` and `Done` ([`Wire`]), each
//! with its encoding as f64 values. f64 values travel as their bits; steps
//! (< 2^53) and flags are exact in f64 too, so decoding returns exactly what
//! was encoded. Each state's field order is written once, in [`wire_state!`].

use twinlayer_core::agent::AgentState;
use twinlayer_core::attacker::AttackerState;
use twinlayer_core::leader::LeaderState;
use twinlayer_core::twin::TwinState;

use crate::msg::{Kind, Member, Role};

/// A payload that does not decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("malformed {what} payload: {why}")]
pub struct Malformed {
    /// What was being decoded.
    pub what: &'static str,
    /// What is wrong with it.
    pub why: String,
}

fn malformed(what: &'static str, why: impl Into<String>) -> Malformed {
    Malformed { what, why: why.into() }
}

/// How one field of a payload travels as an f64.
trait Field: Sized {
    fn put(&self) -> f64;
    fn get(what: &'static str, v: f64) -> Result<Self, Malformed>;
}

impl Field for f64 {
    fn put(&self) -> f64 {
        *self
    }

    fn get(_: &'static str, v: f64) -> Result<Self, Malformed> {
        Ok(v)
    }
}

/// A step: a whole number below 2^53.
impl Field for u64 {
    fn put(&self) -> f64 {
        *self as f64
    }

    fn get(what: &'static str, v: f64) -> Result<Self, Malformed> {
        if v >= 0.0 && v.fract() == 0.0 && v < 9_007_199_254_740_992.0 {
            Ok(v as u64)
        } else {
            Err(malformed(what, format!("{v} is not a step")))
        }
    }
}

/// A flag: exactly 0 or 1.
impl Field for bool {
    fn put(&self) -> f64 {
        f64::from(u8::from(*self))
    }

    fn get(what: &'static str, v: f64) -> Result<Self, Malformed> {
        match v {
            0.0 => Ok(false),
            1.0 => Ok(true),
            _ => Err(malformed(what, format!("{v} is not a flag"))),
        }
    }
}

fn exact<const N: usize>(what: &'static str, p: &[f64]) -> Result<[f64; N], Malformed> {
    p.try_into().map_err(|_| malformed(what, format!("{} values, expected {N}", p.len())))
}

/// A role state that travels in `Restore` and `Done`.
pub trait Wire: Sized {
    /// What it is, for messages.
    const NAME: &'static str;
    /// Appends the encoding to `out`.
    fn encode(&self, out: &mut Vec<f64>);
    /// Decodes a whole payload.
    fn decode(p: &[f64]) -> Result<Self, Malformed>;
}

/// A fixed-size struct as its fields in the order listed, written once for
/// encoding and decoding alike.
macro_rules! fixed {
    ($trait:ident, $ty:ty, $name:literal, $($kind:ident =>)? [$($field:ident),+ $(,)?]) => {
        impl $trait for $ty {
            const NAME: &'static str = $name;
            $(const KIND: Kind = Kind::$kind;)?

            fn encode(&self, out: &mut Vec<f64>) {
                out.extend([$(Field::put(&self.$field)),+]);
            }

            fn decode(p: &[f64]) -> Result<Self, Malformed> {
                const N: usize = [$(stringify!($field)),+].len();
                let values: [f64; N] = exact(Self::NAME, p)?;
                let mut values = values.into_iter();
                Ok(Self { $($field: Field::get(Self::NAME, values.next().expect("N values"))?),+ })
            }
        }
    };
}

/// The field order of each state, once: its fixed fields, then (for the
/// follower states) its memory — its law's, then its detector's — as long
/// as the rest of the payload.
macro_rules! wire_state {
    ($ty:ty, $name:literal, [$($field:ident),+ $(,)?]) => {
        fixed!(Wire, $ty, $name, [$($field),+]);
    };
    ($ty:ty, $name:literal, [$($field:ident),+ $(,)?], ..$rest:ident) => {
        impl Wire for $ty {
            const NAME: &'static str = $name;

            fn encode(&self, out: &mut Vec<f64>) {
                out.extend([$(Field::put(&self.$field)),+]);
                out.extend_from_slice(&self.$rest);
            }

            fn decode(p: &[f64]) -> Result<Self, Malformed> {
                const N: usize = [$(stringify!($field)),+].len();
                let Some((head, rest)) = p.split_at_checked(N) else {
                    return Err(malformed(Self::NAME, format!("{} values, expected at least {N}", p.len())));
                };
                let mut values = head.iter().copied();
                Ok(Self { $($field: Field::get(Self::NAME, values.next().expect("N values"))?,)+ $rest: rest.to_vec() })
            }
        }
    };
}

wire_state!(LeaderState, "leader state", [k, y0]);
wire_state!(TwinState, "twin state", [k, y, y_next, sent, u, du, phi_hat, xi, dos], ..memory);
wire_state!(
    AgentState,
    "agent state",
    [k, y, y_next, u, du, ubar, phi_hat, dchi_hat, dos, y_seen, ref_next, ref_now],
    ..memory
);

/// k, the DoS flag, the number n of followers, χ of every follower, then
/// the tape (what the adversary recorded of the links it delays or replays).
impl Wire for AttackerState {
    const NAME: &'static str = "attacker state";

    fn encode(&self, out: &mut Vec<f64>) {
        out.extend([self.k.put(), self.dos.put(), (self.chi.len() as u64).put()]);
        out.extend_from_slice(&self.chi);
        out.extend_from_slice(&self.tape);
    }

    fn decode(p: &[f64]) -> Result<Self, Malformed> {
        let [k, dos, n, rest @ ..] = p else {
            return Err(malformed(Self::NAME, format!("{} values, expected at least 3", p.len())));
        };
        let n = u64::get(Self::NAME, *n)?;
        let Some((chi, tape)) = usize::try_from(n).ok().and_then(|n| rest.split_at_checked(n)) else {
            return Err(malformed(Self::NAME, format!("χ of {n} followers in {} values", rest.len())));
        };
        Ok(Self {
            k: u64::get(Self::NAME, *k)?,
            dos: bool::get(Self::NAME, *dos)?,
            chi: chi.to_vec(),
            tape: tape.to_vec(),
        })
    }
}

/// A message's values: what a message of kind [`Payload::KIND`] carries.
pub trait Payload: Sized {
    /// The kind of message that carries it.
    const KIND: Kind;
    /// What it is, for messages.
    const NAME: &'static str;
    /// Appends the encoding to `out`.
    fn encode(&self, out: &mut Vec<f64>);
    /// Decodes a whole payload.
    fn decode(p: &[f64]) -> Result<Self, Malformed>;

    /// Decodes a whole payload into `self`, reusing what it holds (a
    /// delivery's vector, every step).
    fn decode_into(&mut self, p: &[f64]) -> Result<(), Malformed> {
        *self = Self::decode(p)?;
        Ok(())
    }
}

/// leader → attacker: y_0(k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderOutput {
    /// y_0(k).
    pub y0: f64,
}
fixed!(Payload, LeaderOutput, "leader output", LeaderOutput => [y0]);

/// twin i → attacker: ỹ_i(k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinOutput {
    /// ỹ_i(k).
    pub yt: f64,
}
fixed!(Payload, TwinOutput, "twin output", TwinOutput => [yt]);

/// agent i → attacker, single-layer mode: y_i(k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentOutput {
    /// y_i(k).
    pub y: f64,
}
fixed!(Payload, AgentOutput, "agent output", AgentOutput => [y]);

/// agent i → attacker, when readings pass through the adversary: y_i(k),
/// the plant's true output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// y_i(k).
    pub y: f64,
}
fixed!(Payload, Measurement, "measurement", Measurement => [y]);

/// attacker → agent i, when readings pass through the adversary: what its
/// controller reads at step k — the reference ỹ_i(k+1), ỹ_i(k) unless it was
/// cut (`reference` 0: hold the last), and ŷ_i(k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readings {
    /// Whether a reference arrived (1) or was cut (0); 0 without a twin layer.
    pub reference: bool,
    /// ỹ_i(k+1) as it arrived (0 when none).
    pub yt_next: f64,
    /// ỹ_i(k) as it arrived (0 when none).
    pub yt: f64,
    /// ŷ_i(k).
    pub y: f64,
}
fixed!(Payload, Readings, "readings", Readings => [reference, yt_next, yt, y]);

/// twin i → agent i: ỹ_i(k+1), ỹ_i(k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// ỹ_i(k+1).
    pub yt_next: f64,
    /// ỹ_i(k).
    pub yt: f64,
}
fixed!(Payload, Reference, "reference", Reference => [yt_next, yt]);

/// agent i → attacker: u_i(k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// u_i(k).
    pub u: f64,
}
fixed!(Payload, Command, "command", Command => [u]);

/// attacker → agent i: ū_i(k) = u_i(k) + χ_i(k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// ū_i(k).
    pub ubar: f64,
}
fixed!(Payload, Actuation, "actuation", Actuation => [ubar]);

/// orchestrator → member: the model changed; load the scenario of `epoch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reload {
    /// The new epoch.
    pub epoch: u64,
}
fixed!(Payload, Reload, "reload", Reload => [epoch]);

/// attacker → twin i (or, single-layer, agent i): per expected link, in the
/// delivery's order ([`twinlayer_core::topology::Topology::links_into`]),
/// the value, or `None` when cut. Encoded as the values (0 where cut)
/// followed by one 0/1 flag per link: the mask is the end-of-delivery
/// marker of a synchronous network.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Delivery {
    /// What got through, per link.
    pub links: Vec<Option<f64>>,
}

impl Payload for Delivery {
    const KIND: Kind = Kind::Delivery;
    const NAME: &'static str = "delivery";

    fn encode(&self, out: &mut Vec<f64>) {
        out.extend(self.links.iter().map(|v| v.unwrap_or(0.0)));
        out.extend(self.links.iter().map(|v| v.is_some().put()));
    }

    fn decode(p: &[f64]) -> Result<Self, Malformed> {
        let mut d = Self::default();
        d.decode_into(p)?;
        Ok(d)
    }

    fn decode_into(&mut self, p: &[f64]) -> Result<(), Malformed> {
        if p.len() % 2 != 0 {
            return Err(malformed(Self::NAME, format!("{} values: not values and a mask of one length", p.len())));
        }
        let (values, mask) = p.split_at(p.len() / 2);
        self.links.clear();
        for (&v, &m) in values.iter().zip(mask) {
            self.links.push(bool::get(Self::NAME, m)?.then_some(v));
        }
        Ok(())
    }
}

/// orchestrator → member: `member` is now its incarnation `incarnation`
/// and redoes step k: resend it what was sent it for step k and later, and
/// count nothing more from its earlier incarnations (a respawned member's old
/// process may still be alive, on a host cut off from the run).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resend {
    /// The respawned member.
    pub member: Member,
    /// Its incarnation now.
    pub incarnation: u32,
}

impl Payload for Resend {
    const KIND: Kind = Kind::Resend;
    const NAME: &'static str = "resend";

    fn encode(&self, out: &mut Vec<f64>) {
        out.extend([f64::from(self.member.role as u32), f64::from(self.member.id), f64::from(self.incarnation)]);
    }

    fn decode(p: &[f64]) -> Result<Self, Malformed> {
        let [role, id, incarnation] = exact(Self::NAME, p)?;
        let role = u32::try_from(u64::get(Self::NAME, role)?)
            .ok()
            .and_then(Role::from_u32)
            .ok_or_else(|| malformed(Self::NAME, format!("{role} is not a role")))?;
        let id = u64::get(Self::NAME, id)?;
        let id = u32::try_from(id).map_err(|_| malformed(Self::NAME, format!("{id} is not a follower id")))?;
        let incarnation = u64::get(Self::NAME, incarnation)?;
        let incarnation = u32::try_from(incarnation)
            .map_err(|_| malformed(Self::NAME, format!("{incarnation} is not an incarnation")))?;
        Ok(Self { member: Member { role, id }, incarnation })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<T: Wire + PartialEq + std::fmt::Debug>(v: T) {
        let mut p = Vec::new();
        v.encode(&mut p);
        assert_eq!(T::decode(&p).unwrap(), v);
    }

    fn round_trip_payload<T: Payload + PartialEq + std::fmt::Debug>(v: T) {
        let mut p = Vec::new();
        v.encode(&mut p);
        assert_eq!(T::decode(&p).unwrap(), v);
    }

    /// Guards exactness: every state decodes to the same bits, including -0 and subnormals.
    #[test]
    fn states_round_trip_exactly() {
        round_trip(LeaderState { k: 7, y0: -0.0 });
        round_trip(TwinState {
            k: 1 << 40,
            y: 0.1,
            y_next: 5e-324,
            sent: -0.0,
            u: -1.5,
            du: 1e300,
            phi_hat: 1.0,
            xi: -0.2,
            dos: true,
            memory: vec![],
        });
        // With a law's and a detector's memory after the fixed fields.
        round_trip(TwinState {
            k: 2,
            y: 0.1,
            y_next: 0.2,
            sent: 0.15,
            u: 0.3,
            du: 0.4,
            phi_hat: 0.5,
            xi: 0.6,
            dos: false,
            memory: vec![7.0, -0.0, 1.0, -0.0, 5e-324, 3.0],
        });
        round_trip(AgentState {
            k: 3,
            y: 0.3,
            y_next: 0.30000000000000004,
            u: 2.0,
            du: -0.0,
            ubar: 2.01,
            phi_hat: 0.9,
            dchi_hat: 0.001,
            dos: false,
            y_seen: 0.35,
            ref_next: -0.0,
            ref_now: 1e-310,
            memory: vec![0.5, 0.25, 0.25, 0.25],
        });
        round_trip(AttackerState { k: 9, dos: true, chi: vec![0.09, -0.18, 0.0], tape: vec![] });
        round_trip(AttackerState { k: 9, dos: false, chi: vec![0.5], tape: vec![1.0, 2.0, -3.5] });
    }

    /// Guards every message payload: each decodes to what was encoded, to the bit.
    #[test]
    fn payloads_round_trip_exactly() {
        round_trip_payload(LeaderOutput { y0: -0.0 });
        round_trip_payload(TwinOutput { yt: 5e-324 });
        round_trip_payload(AgentOutput { y: 1e300 });
        round_trip_payload(Measurement { y: -0.25 });
        round_trip_payload(Readings { reference: true, yt_next: 0.5, yt: -0.0, y: 1e-300 });
        round_trip_payload(Readings { reference: false, yt_next: 0.0, yt: 0.0, y: 2.0 });
        round_trip_payload(Reference { yt_next: 0.1, yt: -0.2 });
        round_trip_payload(Command { u: 2.5 });
        round_trip_payload(Actuation { ubar: -1.0 });
        round_trip_payload(Reload { epoch: 12 });
        round_trip_payload(Resend { member: Member::agent(7), incarnation: 3 });
        round_trip_payload(Delivery { links: vec![Some(0.25), None, Some(-0.0)] });
        let mut p = Vec::new();
        Delivery { links: vec![Some(-0.0)] }.encode(&mut p);
        assert!(Delivery::decode(&p).unwrap().links[0].unwrap().is_sign_negative());
    }

    /// Guards that malformed payloads are errors with a reason, never misread.
    #[test]
    fn malformed_payloads_are_rejected() {
        assert!(LeaderState::decode(&[1.0]).unwrap_err().why.contains("1 values, expected 2"));
        assert!(LeaderState::decode(&[1.5, 0.0]).unwrap_err().why.contains("not a step"));
        // Nine fixed fields (the flag last), then the memory.
        let z = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(TwinState::decode(&[&z[..], &[0.5]].concat()).unwrap_err().why.contains("not a flag"));
        assert!(TwinState::decode(&z).unwrap_err().why.contains("8 values, expected at least 9"));
        assert!(AttackerState::decode(&[]).is_err());
        assert!(AttackerState::decode(&[1.0, 0.0, 3.0, 0.5]).unwrap_err().why.contains("χ of 3 followers in 1 values"));
        assert!(Delivery::decode(&[1.0, 2.0, 1.0]).is_err());
        assert!(Delivery::decode(&[1.0, 2.0]).unwrap_err().why.contains("not a flag"));
        assert!(Reference::decode(&[1.0]).is_err());
        assert!(Resend::decode(&[9.0, 1.0, 0.0]).unwrap_err().why.contains("not a role"));
        assert!(Reload::decode(&[-1.0]).unwrap_err().why.contains("not a step"));
    }
}
