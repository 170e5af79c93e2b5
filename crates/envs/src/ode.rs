//! Fixed-step integration of ordinary differential equations.

/// Integrate `dy/dt = f(y)` (autonomous; a zero-order-hold input is part
/// of `f`) over `duration` with `substeps` classical Runge-Kutta 4 steps of
/// `h = duration / substeps`. Global error `O(h^4)`.
pub fn rk4<const N: usize>(f: impl Fn(&[f64; N]) -> [f64; N], y: [f64; N], duration: f64, substeps: usize) -> [f64; N] {
    let substeps = substeps.max(1);
    let h = duration / substeps as f64;
    let mut y = y;
    for _ in 0..substeps {
        y = rk4_step(&f, &y, h);
    }
    y
}

/// One classical Runge-Kutta 4 step of size `h`.
pub fn rk4_step<const N: usize>(f: impl Fn(&[f64; N]) -> [f64; N], y: &[f64; N], h: f64) -> [f64; N] {
    let axpy = |a: f64, x: &[f64; N]| -> [f64; N] { std::array::from_fn(|i| y[i] + a * x[i]) };
    let k1 = f(y);
    let k2 = f(&axpy(h / 2.0, &k1));
    let k3 = f(&axpy(h / 2.0, &k2));
    let k4 = f(&axpy(h, &k3));
    std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponential_decay() {
        let y = rk4(|y: &[f64; 1]| [-y[0]], [1.0], 1.0, 100);
        assert!((y[0] - (-1.0f64).exp()).abs() < 1e-10);
    }

    #[test]
    fn fourth_order_convergence() {
        let exact = 1.0f64.sin();
        // y = (sin t, cos t): y' = (y1, -y0).
        let f = |y: &[f64; 2]| [y[1], -y[0]];
        let e1 = (rk4(f, [0.0, 1.0], 1.0, 10)[0] - exact).abs();
        let e2 = (rk4(f, [0.0, 1.0], 1.0, 20)[0] - exact).abs();
        let ratio = e1 / e2;
        assert!((12.0..20.0).contains(&ratio), "ratio {ratio}");
    }
}
