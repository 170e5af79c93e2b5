//! Runtime SIMD dispatch for the hot loops, without `unsafe` here.
//!
//! A [`Kernel`] is a plain loop nest written with [`madd`]; [`dispatch`]
//! runs it through `pulp`'s runtime dispatch (re-exported by faer as
//! `faer::traits::pulp`): on a CPU with AVX2 and FMA (x86-64-v3) or NEON the
//! kernel is inlined into a function compiled for those features, the
//! compiler vectorises its loops, and `madd(a, b, c)` is a fused multiply-add
//! (`FMA = true`); elsewhere it runs as baseline code with a separate
//! multiply and add (`FMA = false`, where `mul_add` would be a slow library
//! call). Both branches compute the same quantities; they round differently
//! in the last bit.

use faer::traits::pulp::{self, Simd, WithSimd};

/// A loop nest to run under [`dispatch`].
pub(crate) trait Kernel {
    /// What it returns.
    type Output;

    /// Runs the kernel; `FMA` says whether [`madd`] fuses.
    fn run<const FMA: bool>(self) -> Self::Output;
}

struct Dispatch<K>(K);

impl<K: Kernel> WithSimd for Dispatch<K> {
    type Output = K::Output;

    #[inline(always)]
    fn with_simd<S: Simd>(self, _simd: S) -> K::Output {
        if S::IS_SCALAR {
            self.0.run::<false>()
        } else {
            self.0.run::<true>()
        }
    }
}

/// Runs `kernel` compiled for the best instruction set this CPU has.
pub(crate) fn dispatch<K: Kernel>(kernel: K) -> K::Output {
    pulp::Arch::new().dispatch(Dispatch(kernel))
}

/// `a * b + c`, fused when `FMA` (the shared one of `ad-core`).
pub(crate) use ad_core::vexp::madd;

/// Partial sums of [`dot`]: four vectors of four lanes, so consecutive
/// multiply-adds do not wait on each other.
pub(crate) const LANES: usize = 16;

/// `sum_i a_i b_i` with [`LANES`] partial sums (vectorises, short dependency
/// chains).
#[inline(always)]
pub(crate) fn dot<const FMA: bool>(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; LANES];
    let (ca, ra) = a.as_chunks::<LANES>();
    let (cb, rb) = b.as_chunks::<LANES>();
    for (x, y) in ca.iter().zip(cb) {
        for l in 0..LANES {
            acc[l] = madd::<FMA>(x[l], y[l], acc[l]);
        }
    }
    let mut s = reduce(&acc);
    for (x, y) in ra.iter().zip(rb) {
        s = madd::<FMA>(*x, *y, s);
    }
    s
}

/// The sum of the partial sums, pairwise.
#[inline(always)]
pub(crate) fn reduce(acc: &[f64; LANES]) -> f64 {
    let mut h = [0.0f64; LANES / 2];
    for l in 0..LANES / 2 {
        h[l] = acc[l] + acc[l + LANES / 2];
    }
    ((h[0] + h[4]) + (h[1] + h[5])) + ((h[2] + h[6]) + (h[3] + h[7]))
}
