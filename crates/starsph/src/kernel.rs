//! Smoothing kernels.
//!
//! Convention (Rasio & Shapiro 1992; Faber 2003, eq. 2): a kernel of smoothing length `h` has
//! compact support of radius `support() · h` (2h for every kernel here), and is written through its
//! dimensionless shape `w(q)`, `q = r/h`:
//!
//! W(r, h) = w(q) / h³,   dW/dr = w'(q) / h⁴.
//!
//! Kernels available:
//! - [`M4`]: the cubic spline of Monaghan & Lattanzio (1985), eq. (2) of the StarCrash notes,
//!   evaluated analytically (branch-free so that loops over neighbours vectorise);
//! - [`Tabulated`]: any kernel tabulated once at start-up, as StarCrash does;
//! - [`WendlandC4`]: the Wendland (1995) C⁴ kernel offered by StarSmasher (Dehnen & Aly 2012, Table 1).

use std::f64::consts::PI;

/// A spherically symmetric smoothing kernel with support `support() · h`.
///
/// `w_q` and `dw_q` must return exactly 0 for `q ≥ support()`, so that loops can evaluate them for
/// every candidate pair without a branch.
pub trait Kernel: Send + Sync {
    /// Short name (`m4`, `m4-table`, `wendland-c4`).
    fn name(&self) -> &'static str;
    /// Support radius in units of h.
    fn support(&self) -> f64;
    /// Dimensionless shape: W(r, h) = w_q(r/h) / h³.
    fn w_q(&self, q: f64) -> f64;
    /// Dimensionless derivative: dW/dr = dw_q(r/h) / h⁴.
    fn dw_q(&self, q: f64) -> f64;

    /// Support radius for smoothing length `h`.
    #[inline]
    fn support_radius(&self, h: f64) -> f64 {
        self.support() * h
    }
    /// W(r, h).
    #[inline]
    fn w(&self, r: f64, h: f64) -> f64 {
        let hinv = 1.0 / h;
        self.w_q(r * hinv) * hinv * hinv * hinv
    }
    /// dW/dr at (r, h).
    #[inline]
    fn dw_dr(&self, r: f64, h: f64) -> f64 {
        let hinv = 1.0 / h;
        let hinv2 = hinv * hinv;
        self.dw_q(r * hinv) * hinv2 * hinv2
    }
}

/// The M4 cubic spline (Monaghan & Lattanzio 1985; Rasio & Shapiro 1992; Faber 2003 eq. 2):
///
/// W = 1/(π h³) · { 1 − 1.5 q² + 0.75 q³ (q < 1);  0.25 (2 − q)³ (1 ≤ q < 2);  0 (q ≥ 2) }.
///
/// Evaluated as 1/π · [¼ (2 − q)₊³ − (1 − q)₊³], which is the same polynomial on each interval
/// ((1 − q)³ is subtracted only where q < 1) and has no branch.
#[derive(Clone, Copy, Debug, Default)]
pub struct M4;

const INV_PI: f64 = 1.0 / PI;

impl Kernel for M4 {
    fn name(&self) -> &'static str {
        "m4"
    }
    #[inline(always)]
    fn support(&self) -> f64 {
        2.0
    }
    #[inline(always)]
    fn w_q(&self, q: f64) -> f64 {
        let a = (2.0 - q).max(0.0);
        let b = (1.0 - q).max(0.0);
        INV_PI * (0.25 * a * a * a - b * b * b)
    }
    #[inline(always)]
    fn dw_q(&self, q: f64) -> f64 {
        // d/dq [¼ a³ − b³] with a = (2 − q)₊, b = (1 − q)₊: −¾ a² + 3 b².
        let a = (2.0 - q).max(0.0);
        let b = (1.0 - q).max(0.0);
        INV_PI * (-0.75 * a * a + 3.0 * b * b)
    }
}
