//! The exponential over a slice, compiled for the CPU it runs on: the
//! workspace's one vectorisable `exp` ([`ad_core::vexp`], where its accuracy
//! and range are documented) inside a [`crate::simd::dispatch`] kernel, so
//! that on a machine with AVX2 and FMA the loop is vectorised and the
//! polynomial's multiply-adds fuse while the crate stays free of `unsafe`.

use ad_core::vexp::exp_with;

use crate::simd::{Kernel, dispatch};

struct ExpSlice<'a>(&'a mut [f64]);

impl Kernel for ExpSlice<'_> {
    type Output = ();

    #[inline(always)]
    fn run<const FMA: bool>(self) {
        for x in self.0.iter_mut() {
            *x = exp_with::<FMA>(*x);
        }
    }
}

/// Replaces every entry of `v` by its exponential ([`ad_core::vexp`] for
/// the accuracy: within 1e-15 relative on `[-708, 709]`, 0 below, `+inf`
/// above, NaN for NaN).
pub fn exp_in_place(v: &mut [f64]) {
    dispatch(ExpSlice(v));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dispatched_loop_is_the_shared_exponential() {
        let xs: Vec<f64> = (0..=1000)
            .map(|i| -20.0 + 0.04 * i as f64)
            .chain([-800.0, 800.0])
            .collect();
        let mut ys = xs.clone();
        exp_in_place(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            let (fused, plain) = (exp_with::<true>(*x), exp_with::<false>(*x));
            assert!(*y == fused || *y == plain, "{x}: {y} vs {fused} / {plain}");
        }
    }
}
