//! SHA-256 in lower-case hex: what provenance files, shard records and checkpoint manifests
//! store, so one helper names the digest the same way everywhere.

use crate::error::{DataError, Result};
use sha2::Digest;
use std::path::Path;

pub fn sha256_hex(bytes: &[u8]) -> String {
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// 64-bit FNV-1a's offset basis: where [`fnv1a64_from`] starts unless a seed is mixed in.
pub const FNV1A64_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// 64-bit FNV-1a over `bytes` from state `h`: a fixed, platform-independent hash (std's
/// hasher is not stable across builds) for seeds and plan fingerprints, not for integrity.
pub fn fnv1a64_from(h: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(h, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// 64-bit FNV-1a of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    fnv1a64_from(FNV1A64_OFFSET, bytes)
}

/// The first 12 characters of a digest, for messages; safe on any recorded string (a
/// damaged record may hold anything, multi-byte characters included).
pub fn short(digest: &str) -> String {
    digest.chars().take(12).collect()
}

/// The digest of a whole file.
pub fn sha256_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    Ok(sha256_hex(&bytes))
}

#[cfg(test)]
mod tests {
    #[test]
    fn known_digest() {
        assert_eq!(
            super::sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
