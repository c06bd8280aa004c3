//! Payloads: role states and step values as f64 slices. f64 values travel as
//! their bits; steps (< 2^53) and flags are exact in f64 too, so decoding
//! returns exactly what was encoded.

use twinlayer_core::agent::AgentState;
use twinlayer_core::attacker::AttackerState;
use twinlayer_core::leader::LeaderState;
use twinlayer_core::twin::TwinState;

use crate::msg::{Member, Role};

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

fn step(what: &'static str, v: f64) -> Result<u64, Malformed> {
    if v >= 0.0 && v.fract() == 0.0 && v < 9_007_199_254_740_992.0 {
        Ok(v as u64)
    } else {
        Err(malformed(what, format!("{v} is not a step")))
    }
}

fn flag(what: &'static str, v: f64) -> Result<bool, Malformed> {
    match v {
        0.0 => Ok(false),
        1.0 => Ok(true),
        _ => Err(malformed(what, format!("{v} is not a flag"))),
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

impl Wire for LeaderState {
    const NAME: &'static str = "leader state";

    fn encode(&self, out: &mut Vec<f64>) {
        out.extend([self.k as f64, self.y0]);
    }

    fn decode(p: &[f64]) -> Result<Self, Malformed> {
        let [k, y0] = exact(Self::NAME, p)?;
        Ok(Self { k: step(Self::NAME, k)?, y0 })
    }
}

impl Wire for TwinState {
    const NAME: &'static str = "twin state";

    fn encode(&self, out: &mut Vec<f64>) {
        out.extend([
            self.k as f64,
            self.y,
            self.y_next,
            self.u,
            self.du,
            self.phi_hat,
            self.xi,
            f64::from(u8::from(self.dos)),
        ]);
    }

    fn decode(p: &[f64]) -> Result<Self, Malformed> {
        let [k, y, y_next, u, du, phi_hat, xi, dos] = exact(Self::NAME, p)?;
        Ok(Self { k: step(Self::NAME, k)?, y, y_next, u, du, phi_hat, xi, dos: flag(Self::NAME, dos)? })
    }
}

impl Wire for AgentState {
    const NAME: &'static str = "agent state";

    fn encode(&self, out: &mut Vec<f64>) {
        out.extend([
            self.k as f64,
            self.y,
            self.y_next,
            self.u,
            self.du,
            self.ubar,
            self.phi_hat,
            self.dchi_hat,
            f64::from(u8::from(self.dos)),
        ]);
    }

    fn decode(p: &[f64]) -> Result<Self, Malformed> {
        let [k, y, y_next, u, du, ubar, phi_hat, dchi_hat, dos] = exact(Self::NAME, p)?;
        Ok(Self { k: step(Self::NAME, k)?, y, y_next, u, du, ubar, phi_hat, dchi_hat, dos: flag(Self::NAME, dos)? })
    }
}

impl Wire for AttackerState {
    const NAME: &'static str = "attacker state";

    fn encode(&self, out: &mut Vec<f64>) {
        out.extend([self.k as f64, f64::from(u8::from(self.dos))]);
        out.extend_from_slice(&self.chi);
    }

    fn decode(p: &[f64]) -> Result<Self, Malformed> {
        if p.len() < 2 {
            return Err(malformed(Self::NAME, format!("{} values, expected at least 2", p.len())));
        }
        Ok(Self { k: step(Self::NAME, p[0])?, dos: flag(Self::NAME, p[1])?, chi: p[2..].to_vec() })
    }
}

/// What reached a twin (or, single-layer, an agent): per expected link, the
/// value or `None` when cut. Encoded as the values (0 where cut) followed by
/// one 0/1 flag per link.
pub fn encode_delivery(links: &[Option<f64>], out: &mut Vec<f64>) {
    out.extend(links.iter().map(|v| v.unwrap_or(0.0)));
    out.extend(links.iter().map(|v| f64::from(u8::from(v.is_some()))));
}

/// Decodes a delivery of `n` links into `out`.
pub fn decode_delivery(p: &[f64], n: usize, out: &mut Vec<Option<f64>>) -> Result<(), Malformed> {
    const WHAT: &str = "delivery";
    if p.len() != 2 * n {
        return Err(malformed(WHAT, format!("{} values for {n} links, expected {}", p.len(), 2 * n)));
    }
    out.clear();
    for i in 0..n {
        out.push(flag(WHAT, p[n + i])?.then_some(p[i]));
    }
    Ok(())
}

/// A member as a payload (`Resend`): its role and id.
pub fn encode_member(m: Member) -> [f64; 2] {
    [f64::from(m.role as u32), f64::from(m.id)]
}

/// Decodes a member payload.
pub fn member(p: &[f64]) -> Result<Member, Malformed> {
    const WHAT: &str = "member";
    let [role, id] = exact(WHAT, p)?;
    let role = u32::try_from(step(WHAT, role)?)
        .ok()
        .and_then(Role::from_u32)
        .ok_or_else(|| malformed(WHAT, format!("{role} is not a role")))?;
    let id = step(WHAT, id)?;
    let id = u32::try_from(id).map_err(|_| malformed(WHAT, format!("{id} is not a follower id")))?;
    Ok(Member { role, id })
}

/// The single value of a payload (`LeaderOutput`, `TwinOutput`, `Command`, …).
pub fn one(what: &'static str, p: &[f64]) -> Result<f64, Malformed> {
    let [v] = exact(what, p)?;
    Ok(v)
}

/// The two values of a `Reference`: ỹ(k+1), ỹ(k).
pub fn two(what: &'static str, p: &[f64]) -> Result<(f64, f64), Malformed> {
    let [a, b] = exact(what, p)?;
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<T: Wire + PartialEq + std::fmt::Debug>(v: T) {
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
            u: -1.5,
            du: 1e300,
            phi_hat: 1.0,
            xi: -0.2,
            dos: true,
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
        });
        round_trip(AttackerState { k: 9, dos: true, chi: vec![0.09, -0.18, 0.0] });
    }

    /// Guards that malformed payloads are errors with a reason, never misread.
    #[test]
    fn malformed_payloads_are_rejected() {
        assert!(LeaderState::decode(&[1.0]).unwrap_err().why.contains("1 values, expected 2"));
        assert!(LeaderState::decode(&[1.5, 0.0]).unwrap_err().why.contains("not a step"));
        assert!(TwinState::decode(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]).unwrap_err().why.contains("not a flag"));
        assert!(AttackerState::decode(&[]).is_err());
        let mut out = Vec::new();
        assert!(decode_delivery(&[1.0, 2.0, 1.0], 2, &mut out).is_err());
        assert!(decode_delivery(&[1.0, 2.0], 1, &mut out).is_err());
    }

    /// Guards the delivery mask: cut links come back as None, delivered values exactly.
    #[test]
    fn deliveries_round_trip() {
        let links = [Some(0.25), None, Some(-0.0)];
        let mut p = Vec::new();
        encode_delivery(&links, &mut p);
        let mut out = Vec::new();
        decode_delivery(&p, 3, &mut out).unwrap();
        assert_eq!(out.len(), 3);
        assert_eq!(out[0], Some(0.25));
        assert_eq!(out[1], None);
        assert!(out[2].unwrap().is_sign_negative());
    }
}
