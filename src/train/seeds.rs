//! Seed derivation: every random stream of a run is a pure function of the run seed and of
//! *what* it is for (initialisation, the e-th episode of update u, its action sampling), never
//! of which thread ran it. A run is therefore reproducible for any thread count up to the
//! summation order of the shards' gradients, and a resumed run regenerates exactly the episodes
//! an uninterrupted run would have seen.

/// SplitMix64 finaliser: a bijective 64-bit mixer.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Combine a run seed with a stream label and indices.
pub fn derive(seed: u64, stream: u64, a: u64, b: u64) -> u64 {
    mix(mix(mix(seed ^ mix(stream)) ^ a) ^ b.wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

pub const INIT: u64 = 1;
pub const EPISODE: u64 = 2;
pub const ACTIONS: u64 = 3;
pub const EVAL: u64 = 4;
