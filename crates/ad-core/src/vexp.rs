//! A branch-free `exp` that the compiler can vectorise (public: the `gp`
//! crate's kernels use it too).
//!
//! A kernel matrix spends most of its time in `exp` (`n^2 / 2` calls for a
//! Gram matrix). `f64::exp` is a call into libm, one value at a time; this
//! version is plain arithmetic, so a loop over a column becomes SIMD code.
//! Accuracy: within 2 ulp of the correctly rounded value on `[-708, 709]`
//! (checked against `f64::exp` in the tests); below `-708` it returns 0 (the
//! true value is below `3.3e-308`), above `709` it returns `exp(709)`.
//! `exp(0) = 1` exactly.
//!
//! Method (Cody-Waite): `x = k ln 2 + r` with `k = round(x / ln 2)`,
//! `|r| <= ln(2)/2`, `exp(r)` by its Taylor polynomial of degree 12
//! (truncation error below `2e-16` relative), then scaling by `2^k` through
//! the exponent bits. The same method as the `gp` crate's kernels, which
//! `ad-core` cannot depend on.

const LOG2E: f64 = std::f64::consts::LOG2_E;
/// `ln 2` split so that `k * LN2_HI` is exact for `|k| < 2^11`.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 * 2^52`: adding it rounds to an integer held in the low mantissa bits.
const SHIFT: f64 = 6_755_399_441_055_744.0;

/// `1 / k!` for `k = 12 .. 0`, Horner order.
const C: [f64; 13] = [
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
    1.0,
    1.0,
];

/// `a * b + c`, one fused instruction when the build targets FMA (the
/// workspace builds for x86-64-v3), a separate multiply and add otherwise
/// (where `mul_add` would be a slow library call).
#[inline(always)]
pub fn madd(a: f64, b: f64, c: f64) -> f64 {
    #[cfg(target_feature = "fma")]
    {
        a.mul_add(b, c)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        a * b + c
    }
}

/// `exp(x)`; see the module docs for the accuracy.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.clamp(-708.0, 709.0);
    let kf = madd(xc, LOG2E, SHIFT);
    let k = kf - SHIFT;
    let r = madd(-k, LN2_LO, madd(-k, LN2_HI, xc));
    let mut p = C[0];
    for &c in &C[1..] {
        p = madd(p, r, c);
    }
    // k as an integer from the low bits of kf, then 2^k from its exponent.
    let ki = (kf.to_bits() as i64).wrapping_sub(SHIFT.to_bits() as i64);
    let scale = f64::from_bits((ki.wrapping_add(1023) as u64) << 52);
    let y = p * scale;
    if x < -708.0 { 0.0 } else { y }
}

#[cfg(test)]
mod tests {
    use super::exp;

    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (b.abs() * f64::EPSILON)
    }

    #[test]
    fn matches_libm_to_two_ulp() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..=n {
            let x = -708.0 + 1417.0 * i as f64 / n as f64;
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        for i in 0..=n {
            let x = -2.0 + 2.0 * i as f64 / n as f64;
            worst = worst.max(ulps(exp(x), x.exp()));
        }
        assert!(worst <= 2.0, "{worst} ulp");
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-800.0), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
    }
}
