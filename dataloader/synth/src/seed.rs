//! Seed derivation: every random stream of the synthetic world (a town, a scene, an agent, an image)
//! gets its own ChaCha8 generator derived from the dataset seed and a name, so results never depend
//! on the order in which work is scheduled or on the number of threads.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a strong 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A 64-bit sub-seed from the dataset `seed`, a stream `name` and an index.
pub fn sub_seed(seed: u64, name: &str, index: u64) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in name.as_bytes() {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    mix64(mix64(seed ^ h).wrapping_add(mix64(index)))
}

/// The random stream called `name`/`index` of the dataset seeded with `seed`.
pub fn stream(seed: u64, name: &str, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(sub_seed(seed, name, index))
}

/// Stateless noise in `[0, 1)` for integer lattice coordinates (textures, sensor noise).
pub fn lattice_noise(x: i64, y: i64, salt: u64) -> f32 {
    let h = mix64(
        (x as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ mix64((y as u64) ^ salt.rotate_left(17)),
    );
    (h >> 40) as f32 / (1u64 << 24) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_stable_and_distinct() {
        let a: u64 = stream(7, "scene", 3).random();
        let b: u64 = stream(7, "scene", 3).random();
        let c: u64 = stream(7, "scene", 4).random();
        let d: u64 = stream(8, "scene", 3).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
        let n = lattice_noise(-5, 12, 99);
        assert!((0.0..1.0).contains(&n));
        assert_eq!(n, lattice_noise(-5, 12, 99));
    }
}
