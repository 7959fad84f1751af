//! Hashing and value noise for procedural textures: every generator draws
//! its lattice values from here, so the same seed and coordinates always give
//! the same texture.

/// A well-mixed 64-bit hash of a seed and two lattice coordinates.
pub fn hash(a: u64, b: i64, c: i64) -> u64 {
    let mut x = a ^ (b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (c as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    x ^= x >> 33;
    x = x.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    x ^= x >> 29;
    x
}

/// A hash as a number in [0, 1) (its top 53 bits).
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Lane `k` (0–4) of a hash as a number in [0, 1): five independent 24-bit
/// draws from one hash.
pub fn lane(h: u64, k: u32) -> f32 {
    ((h >> (8 * k)) & 0xFF_FFFF) as f32 / 16_777_216.0
}

/// Smooth value noise in [0, 1] on a unit lattice (smoothstep-interpolated).
pub fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (x - fx, y - fy);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let v = |a, b| unit(hash(seed, a, b));
    let top = v(ix, iy) + sx * (v(ix + 1, iy) - v(ix, iy));
    let bottom = v(ix, iy + 1) + sx * (v(ix + 1, iy + 1) - v(ix, iy + 1));
    top + sy * (bottom - top)
}
