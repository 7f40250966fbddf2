//! Branch-free `exp` and `ln` for `f32` that the compiler vectorises inside loops (the
//! histogram filter's passes, the bearing expert's kernel).
//!
//! `fast_exp`: relative error below 2e-7 on [-87, 88]; returns 0 below -87.33 (where f32
//! would be denormal) and for −∞. `fast_ln`: absolute error below 2e-7 for normal positive
//! inputs; returns −∞ for 0 and for denormals. (Their accuracy tests live with the histogram
//! filter's kernels, `loci-filter-histogram::fastmath`.)

const LOG2_E: f32 = std::f32::consts::LOG2_E;
const LN_2: f32 = std::f32::consts::LN_2;

/// e^x (see the module docs for accuracy and range).
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let xc = x.clamp(-87.0, 88.0);
    let t = xc * LOG2_E;
    // Round to nearest via the 1.5·2^23 trick (exact for |t| < 2^22): the low mantissa bits
    // of `biased` hold n + 2^22. Integer arithmetic on the bits (not an `as` cast, which
    // Rust saturates and the compiler cannot vectorise) gives 2^n.
    let biased = t + 12_582_912.0;
    let n = biased - 12_582_912.0;
    // Cody–Waite reduction: f = x − n·ln2 with ln2 split in a high part exact in f32 and a
    // low correction, so f keeps full precision even for |x| near 88.
    let f = (xc - n * 0.693_145_75) - n * 1.428_606_8e-6; // |f| ≤ ln2 / 2
    // Taylor polynomial of e^f to degree 7 (Horner).
    let p = 1.0
        + f * (1.0
            + f * (0.5
                + f * (1.0 / 6.0
                    + f * (1.0 / 24.0
                        + f * (1.0 / 120.0 + f * (1.0 / 720.0 + f * (1.0 / 5040.0)))))));
    let n_bits = biased.to_bits().wrapping_sub(0x4B40_0000); // n as two's complement
    let scale = f32::from_bits(n_bits.wrapping_add(127) << 23);
    let r = p * scale;
    if x < -87.33 { 0.0 } else { r }
}

/// ln(x) for x ≥ 0 (see the module docs).
#[inline(always)]
pub fn fast_ln(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000); // [1, 2)
    let big = m > std::f32::consts::SQRT_2;
    m = if big { m * 0.5 } else { m };
    e += big as i32;
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let ln_m =
        2.0 * s * (1.0 + s2 * (1.0 / 3.0 + s2 * (1.0 / 5.0 + s2 * (1.0 / 7.0 + s2 * (1.0 / 9.0)))));
    let r = e as f32 * LN_2 + ln_m;
    if x < f32::MIN_POSITIVE {
        f32::NEG_INFINITY
    } else {
        r
    }
}
