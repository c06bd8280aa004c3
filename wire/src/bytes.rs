//! A message as bytes, for transports that carry bytes rather than typed
//! samples (Zenoh, between hosts): the header's fields and the values' bit
//! patterns, little-endian. What is decoded is what was encoded, to the bit.

use crate::msg::{Header, Message};

/// Bytes of a header on the wire: kind, role, id, incarnation (u32 each),
/// step and epoch (u64 each), little-endian.
pub const HEADER_BYTES: usize = 32;

/// `header` and `payload` as the bytes of a message.
pub fn encode(header: &Header, payload: &[f64], out: &mut Vec<u8>) {
    out.clear();
    for v in [header.kind, header.role, header.id, header.incarnation] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [header.k, header.epoch] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in payload {
        out.extend_from_slice(&v.to_bits().to_le_bytes());
    }
}

/// Why bytes are not a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Shorter than a header, or not a header and whole f64 values.
    #[error("{0} bytes are not a header and whole f64 values")]
    Length(usize),
    /// The header names no known kind or sender.
    #[error(transparent)]
    Header(#[from] crate::msg::MalformedHeader),
}

/// The message in `bytes`, checked.
pub fn decode(bytes: &[u8]) -> Result<Message, WireError> {
    let (header, payload) = decode_raw(bytes)?;
    Ok(header.message(&payload)?)
}

/// The header and values in `bytes`, their lengths checked, nothing else:
/// what a gateway forwards for its receiver to check.
pub fn decode_raw(bytes: &[u8]) -> Result<(Header, Vec<f64>), WireError> {
    if bytes.len() < HEADER_BYTES || (bytes.len() - HEADER_BYTES) % 8 != 0 {
        return Err(WireError::Length(bytes.len()));
    }
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
    let header = Header {
        kind: u32_at(0),
        role: u32_at(4),
        id: u32_at(8),
        incarnation: u32_at(12),
        k: u64_at(16),
        epoch: u64_at(24),
    };
    let payload: Vec<f64> = bytes[HEADER_BYTES..].chunks_exact(8).map(|c| f64::from_bits(u64_at_slice(c))).collect();
    Ok((header, payload))
}

fn u64_at_slice(c: &[u8]) -> u64 {
    u64::from_le_bytes(c.try_into().expect("8 bytes"))
}
