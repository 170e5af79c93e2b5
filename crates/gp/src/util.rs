//! Small helpers shared by the modules: contiguous column access, finiteness
//! checks, seeds.

use faer::{Mat, MatRef};

use crate::error::{GpError, Result};

/// Column `j` of a column-major view as a slice.
///
/// Every matrix reaching a kernel loop has been made column-major by
/// [`col_major`] (owned faer matrices always are), so the conversion cannot
/// fail there.
#[inline]
pub(crate) fn col(m: MatRef<'_, f64>, j: usize) -> &[f64] {
    m.col(j)
        .try_as_col_major()
        .expect("matrices are made column-major before reaching the kernels")
        .as_slice()
}

/// A column-major owned copy of `m` when it is not column-major already.
pub(crate) fn owned_if_strided(m: MatRef<'_, f64>) -> Option<Mat<f64>> {
    if m.nrows() > 1 && m.row_stride() != 1 {
        Some(m.to_owned())
    } else {
        None
    }
}

/// The first non-finite entry of `m`, as an error about `what`.
pub(crate) fn check_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let v = m[(i, j)];
            if !v.is_finite() {
                return Err(GpError::NonFiniteData {
                    what,
                    row: i,
                    col: j,
                    value: v,
                });
            }
        }
    }
    Ok(())
}

/// SplitMix64: one step of the seed mixer.
#[inline]
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from a base seed and a path of indices (output dimension,
/// restart...), so that every stream is fixed by its indices alone and not by
/// the order in which threads run. Public so that crates built on this one
/// (`dkl`) derive their streams the same way.
pub fn derive_seed(base: u64, path: &[u64]) -> u64 {
    path.iter()
        .fold(splitmix64(base), |s, &i| splitmix64(s ^ splitmix64(i)))
}
