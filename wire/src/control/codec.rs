//! The control plane's encoding, and the only place that names it: postcard
//! (serde), preceded by the protocol version as a varint. The design card
//! named bincode, whose development has ceased (DESIGN.md §7).

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{Command, Reply, VERSION};

/// Why bytes are not a message of this protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Another version of the protocol.
    #[error(
        "protocol version {got}, but this twinlayer speaks version {VERSION}: use one twinlayer for the run and ctl"
    )]
    Version {
        /// The version in the message.
        got: u16,
    },
    /// Not a message at all.
    #[error("malformed control message ({len} bytes): {detail}")]
    Malformed {
        /// Its length.
        len: usize,
        /// What the decoder said.
        detail: String,
    },
}

/// `value` as the bytes of a message of this protocol (the host daemon's
/// messages use it too).
pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    let mut out = postcard::to_stdvec(&VERSION).expect("a u16 always encodes");
    out.extend(postcard::to_stdvec(value).expect("control messages always encode"));
    out
}

/// A message of this protocol from its bytes.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let malformed = |e: postcard::Error| DecodeError::Malformed { len: bytes.len(), detail: e.to_string() };
    let (got, rest) = postcard::take_from_bytes::<u16>(bytes).map_err(malformed)?;
    if got != VERSION {
        return Err(DecodeError::Version { got });
    }
    let (value, rest) = postcard::take_from_bytes::<T>(rest).map_err(malformed)?;
    if !rest.is_empty() {
        return Err(DecodeError::Malformed {
            len: bytes.len(),
            detail: format!("{} bytes after the message", rest.len()),
        });
    }
    Ok(value)
}

/// A request's bytes.
pub fn encode_command(c: &Command) -> Vec<u8> {
    encode(c)
}

/// A request from its bytes.
pub fn decode_command(bytes: &[u8]) -> Result<Command, DecodeError> {
    decode(bytes)
}

/// A reply's bytes.
pub fn encode_reply(r: &Reply) -> Vec<u8> {
    encode(r)
}

/// A reply from its bytes.
pub fn decode_reply(bytes: &[u8]) -> Result<Reply, DecodeError> {
    decode(bytes)
}

#[cfg(test)]
mod tests {
    use twinlayer_core::live::Change;

    use super::*;
    use crate::control::{Answer, MemberStatus, Refusal, Status};

    /// Guards that every command and reply survives the wire exactly,
    /// including the live changes with their optional fields.
    #[test]
    fn round_trip() {
        let commands = [
            Command::Status,
            Command::Pause,
            Command::Resume,
            Command::Step { steps: 7 },
            Command::Rate { hz: Some(50.0) },
            Command::Rate { hz: None },
            Command::Stop,
            Command::Kill { member: "agent-2".into() },
            Command::Change(Change::DosStart { links: None, steps: None }),
            Command::Change(Change::DosStart {
                links: Some(vec!["0->1".parse().unwrap(), "3->2".parse().unwrap()]),
                steps: Some(40),
            }),
            Command::Change(Change::DosStop),
            Command::Change(Change::AaSet { follower: 3, signal: "0.1*sin(t)".into(), gain: None }),
            Command::Change(Change::AaClear { follower: 3 }),
        ];
        for c in commands {
            assert_eq!(decode_command(&encode_command(&c)).unwrap(), c);
        }
        let status = Status {
            run: "r@/x".into(),
            folder: "/x".into(),
            scenario: "paper".into(),
            pid: 12,
            step: 40,
            steps: 1000,
            paused: true,
            rate: Some(50.0),
            measured_rate: 49.5,
            window: 1,
            epoch: 2,
            members: vec![MemberStatus {
                member: "leader".into(),
                pid: 13,
                incarnation: 1,
                last_step: 40,
                host: Some("edge".into()),
            }],
            attacks: vec!["DoS on every link".into()],
            pending: vec![],
            events: vec!["40: respawned".into()],
            errors: vec![(39, 0.1, 0.2), (40, 0.15, -0.0)],
            alarms: vec!["chi2 on 0->1 (TL) since 400".into()],
        };
        for r in [
            Ok(Answer::Status(Box::new(status))),
            Ok(Answer::Accepted { step: 41, effect: "paused".into(), warnings: vec!["w".into()] }),
            Err(Refusal::Change("no DoS is on at step 41".to_owned())),
        ] {
            assert_eq!(decode_reply(&encode_reply(&r)).unwrap(), r);
        }
    }

    /// Guards the refusals of bad bytes: empty, truncated, trailing garbage,
    /// an unknown command and another protocol version each get a specific error.
    #[test]
    fn bad_messages_are_refused() {
        let good = encode_command(&Command::Step { steps: 300 });
        assert!(matches!(decode_command(&[]), Err(DecodeError::Malformed { .. })));
        assert!(matches!(decode_command(&good[..good.len() - 1]), Err(DecodeError::Malformed { .. })));
        let mut long = good.clone();
        long.push(0);
        let e = decode_command(&long).unwrap_err();
        assert!(e.to_string().contains("1 bytes after the message"), "{e}");
        let mut unknown = postcard::to_stdvec(&VERSION).unwrap();
        unknown.push(200);
        assert!(matches!(decode_command(&unknown), Err(DecodeError::Malformed { .. })));
        let mut other = postcard::to_stdvec(&(VERSION + 1)).unwrap();
        other.extend_from_slice(&good[1..]);
        let e = decode_command(&other).unwrap_err();
        assert_eq!(e, DecodeError::Version { got: VERSION + 1 });
        assert!(e.to_string().contains(&format!("speaks version {VERSION}")), "{e}");
    }
}
