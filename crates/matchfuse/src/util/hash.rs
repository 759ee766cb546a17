//! A fast hasher for integer cell keys: TSDF blocks, the registration
//! surfaces' query grid. std's SipHash is DoS-resistant and several times
//! slower; keys here are not attacker-controlled.

use std::hash::{BuildHasherDefault, Hasher};

#[derive(Default, Clone, Copy)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }

    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }

    #[inline]
    fn write_u64(&mut self, x: u64) {
        // Fibonacci multiply, then fold the high bits down (hashbrown uses the top 7 bits).
        let h = (self.0 ^ x).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = h ^ (h >> 29);
    }
}

pub type BuildKeyHasher = BuildHasherDefault<KeyHasher>;
pub type KeyMap<V> = std::collections::HashMap<u64, V, BuildKeyHasher>;

/// Pack a cell coordinate (each in ±2^20) into one u64.
#[inline]
pub fn pack(b: [i32; 3]) -> u64 {
    let f = |v: i32| ((v + (1 << 20)) as u64) & 0x1F_FFFF;
    f(b[0]) | (f(b[1]) << 21) | (f(b[2]) << 42)
}

#[inline]
pub fn unpack(k: u64) -> [i32; 3] {
    let f = |v: u64| (v & 0x1F_FFFF) as i32 - (1 << 20);
    [f(k), f(k >> 21), f(k >> 42)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_round_trips() {
        for b in [[0, 0, 0], [-1, 5, -7], [1 << 19, -(1 << 19), 12345]] {
            assert_eq!(unpack(pack(b)), b);
        }
    }
}
