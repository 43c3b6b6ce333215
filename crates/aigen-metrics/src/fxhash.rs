//! A small, fast, deterministic hasher (rustc's FxHash) for the hot maps keyed by word ids and
//! n-grams. std's SipHash is built to resist hash flooding, which costs several times more per
//! key here and buys nothing: keys come from the user's own files, and a slow map would only
//! make their run slower. Iteration order of these maps is never observed, so results do not
//! depend on the hasher.

use std::hash::{BuildHasherDefault, Hasher};

#[derive(Clone, Copy, Default)]
pub struct FxHasher {
    hash: u64,
}

const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl FxHasher {
    #[inline]
    fn add(&mut self, word: u64) {
        self.hash = (self.hash.rotate_left(5) ^ word).wrapping_mul(SEED);
    }
}

impl Hasher for FxHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            self.add(u64::from_le_bytes(c.try_into().expect("8 bytes")));
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mut b = [0u8; 8];
            b[..rest.len()].copy_from_slice(rest);
            self.add(u64::from_le_bytes(b));
        }
    }
    #[inline]
    fn write_u8(&mut self, i: u8) {
        self.add(i as u64);
    }
    #[inline]
    fn write_u32(&mut self, i: u32) {
        self.add(i as u64);
    }
    #[inline]
    fn write_u64(&mut self, i: u64) {
        self.add(i);
    }
    #[inline]
    fn write_usize(&mut self, i: usize) {
        self.add(i as u64);
    }
    #[inline]
    fn finish(&self) -> u64 {
        self.hash
    }
}

pub type FxBuild = BuildHasherDefault<FxHasher>;
pub type FxHashMap<K, V> = std::collections::HashMap<K, V, FxBuild>;
pub type FxHashSet<K> = std::collections::HashSet<K, FxBuild>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_work_and_hashes_differ() {
        let mut m: FxHashMap<Vec<u32>, u32> = FxHashMap::default();
        for i in 0..1000u32 {
            m.insert(vec![i, i + 1], i);
        }
        assert_eq!(m.len(), 1000);
        assert_eq!(m.get(&[7u32, 8][..]), Some(&7));
        let h = |v: &[u32]| {
            use std::hash::BuildHasher;
            FxBuild::default().hash_one(v)
        };
        assert_ne!(h(&[1, 2]), h(&[2, 1]));
    }
}
