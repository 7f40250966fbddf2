//! One stable, non-cryptographic content hash for the whole workspace: 64-bit FNV-1a.
//!
//! Used wherever a value must be the same across builds, platforms and runs — prompt
//! versions, cache keys, the hashed n-gram encoder's buckets, configuration hashes. It is not
//! for security (FNV is trivially forgeable) and not for hash tables of untrusted keys.

/// FNV-1a offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a prime.
pub const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// A streaming 64-bit FNV-1a hasher.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StableHash(u64);

impl Default for StableHash {
    fn default() -> Self {
        StableHash::new()
    }
}

impl StableHash {
    /// A hasher at the offset basis.
    pub const fn new() -> StableHash {
        StableHash(FNV_OFFSET)
    }

    /// A hasher whose start is the offset basis XOR `seed` (a family of hashes).
    pub const fn seeded(seed: u64) -> StableHash {
        StableHash(FNV_OFFSET ^ seed)
    }

    /// Feeds `bytes`.
    pub fn bytes(&mut self, bytes: &[u8]) -> &mut StableHash {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(FNV_PRIME);
        }
        self
    }

    /// Feeds `bytes` followed by the separator byte `0xff`, so that a sequence of parts
    /// hashes differently from their concatenation (`"ab","c"` ≠ `"a","bc"` for UTF-8 text,
    /// which never contains `0xff`).
    pub fn part(&mut self, bytes: &[u8]) -> &mut StableHash {
        self.bytes(bytes).bytes(&[0xff])
    }

    /// The hash so far.
    pub const fn finish(&self) -> u64 {
        self.0
    }
}

/// The hash of `bytes`.
pub fn stable_hash(bytes: &[u8]) -> u64 {
    StableHash::new().bytes(bytes).finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_published_fnv1a_test_vectors() {
        assert_eq!(stable_hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(stable_hash(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(stable_hash(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn parts_are_separated_and_seeds_give_other_hashes() {
        let ab_c = StableHash::new().part(b"ab").part(b"c").finish();
        let a_bc = StableHash::new().part(b"a").part(b"bc").finish();
        assert_ne!(ab_c, a_bc);
        assert_ne!(
            StableHash::seeded(1).bytes(b"x").finish(),
            StableHash::seeded(2).bytes(b"x").finish()
        );
        assert_eq!(
            StableHash::seeded(0).bytes(b"x").finish(),
            stable_hash(b"x")
        );
    }
}
