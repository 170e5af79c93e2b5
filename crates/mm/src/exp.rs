//! A branch-free `exp` that the compiler vectorises, for the `n x n`
//! exponentials of the covariance kernel (the hot spot of moment matching:
//! `D (D + 1) / 2` blocks of up to `n^2` exponentials per step).
//!
//! `exp(x) = 2^k exp(r)` with `k = round(x / ln 2)` and
//! `r = x - k ln 2` (Cody-Waite: `ln 2` split in a high part with trailing
//! zeros and a low part, so `k ln2_hi` is exact), `|r| <= ln 2 / 2`;
//! `exp(r)` is its Taylor polynomial of degree 13 (truncation error
//! `|r|^14 / 14! < 5e-18`), evaluated by Estrin's scheme (short dependency
//! chains); `2^k` is built from the exponent bits. The rounding of `k` uses
//! the `1.5 * 2^52` shift trick, so there is no float-to-integer conversion
//! and every lane runs the same instructions.
//!
//! Accuracy: a few ulp (the tests bound the relative error by `1e-15` over
//! `[-700, 700]`). Inputs below `-708` give 0 (the true value is below
//! `3.3e-308`), above `709` give `+inf`, NaN gives NaN.
//!
//! The loops that call it run through [`crate::simd::dispatch`], so on a
//! machine with AVX2 and FMA they are compiled for it (and the polynomial's
//! multiply-adds fuse) while the crate itself stays baseline x86-64 and free
//! of `unsafe`.

use crate::simd::{Kernel, dispatch, madd};

const LOG2E: f64 = std::f64::consts::LOG2_E;
/// High part of `ln 2` (its last 32 bits are zero, so `k * LN2_HI` is exact
/// for `|k| < 2^20`).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// `ln 2 - LN2_HI`.
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1.5 * 2^52`: adding it rounds to the nearest integer, which then sits in
/// the low mantissa bits.
const SHIFT: f64 = 6_755_399_441_055_744.0;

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

/// `exp(x)` without branches (module docs); `FMA` fuses the multiply-adds
/// ([`crate::simd::madd`]).
#[inline(always)]
pub(crate) fn exp<const FMA: bool>(x: f64) -> f64 {
    // `clamp` compares and selects (unlike `max`/`min`), so a NaN passes through.
    let xc = x.clamp(-708.0, 709.0);
    let t = madd::<FMA>(xc, LOG2E, SHIFT);
    let k = t - SHIFT;
    let r = madd::<FMA>(-k, LN2_LO, madd::<FMA>(-k, LN2_HI, xc));
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = 1.0 + r;
    let p23 = madd::<FMA>(C3, r, C2);
    let p45 = madd::<FMA>(C5, r, C4);
    let p67 = madd::<FMA>(C7, r, C6);
    let p89 = madd::<FMA>(C9, r, C8);
    let p1011 = madd::<FMA>(C11, r, C10);
    let p1213 = madd::<FMA>(C13, r, C12);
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
    if x < -708.0 {
        0.0
    } else if x > 709.0 {
        f64::INFINITY
    } else {
        y
    }
}

struct ExpSlice<'a>(&'a mut [f64]);

impl Kernel for ExpSlice<'_> {
    type Output = ();

    #[inline(always)]
    fn run<const FMA: bool>(self) {
        for x in self.0.iter_mut() {
            *x = exp::<FMA>(*x);
        }
    }
}

/// Replaces every entry of `v` by its exponential (vectorised, module docs).
pub fn exp_in_place(v: &mut [f64]) {
    dispatch(ExpSlice(v));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_std_exp_to_a_few_ulp() {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut worst = 0.0f64;
        let mut xs = Vec::new();
        for _ in 0..200_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            xs.push(-700.0 + 1400.0 * ((s >> 11) as f64 / (1u64 << 53) as f64));
        }
        // Small arguments and exact points too.
        xs.extend([
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-300,
            -1e-20,
            0.5 * std::f64::consts::LN_2,
            708.0,
            -708.0,
        ]);
        let mut ys = xs.clone();
        exp_in_place(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            let e = x.exp();
            worst = worst.max(((y - e) / e).abs());
        }
        assert!(worst < 1e-15, "worst relative error {worst:e}");
    }

    #[test]
    fn extremes() {
        let mut v = [-709.0, -1e10, 710.0, f64::NAN, f64::NEG_INFINITY, f64::INFINITY];
        exp_in_place(&mut v);
        assert_eq!(v[0], 0.0);
        assert_eq!(v[1], 0.0);
        assert_eq!(v[2], f64::INFINITY);
        assert!(v[3].is_nan());
        assert_eq!(v[4], 0.0);
        assert_eq!(v[5], f64::INFINITY);
    }
}
