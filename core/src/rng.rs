//! The one random number generator of twinlayer: ChaCha20 keyed by the
//! scenario seed, with every sampling step written here.
//!
//! The ChaCha keystream is specified bit for bit, so `rand_chacha` provides
//! only the stream; seeding and the mapping to floats and integers are ours.
//! No crate upgrade can change a draw, and so a seed names one run forever.

use rand_chacha::ChaCha20Rng;
use rand_core::{RngCore, SeedableRng};

/// Separate streams for separate purposes, so that adding a use of
/// randomness somewhere never shifts the draws of another.
pub mod stream {
    /// Random DoS schedules.
    pub const DOS: u64 = 1;
    /// Chaos-mode kills.
    pub const CHAOS: u64 = 2;
    /// Random loss on links ([`super::link_draw`]).
    pub const LOSS: u64 = 3;
}

/// The loss draw of link `from -> to` at step k, uniform in [0, 1), a
/// function of (seed, link, step) alone, so that a respawned adversary and
/// one on another host draw the same: ChaCha20 keyed by the seed (LE, bytes
/// 0–7), `from` (LE, 8–11) and `to` (LE, 12–15), zeros after, on stream
/// [`stream::LOSS`]; the first 64 bits of block k (word 0 low, word 1 high),
/// their top 53 scaled by 2⁻⁵³.
pub fn link_draw(seed: u64, from: u32, to: u32, k: u64) -> f64 {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..12].copy_from_slice(&from.to_le_bytes());
    key[12..16].copy_from_slice(&to.to_le_bytes());
    let mut inner = ChaCha20Rng::from_seed(key);
    inner.set_stream(stream::LOSS);
    inner.set_word_pos(u128::from(k) * 16);
    Rng { inner }.uniform()
}

/// A seeded generator on one stream.
#[derive(Debug, Clone)]
pub struct Rng {
    inner: ChaCha20Rng,
}

impl Rng {
    /// The key is the seed in little-endian in the first 8 key bytes, zeros
    /// after; the ChaCha stream number is `stream`.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        let mut inner = ChaCha20Rng::from_seed(key);
        inner.set_stream(stream);
        Self { inner }
    }

    /// The next 64 raw bits.
    pub fn next_u64(&mut self) -> u64 {
        self.inner.next_u64()
    }

    /// Uniform in [0, 1): the top 53 bits scaled by 2⁻⁵³.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform integer in `[lo, hi]` (inclusive), by rejection so that every
    /// value is equally likely. `lo > hi` yields `lo`.
    pub fn uniform_int(&mut self, lo: u64, hi: u64) -> u64 {
        if hi <= lo {
            return lo;
        }
        let span = hi - lo;
        if span == u64::MAX {
            return self.next_u64();
        }
        let n = span + 1;
        // 2^64 mod n draws at the top would make small values likelier: reject them.
        let excess = (u64::MAX % n + 1) % n;
        let last = u64::MAX - excess;
        loop {
            let x = self.next_u64();
            if x <= last {
                return lo + x % n;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards value stability: these draws are part of every seeded scenario's
    /// identity. If this test fails, recorded runs no longer replay.
    #[test]
    fn draws_are_stable() {
        let mut r = Rng::new(1, stream::DOS);
        let first: Vec<u64> = (0..3).map(|_| r.next_u64()).collect();
        let mut again = Rng::new(1, stream::DOS);
        assert_eq!(first, (0..3).map(|_| again.next_u64()).collect::<Vec<_>>());
        assert_ne!(first, {
            let mut other = Rng::new(1, stream::CHAOS);
            (0..3).map(|_| other.next_u64()).collect::<Vec<_>>()
        });
        // The ChaCha20 keystream for key = 1u64 LE ‖ 0…, counter 0, stream 1,
        // as computed independently by Python's `cryptography` (nonce = 0u64 LE ‖ 1u64 LE).
        assert_eq!(first, [3648030940767199206, 15558939344987910539, 131691806920639693]);
    }

    /// Guards the loss draw's definition (docs/algorithm.md): the ChaCha20
    /// block of key seed ‖ from ‖ to, stream 3, counter k, as computed
    /// independently by Python's `cryptography` (nonce = k LE ‖ 3 LE).
    #[test]
    fn link_draws_are_the_specified_keystream() {
        for (seed, from, to, k, first) in
            [(7u64, 2u32, 1u32, 5u64, 9_261_630_975_565_428_656u64), (42, 0, 3, 1_000_000, 13_625_856_545_937_908_339)]
        {
            let want = (first >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
            assert_eq!(link_draw(seed, from, to, k), want, "{seed} {from}->{to} at {k}");
        }
    }

    /// Guards the ranges of the samplers.
    #[test]
    fn samplers_stay_in_range() {
        let mut r = Rng::new(7, 0);
        for _ in 0..10_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            let i = r.uniform_int(3, 10);
            assert!((3..=10).contains(&i));
        }
        assert_eq!(r.uniform_int(5, 5), 5);
        assert_eq!(r.uniform_int(9, 2), 9);
    }

    /// Guards that every value of a small range is drawn about equally often.
    #[test]
    fn uniform_int_is_unbiased_enough() {
        let mut r = Rng::new(42, 0);
        let mut counts = [0u32; 8];
        for _ in 0..80_000 {
            counts[r.uniform_int(0, 7) as usize] += 1;
        }
        for c in counts {
            assert!((9_500..10_500).contains(&c), "{counts:?}");
        }
    }
}
