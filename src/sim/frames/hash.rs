//! SplitMix64 hashing: seeds and lattice indices mixed into portable 64-bit hashes and
//! uniform numbers, the same on every machine and in any thread order.

/// SplitMix64 finaliser: a portable 64-bit mix.
#[inline]
pub(super) fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a lattice point of a texture layer.
#[inline]
pub(super) fn hash(seed: u64, layer: u64, ix: i64, iy: i64) -> u64 {
    mix(seed
        .wrapping_add(layer.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add((ix as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93))
        .wrapping_add((iy as u64).wrapping_mul(0xA076_1D64_78BD_642F))
        .wrapping_add(0x2545_F491_4F6C_DD1D))
}

/// The hash as a uniform number in [0, 1).
#[inline]
pub(super) fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}
