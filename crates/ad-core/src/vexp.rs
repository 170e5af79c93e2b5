//! The workspace's one vectorisable `exp`: branch-free arithmetic that the
//! compiler turns into SIMD code over a slice, for the `n^2` exponentials of
//! kernel matrices (`gp`'s kernels, `mm`'s moment-matching blocks).
//! `f64::exp` is a call into libm, one value at a time.
//!
//! Method: `exp(x) = 2^k exp(r)` with `k = round(x / ln 2)` and
//! `r = x - k ln 2` (Cody-Waite: `ln 2` split into a high part with trailing
//! zeros and a low part, so `k ln2_hi` is exact), `|r| <= ln 2 / 2`;
//! `exp(r)` is its Taylor polynomial of degree 13 (truncation error
//! `|r|^14 / 14! < 5e-18`), evaluated by Estrin's scheme (short dependency
//! chains); `2^k` is built from the exponent bits. `k` is rounded with the
//! `1.5 * 2^52` shift trick, so there is no float-to-integer conversion and
//! every lane runs the same instructions.
//!
//! # Accuracy and range
//!
//! | input | result |
//! | --- | --- |
//! | `-708 <= x <= 709` | within 1e-15 relative of `f64::exp` (a few ulp; tested) |
//! | `x = 0` | exactly 1 |
//! | `x < -708`, `-inf` | 0: underflow is flushed (the true value is below `3.3e-308`, subnormal) |
//! | `x > 709`, `+inf` | `+inf`: overflow (`f64::exp` overflows from `709.78`; the inputs in between also give `+inf`) |
//! | NaN | NaN |
//!
//! # Fused multiply-adds
//!
//! [`exp_with`] takes `FMA` as a const parameter: `true` fuses the
//! polynomial's multiply-adds ([`madd`]), `false` rounds each product
//! separately. Both compute the same quantity and differ in the last bit.
//! [`exp`] picks by how the crate is compiled (the workspace builds for
//! x86-64-v3, which has FMA); code that dispatches on the CPU at run time
//! (`mm`'s loops, through `pulp`) instantiates both.

const LOG2E: f64 = std::f64::consts::LOG2_E;
/// High part of `ln 2` (its last 32 bits are zero, so `k * LN2_HI` is exact
/// for `|k| < 2^20`).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// `ln 2 - LN2_HI`.
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 * 2^52`: adding it rounds to the nearest integer, which then sits in
/// the low mantissa bits.
const SHIFT: f64 = 6_755_399_441_055_744.0;
/// Below this the result is 0.
const UNDERFLOW: f64 = -708.0;
/// Above this the result is `+inf`.
const OVERFLOW: f64 = 709.0;

// 1 / k! for k = 2..13.
const C2: f64 = 0.5;
const C3: f64 = 1.0 / 6.0;
const C4: f64 = 1.0 / 24.0;
const C5: f64 = 1.0 / 120.0;
const C6: f64 = 1.0 / 720.0;
const C7: f64 = 1.0 / 5040.0;
const C8: f64 = 1.0 / 40320.0;
const C9: f64 = 1.0 / 362_880.0;
const C10: f64 = 1.0 / 3_628_800.0;
const C11: f64 = 1.0 / 39_916_800.0;
const C12: f64 = 1.0 / 479_001_600.0;
const C13: f64 = 1.0 / 6_227_020_800.0;

/// Whether this build of the crate targets fused multiply-adds: the `FMA`
/// that [`exp`] uses.
pub const FMA: bool = cfg!(target_feature = "fma");

/// `a * b + c`, one rounding when `FMA` (a fused instruction where the
/// caller is compiled for it), two otherwise (where `mul_add` would be a
/// slow library call).
#[inline(always)]
pub fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// `exp(x)` without branches, with the multiply-adds fused when `FMA`
/// (module docs for accuracy and range).
#[inline(always)]
pub fn exp_with<const FMA: bool>(x: f64) -> f64 {
    // `clamp` compares and selects (unlike `max`/`min`), so a NaN passes through.
    let xc = x.clamp(UNDERFLOW, OVERFLOW);
    let t = madd::<FMA>(xc, LOG2E, SHIFT);
    let k = t - SHIFT;
    let r = madd::<FMA>(-k, LN2_LO, madd::<FMA>(-k, LN2_HI, xc));
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    // Estrin: pairs c_2k + c_2k+1 r, then pairs of pairs in r^2, r^4, r^8.
    let p01 = 1.0 + r;
    let [p23, p45, p67, p89, p1011, p1213] =
        [(C3, C2), (C5, C4), (C7, C6), (C9, C8), (C11, C10), (C13, C12)].map(|(odd, even)| madd::<FMA>(odd, r, even));
    let q0 = madd::<FMA>(p23, r2, p01);
    let q1 = madd::<FMA>(p67, r2, p45);
    let q2 = madd::<FMA>(p1011, r2, p89);
    let s0 = madd::<FMA>(q1, r4, q0);
    let s1 = madd::<FMA>(p1213, r4, q2);
    let p = madd::<FMA>(s1, r8, s0);
    // t = SHIFT + k exactly, so the low 12 bits of its pattern plus the bias
    // are the biased exponent of 2^k.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    let y = p * scale;
    if x < UNDERFLOW {
        0.0
    } else if x > OVERFLOW {
        f64::INFINITY
    } else {
        y
    }
}

/// `exp(x)` with [`FMA`] as this build targets (module docs for accuracy
/// and range).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    exp_with::<FMA>(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pseudo-random arguments in `[-700, 700]`, small arguments and exact
    /// points.
    fn arguments() -> Vec<f64> {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut xs = Vec::new();
        for _ in 0..200_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            xs.push(-700.0 + 1400.0 * ((s >> 11) as f64 / (1u64 << 53) as f64));
        }
        xs.extend((0..=20_000).map(|i| -2.0 + 2.0 * i as f64 / 20_000.0));
        xs.extend([
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-300,
            -1e-20,
            0.5 * std::f64::consts::LN_2,
            709.0,
            -708.0,
        ]);
        xs
    }

    fn worst_relative_error(f: fn(f64) -> f64) -> f64 {
        arguments().into_iter().fold(0.0f64, |w, x| {
            let e = x.exp();
            w.max(((f(x) - e) / e).abs())
        })
    }

    #[test]
    fn matches_std_exp_to_a_few_ulp() {
        for (name, f) in [
            ("fused", exp_with::<true> as fn(f64) -> f64),
            ("unfused", exp_with::<false>),
        ] {
            let worst = worst_relative_error(f);
            assert!(worst < 1e-15, "{name}: worst relative error {worst:e}");
        }
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp_with::<false>(0.0), 1.0);
    }

    #[test]
    fn range_ends_and_nan() {
        for f in [exp_with::<true> as fn(f64) -> f64, exp_with::<false>] {
            assert_eq!(f(-708.5), 0.0);
            assert_eq!(f(-1e10), 0.0);
            assert_eq!(f(f64::NEG_INFINITY), 0.0);
            assert_eq!(f(709.5), f64::INFINITY);
            assert_eq!(f(f64::INFINITY), f64::INFINITY);
            assert!(f(f64::NAN).is_nan());
            assert!(f(-708.0) > 0.0 && f(709.0).is_finite());
        }
    }
}
