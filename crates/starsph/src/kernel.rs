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
//!
//! [`KernelChoice`] names them for configuration files and the command line (`m4`, `m4-table`,
//! `wendland-c4`); solvers stay generic over [`Kernel`] in their inner loops.
//!
//! Symbols: `q = r/h`; `w(q)`, `w'(q)` the dimensionless shape and its derivative; `Δq` the spacing of
//! a table; `(x)₊ = max(0, x)`.
//!
//! References: Monaghan & Lattanzio (1985, A&A 149, 135); Rasio & Shapiro (1992, ApJ 401, 226);
//! Faber (2003, StarCrash notes); Wendland (1995, Adv. Comput. Math. 4, 389);
//! Dehnen & Aly (2012, MNRAS 425, 1068).

use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};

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

/// Number of table entries used by [`Tabulated::default_for`]: 4097 nodes, i.e. 4096 intervals of
/// `Δq = 2/4096 ≈ 4.9·10⁻⁴` over the support `[0, 2]` (q = 1, where M4 changes polynomial, falls on a
/// node). The two tables take 32 KiB each.
///
/// For [`M4`] the linear-interpolation bound `Δq²/8 · max|f''|` gives, relative to the scale of each
/// function, `max|Δw| / w(0) ≤ 3/8 · Δq² ≈ 8.9·10⁻⁸` (max|w''| = 3/π, w(0) = 1/π) and
/// `max|Δw'| / max|w'| ≤ 9/16 · Δq² ≈ 1.3·10⁻⁷` (max|w'''| = 4.5/π, max|w'| = 1/π); see [`Tabulated`]
/// for the measured errors.
pub const DEFAULT_TABLE_ENTRIES: usize = 4097;

/// A kernel tabulated once at construction and interpolated linearly, as StarCrash does ("we calculate
/// this function at the beginning of a run and store it in tabulated form", Faber 2003).
///
/// `w_q` and `dw_q` of the inner kernel are sampled at `n` nodes `q_i = i Δq`, `Δq = support/(n − 1)`,
/// and interpolated linearly: `i = ⌊q/Δq⌋` clamped to the last interval, `f = q/Δq − i`, value
/// `y_i + f (y_{i+1} − y_i)`. Both return exactly 0 for `q ≥ support`. The only branches are the clamp,
/// an always-satisfied bounds check and the final select. The domain is `q ≥ 0`, as `r/h` always is.
///
/// Error bound. Linear interpolation of a function f with f' absolutely continuous obeys
/// `|f(q) − p(q)| ≤ Δq²/8 · max|f''|` on each interval (Peano kernel form of the usual
/// `f''(ξ)/2 · (q − q_i)(q − q_{i+1})`, so it also holds where f'' is only piecewise continuous, as the
/// M4 w''' is at q = 1). Applied to w (f'' = w'') and to w' (f'' = w'''), for [`M4`] with the default
/// [`DEFAULT_TABLE_ENTRIES`] = 4097 (Δq = 1/2048):
///
/// | quantity | bound | measured |
/// |---|---|---|
/// | max\|Δw\| / w(0) | 3/8 · Δq² = 8.94·10⁻⁸ | 8.94·10⁻⁸ |
/// | max\|Δw'\| / max\|w'\| | 9/16 · Δq² = 1.34·10⁻⁷ | 1.34·10⁻⁷ |
///
/// and for [`WendlandC4`] (max|w''| = 14/3 · 495/(256π) at q = 0, max|w'''| from the closed form):
/// max|Δw|/w(0) ≤ 1.39·10⁻⁷ and max|Δw'|/max|w'| ≤ 3.00·10⁻⁷, both attained to three digits.
///
/// The bound is essentially attained for both kernels because f'' barely changes over one interval
/// where |f''| peaks. The unit tests check the measured errors against this bound.
///
/// [`Tabulated::w_q_hermite`] offers cubic Hermite interpolation of w from the same two tables (no
/// extra memory): error `≤ Δq⁴/384 · max|w⁗|`, and exact to rounding for M4, which is piecewise cubic
/// with q = 1 on a node whenever `n − 1` is even.
#[derive(Clone, Debug)]
pub struct Tabulated<K: Kernel> {
    inner: K,
    name: &'static str,
    support: f64,
    spacing: f64,
    spacing_inv: f64,
    /// Index of the last interval (`n − 2`).
    last: usize,
    /// Per interval i: `[w(q_i), w(q_{i+1}) − w(q_i)]`.
    w_table: Box<[[f64; 2]]>,
    /// Per interval i: `[w'(q_i), w'(q_{i+1}) − w'(q_i)]`.
    dw_table: Box<[[f64; 2]]>,
}

impl<K: Kernel> Tabulated<K> {
    /// Tabulates `kernel` on `n_entries` uniformly spaced nodes over `[0, support]`.
    ///
    /// Fails with [`Error::InvalidParameter`] if `n_entries < 2`. The kernel's support must be a
    /// positive finite number, as every kernel here has.
    pub fn new(kernel: K, n_entries: usize) -> Result<Self> {
        if n_entries < 2 {
            return Err(Error::InvalidParameter {
                name: "kernel table entries".to_string(),
                message: format!("{n_entries} given; a table needs at least 2"),
            });
        }
        Ok(Self::build(kernel, n_entries))
    }

    /// Tabulates `kernel` with [`DEFAULT_TABLE_ENTRIES`] nodes.
    pub fn default_for(kernel: K) -> Self {
        Self::build(kernel, DEFAULT_TABLE_ENTRIES)
    }

    /// Builds the table; `n_entries ≥ 2`.
    fn build(kernel: K, n_entries: usize) -> Self {
        let intervals = n_entries.max(2) - 1;
        let support = kernel.support();
        // Node i is support · i/(n − 1), so the last one is exactly `support`.
        let node = |i: usize| support * (i as f64 / intervals as f64);
        let pairs = |f: &dyn Fn(f64) -> f64| -> Box<[[f64; 2]]> {
            (0..intervals)
                .map(|i| {
                    let y0 = f(node(i));
                    [y0, f(node(i + 1)) - y0]
                })
                .collect()
        };
        let w_table = pairs(&|q| kernel.w_q(q));
        let dw_table = pairs(&|q| kernel.dw_q(q));
        let name = match kernel.name() {
            "m4" => "m4-table",
            "wendland-c4" => "wendland-c4-table",
            _ => "table",
        };
        Tabulated {
            inner: kernel,
            name,
            support,
            spacing: support / intervals as f64,
            spacing_inv: intervals as f64 / support,
            last: intervals - 1,
            w_table,
            dw_table,
        }
    }

    /// The wrapped analytic kernel.
    pub fn inner(&self) -> &K {
        &self.inner
    }

    /// Number of nodes `n` (one more than the number of intervals).
    pub fn len(&self) -> usize {
        self.w_table.len() + 1
    }

    /// Always false: a table has at least two nodes.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Node spacing `Δq = support/(n − 1)`.
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// Interval index and fraction in it for `q`.
    #[inline(always)]
    fn locate(&self, q: f64) -> (usize, f64) {
        let t = q * self.spacing_inv;
        // `as usize` saturates (negative and NaN give 0); the clamp keeps q → support in the last interval.
        let i = (t as usize).min(self.last);
        (i, t - i as f64)
    }

    /// Linear interpolation in `table` (0 outside it, which `locate` never produces).
    #[inline(always)]
    fn lerp(&self, table: &[[f64; 2]], q: f64) -> f64 {
        let (i, f) = self.locate(q);
        let value = match table.get(i) {
            Some(&[y0, dy]) => y0 + f * dy,
            None => 0.0,
        };
        if q < self.support {
            value
        } else {
            0.0
        }
    }

    /// Cubic Hermite interpolation of w from the tabulated w and w'. Error `≤ Δq⁴/384 · max|w⁗|` for a
    /// C⁴ kernel; exact to rounding for M4 when q = 1 is a node. Returns exactly 0 for `q ≥ support`.
    #[inline(always)]
    pub fn w_q_hermite(&self, q: f64) -> f64 {
        let (i, f) = self.locate(q);
        let value = match (self.w_table.get(i), self.dw_table.get(i)) {
            (Some(&[y0, dy]), Some(&[d0, dd])) => {
                // Slopes in units of the interval: m = w' Δq.
                let m0 = d0 * self.spacing;
                let m1 = (d0 + dd) * self.spacing;
                // y0 + f (m0 + f (3Δy − 2m0 − m1 + f (m0 + m1 − 2Δy))), the Hermite cubic in Horner form.
                y0 + f * (m0 + f * (3.0 * dy - 2.0 * m0 - m1 + f * (m0 + m1 - 2.0 * dy)))
            }
            _ => 0.0,
        };
        if q < self.support {
            value
        } else {
            0.0
        }
    }
}

impl<K: Kernel + Default> Default for Tabulated<K> {
    /// `K::default()` tabulated with [`DEFAULT_TABLE_ENTRIES`] nodes.
    fn default() -> Self {
        Self::default_for(K::default())
    }
}

impl<K: Kernel> Kernel for Tabulated<K> {
    /// The inner kernel's name with `-table` appended (`m4-table`, `wendland-c4-table`); `table` for a
    /// kernel not defined in this module.
    fn name(&self) -> &'static str {
        self.name
    }
    #[inline(always)]
    fn support(&self) -> f64 {
        self.support
    }
    #[inline(always)]
    fn w_q(&self, q: f64) -> f64 {
        self.lerp(&self.w_table, q)
    }
    #[inline(always)]
    fn dw_q(&self, q: f64) -> f64 {
        self.lerp(&self.dw_table, q)
    }
}

/// The Wendland (1995) C⁴ kernel, as StarSmasher offers it, with support 2h (Dehnen & Aly 2012,
/// Table 1, with their H = 2h):
///
/// W = 495/(256 π h³) · (1 − q/2)₊⁶ · (1 + 3q + 35q²/12),
///
/// dW/dr = −(7/3) · 495/(256 π h⁴) · (1 − q/2)₊⁵ · q (2 + 5q).
///
/// Its Fourier transform is positive, so it does not suffer the pairing instability at large
/// neighbour numbers (Dehnen & Aly 2012). Branch-free through `(1 − q/2)₊`; the polynomial factors
/// are evaluated at `min(q, 2)` so that the result is exactly 0, not NaN, for every `q ≥ 2` up to ∞.
#[derive(Clone, Copy, Debug, Default)]
pub struct WendlandC4;

/// 495/(256 π): normalisation of [`WendlandC4`] for support 2h.
const WENDLAND_C4_NORM: f64 = 495.0 / (256.0 * PI);

impl Kernel for WendlandC4 {
    fn name(&self) -> &'static str {
        "wendland-c4"
    }
    #[inline(always)]
    fn support(&self) -> f64 {
        2.0
    }
    #[inline(always)]
    fn w_q(&self, q: f64) -> f64 {
        let a = (1.0 - 0.5 * q).max(0.0);
        let a2 = a * a;
        let a6 = a2 * a2 * a2;
        // The polynomial is evaluated at min(q, 2) so that a⁶ = 0 is never multiplied by ∞.
        let q = q.min(2.0);
        WENDLAND_C4_NORM * a6 * (1.0 + q * (3.0 + q * (35.0 / 12.0)))
    }
    #[inline(always)]
    fn dw_q(&self, q: f64) -> f64 {
        // d/dq [a⁶ P] with a = (1 − q/2)₊, P = 1 + 3q + 35q²/12: a⁵ (−3P + a P') = −(7/3) a⁵ q (2 + 5q).
        let a = (1.0 - 0.5 * q).max(0.0);
        let a2 = a * a;
        let a5 = a2 * a2 * a;
        let q = q.min(2.0);
        -(7.0 / 3.0) * WENDLAND_C4_NORM * a5 * q * (2.0 + 5.0 * q)
    }
}

/// The kernels selectable by name in configuration files and on the command line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum KernelChoice {
    /// [`M4`], evaluated analytically (`m4`, the default).
    #[default]
    M4,
    /// [`Tabulated`]`<`[`M4`]`>` with [`DEFAULT_TABLE_ENTRIES`] nodes (`m4-table`).
    M4Table,
    /// [`WendlandC4`] (`wendland-c4`).
    WendlandC4,
}

impl KernelChoice {
    /// Every choice, in the order they are listed to users.
    pub const ALL: [KernelChoice; 3] = [
        KernelChoice::M4,
        KernelChoice::M4Table,
        KernelChoice::WendlandC4,
    ];

    /// The name a user writes (`m4`, `m4-table`, `wendland-c4`), equal to the kernel's [`Kernel::name`].
    pub const fn name(self) -> &'static str {
        match self {
            KernelChoice::M4 => "m4",
            KernelChoice::M4Table => "m4-table",
            KernelChoice::WendlandC4 => "wendland-c4",
        }
    }
}

impl fmt::Display for KernelChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for KernelChoice {
    type Err = Error;

    /// Parses a name as [`KernelChoice::name`] writes it; the error lists the choices.
    fn from_str(s: &str) -> Result<Self> {
        KernelChoice::ALL
            .into_iter()
            .find(|choice| choice.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = KernelChoice::ALL.iter().map(|c| c.name()).collect();
                Error::InvalidParameter {
                    name: "kernel".to_string(),
                    message: format!("unknown kernel '{s}'; choices are: {}", names.join(", ")),
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gauss–Legendre nodes and weights on [−1, 1] (Newton iteration on P_n), exact to degree 2n − 1.
    fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| {
                let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
                let mut dp = 1.0;
                for _ in 0..100 {
                    let (mut p0, mut p1) = (1.0, x);
                    for k in 2..=n {
                        let k = k as f64;
                        let p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
                        p0 = p1;
                        p1 = p2;
                    }
                    dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                    let step = p1 / dp;
                    x -= step;
                    if step.abs() < 1e-16 {
                        break;
                    }
                }
                (x, 2.0 / ((1.0 - x * x) * dp * dp))
            })
            .collect()
    }

    /// ∫ f over [breaks[0], breaks[last]], 10-point Gauss–Legendre on each piece (exact for polynomials
    /// of degree ≤ 19 on each piece).
    fn integrate(f: impl Fn(f64) -> f64, breaks: &[f64]) -> f64 {
        let rule = gauss_legendre(10);
        breaks
            .windows(2)
            .map(|ab| {
                let (mid, half) = (0.5 * (ab[0] + ab[1]), 0.5 * (ab[1] - ab[0]));
                half * rule
                    .iter()
                    .map(|&(x, wt)| wt * f(mid + half * x))
                    .sum::<f64>()
            })
            .sum()
    }

    /// 4π ∫ r² g(r) dr over the support of radius 2h.
    fn volume_integral(g: impl Fn(f64) -> f64, breaks_q: &[f64], h: f64) -> f64 {
        let breaks: Vec<f64> = breaks_q.iter().map(|q| q * h).collect();
        4.0 * PI * integrate(|r| r * r * g(r), &breaks)
    }

    fn uniform(a: f64, b: f64, n: usize) -> impl Iterator<Item = f64> {
        (0..=n).map(move |i| a + (b - a) * i as f64 / n as f64)
    }

    fn max_abs(f: impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
        uniform(a, b, 200_000)
            .map(|q| f(q).abs())
            .fold(0.0, f64::max)
    }

    // Higher derivatives of the shapes, used for the error bounds (checked against FD below).
    fn m4_d2(q: f64) -> f64 {
        let (a, b) = ((2.0 - q).max(0.0), (1.0 - q).max(0.0));
        INV_PI * (1.5 * a - 6.0 * b)
    }
    fn m4_d3(q: f64) -> f64 {
        let (a, b) = (
            if q < 2.0 { 1.0 } else { 0.0 },
            if q < 1.0 { 1.0 } else { 0.0 },
        );
        INV_PI * (-1.5 * a + 6.0 * b)
    }
    fn wc4_d2(q: f64) -> f64 {
        let a = (1.0 - 0.5 * q).max(0.0);
        -(7.0 / 3.0) * WENDLAND_C4_NORM * a.powi(4) * (2.0 + 4.0 * q - 17.5 * q * q)
    }
    fn wc4_d3(q: f64) -> f64 {
        let a = (1.0 - 0.5 * q).max(0.0);
        (7.0 / 3.0) * WENDLAND_C4_NORM * a.powi(3) * q * (45.0 - 52.5 * q)
    }
    fn wc4_d4(q: f64) -> f64 {
        let a = (1.0 - 0.5 * q).max(0.0);
        (7.0 / 3.0) * WENDLAND_C4_NORM * a * a * (45.0 - 195.0 * q + 131.25 * q * q)
    }

    /// The kernels under test, with the points where their polynomial pieces join.
    fn analytic_kernels() -> Vec<(Box<dyn Kernel>, Vec<f64>)> {
        vec![
            (Box::new(M4), vec![0.0, 1.0, 2.0]),
            (Box::new(WendlandC4), vec![0.0, 2.0]),
        ]
    }

    /// Largest |table − analytic| over 16 points per interval, including the midpoints.
    fn table_error(
        f: impl Fn(f64) -> f64,
        g: impl Fn(f64) -> f64,
        support: f64,
        intervals: usize,
    ) -> f64 {
        uniform(0.0, support, 16 * intervals)
            .map(|q| (f(q) - g(q)).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn higher_derivative_formulas_match_finite_differences() {
        let s = 1e-5;
        let fd = |f: &dyn Fn(f64) -> f64, q: f64| (f(q + s) - f(q - s)) / (2.0 * s);
        for q in uniform(0.01, 1.99, 397).filter(|q| (q - 1.0).abs() > 1e-3) {
            assert!(
                (fd(&|x| M4.dw_q(x), q) - m4_d2(q)).abs() < 1e-8,
                "M4 w'' at {q}"
            );
            assert!((fd(&m4_d2, q) - m4_d3(q)).abs() < 1e-8, "M4 w''' at {q}");
            assert!(
                (fd(&|x| WendlandC4.dw_q(x), q) - wc4_d2(q)).abs() < 1e-8,
                "C4 w'' at {q}"
            );
            assert!((fd(&wc4_d2, q) - wc4_d3(q)).abs() < 1e-8, "C4 w''' at {q}");
            assert!((fd(&wc4_d3, q) - wc4_d4(q)).abs() < 1e-7, "C4 w'''' at {q}");
        }
    }

    #[test]
    fn m4_matches_piecewise_form() {
        for q in uniform(0.0, 3.0, 3000) {
            let expected = if q < 1.0 {
                1.0 - 1.5 * q * q + 0.75 * q * q * q
            } else if q < 2.0 {
                0.25 * (2.0 - q).powi(3)
            } else {
                0.0
            } / PI;
            assert!((M4.w_q(q) - expected).abs() < 1e-15, "q = {q}");
        }
    }

    #[test]
    fn wendland_c4_matches_dehnen_aly_form() {
        // Dehnen & Aly (2012), Table 1: W = 495/(32π H³) (1 − u)⁶ (1 + 6u + 35u²/3), u = r/H; H = 2h.
        let big_h: f64 = 2.0;
        for q in uniform(0.0, 2.5, 2500) {
            let u: f64 = q / big_h;
            let expected = if u < 1.0 {
                495.0 / (32.0 * PI * big_h.powi(3))
                    * (1.0 - u).powi(6)
                    * (1.0 + 6.0 * u + 35.0 / 3.0 * u * u)
            } else {
                0.0
            };
            assert!((WendlandC4.w_q(q) - expected).abs() < 1e-15, "q = {q}");
        }
    }

    #[test]
    fn normalisation() {
        for (kernel, breaks) in analytic_kernels() {
            for h in [1.0_f64, 0.3, 4.5] {
                let integral = volume_integral(|r| kernel.w(r, h), &breaks, h);
                assert!(
                    (integral - 1.0).abs() < 1e-12,
                    "{}: ∫W dV = {integral} at h = {h}",
                    kernel.name()
                );
            }
        }
    }

    #[test]
    fn m4_moments() {
        for h in [1.0_f64, 0.3, 4.5] {
            let second = volume_integral(|r| r * r * M4.w(r, h), &[0.0, 1.0, 2.0], h);
            assert!(
                (second / (h * h) - 0.9).abs() < 1e-12,
                "∫r²W dV = {second} at h = {h}"
            );
            let square = volume_integral(|r| M4.w(r, h).powi(2), &[0.0, 1.0, 2.0], h);
            // VALIDATION.md gives 0.12404 to 5 significant digits.
            assert!(
                (square * h.powi(3) - 0.12404).abs() <= 5e-6,
                "∫W² dV = {square} at h = {h}"
            );
            // Exactly 491/(1260 π) = 0.1240398…, by integrating the two polynomial pieces.
            assert!(
                (square * h.powi(3) - 491.0 / (1260.0 * PI)).abs() < 1e-12,
                "∫W² dV = {square}"
            );
        }
    }

    #[test]
    fn table_normalisation_within_interpolation_bound() {
        let table = Tabulated::default_for(M4);
        let intervals = table.len() - 1;
        let breaks: Vec<f64> = uniform(0.0, 2.0, intervals).collect();
        let integral = volume_integral(|r| table.w_q(r), &breaks, 1.0);
        // |∫ 4π q² (p − w) dq| ≤ 4π · (2³/3) · Δq²/8 · max|w''|.
        let bound = 4.0 * PI * 8.0 / 3.0 * table.spacing().powi(2) / 8.0 * max_abs(m4_d2, 0.0, 2.0);
        assert!(
            (integral - 1.0).abs() <= bound + 1e-12,
            "∫W dV = {integral}, bound {bound}"
        );
    }

    #[test]
    fn zero_at_and_beyond_support() {
        let kernels: Vec<Box<dyn Kernel>> = vec![
            Box::new(M4),
            Box::new(WendlandC4),
            Box::new(Tabulated::default_for(M4)),
            Box::new(Tabulated::default_for(WendlandC4)),
            Box::new(Tabulated::new(M4, 1000).unwrap()),
        ];
        for kernel in &kernels {
            let s = kernel.support();
            assert_eq!(s, 2.0);
            assert_eq!(kernel.support_radius(0.5), 1.0);
            for q in [s, s + 1e-15, s + 1e-9, 2.5, 3.0, 1e3, 1e300, f64::INFINITY] {
                assert_eq!(kernel.w_q(q), 0.0, "{} w at q = {q}", kernel.name());
                assert_eq!(kernel.dw_q(q), 0.0, "{} w' at q = {q}", kernel.name());
            }
            assert_eq!(kernel.w(3.0, 1.0), 0.0);
            assert_eq!(kernel.dw_dr(3.0, 1.0), 0.0);
            let just_inside = s * (1.0 - f64::EPSILON);
            assert!(
                kernel.w_q(just_inside) >= 0.0 && kernel.w_q(just_inside) < 1e-12,
                "{}",
                kernel.name()
            );
            assert!(kernel.dw_q(just_inside).abs() < 1e-9, "{}", kernel.name());
        }
    }

    #[test]
    fn continuity_at_joins() {
        let eps = 1e-12;
        for (kernel, _) in analytic_kernels() {
            let w_scale = kernel.w_q(0.0);
            let dw_scale = max_abs(|q| kernel.dw_q(q), 0.0, 2.0);
            for q0 in [1.0, 2.0] {
                let dw_jump = (kernel.w_q(q0 - eps) - kernel.w_q(q0 + eps)).abs();
                let ddw_jump = (kernel.dw_q(q0 - eps) - kernel.dw_q(q0 + eps)).abs();
                assert!(
                    dw_jump < 10.0 * eps * w_scale.max(dw_scale),
                    "{} w at {q0}",
                    kernel.name()
                );
                assert!(ddw_jump < 1e-10 * dw_scale, "{} w' at {q0}", kernel.name());
            }
        }
    }

    #[test]
    fn derivative_matches_central_differences() {
        let step = 1e-6;
        let mut qs: Vec<f64> = uniform(2e-6, 2.2, 2000).collect();
        for q0 in [1.0, 2.0] {
            for d in [1e-2, 1e-3, 1e-4, 1e-5, 3e-6, 1e-6, 5e-7, 0.0] {
                qs.extend([q0 - d, q0 + d]);
            }
        }
        for (kernel, _) in analytic_kernels() {
            for h in [1.0_f64, 0.37, 5.0] {
                // FD truncation ~ step²/6 · max|W'''| ≈ 1e-12 and rounding ~ ε W/step ≈ 1e-10, relative
                // to max|W'|; 1e-8 leaves a wide margin.
                let scale = max_abs(|q| kernel.dw_q(q), 0.0, 2.0) / h.powi(4);
                let s = step * h;
                for &q in &qs {
                    let r = q * h;
                    let fd = (kernel.w(r + s, h) - kernel.w(r - s, h)) / (2.0 * s);
                    let err = (kernel.dw_dr(r, h) - fd).abs();
                    assert!(
                        err < 1e-8 * scale,
                        "{}: q = {q}, h = {h}, error {err}",
                        kernel.name()
                    );
                }
            }
        }
    }

    #[test]
    fn scaling_with_smoothing_length() {
        let kernels: Vec<Box<dyn Kernel>> = vec![
            Box::new(M4),
            Box::new(WendlandC4),
            Box::new(Tabulated::default_for(M4)),
        ];
        for kernel in &kernels {
            for h in [0.25_f64, 1.3, 7.0] {
                for q in uniform(0.0, 2.5, 500) {
                    let r = q * h;
                    let w = kernel.w(r, h) * h.powi(3);
                    let dw = kernel.dw_dr(r, h) * h.powi(4);
                    assert!(
                        (w - kernel.w(q, 1.0)).abs() < 1e-13,
                        "{} W at q = {q}, h = {h}",
                        kernel.name()
                    );
                    assert!(
                        (dw - kernel.dw_dr(q, 1.0)).abs() < 1e-12,
                        "{} W' at q = {q}, h = {h}",
                        kernel.name()
                    );
                }
            }
        }
    }

    #[test]
    fn non_negative_and_non_increasing() {
        let kernels: Vec<Box<dyn Kernel>> = vec![
            Box::new(M4),
            Box::new(WendlandC4),
            Box::new(Tabulated::default_for(M4)),
            Box::new(Tabulated::default_for(WendlandC4)),
        ];
        for kernel in &kernels {
            let mut previous = f64::INFINITY;
            for q in uniform(0.0, 2.5, 100_000) {
                let w = kernel.w_q(q);
                assert!(w >= 0.0, "{}: w({q}) = {w}", kernel.name());
                assert!(w <= previous, "{}: w increases at q = {q}", kernel.name());
                assert!(kernel.dw_q(q) <= 0.0, "{}: w'({q}) > 0", kernel.name());
                previous = w;
            }
        }
    }

    /// Checks a table of `kernel` against the analytic form within Δq²/8 · max|f''|, for w and w'.
    /// Returns the measured errors relative to w(0) and max|w'|, and the bounds in the same units.
    fn check_linear_table<K: Kernel + Copy>(
        kernel: K,
        n: usize,
        d2: fn(f64) -> f64,
        d3: fn(f64) -> f64,
    ) -> [f64; 4] {
        let table = Tabulated::new(kernel, n).unwrap();
        let (s, dq) = (kernel.support(), table.spacing());
        let w_scale = kernel.w_q(0.0);
        let dw_scale = max_abs(|q| kernel.dw_q(q), 0.0, s);
        let w_bound = dq * dq / 8.0 * max_abs(d2, 0.0, s) / w_scale;
        let dw_bound = dq * dq / 8.0 * max_abs(d3, 0.0, s) / dw_scale;
        let w_err = table_error(|q| table.w_q(q), |q| kernel.w_q(q), s, n - 1) / w_scale;
        let dw_err = table_error(|q| table.dw_q(q), |q| kernel.dw_q(q), s, n - 1) / dw_scale;
        // Rounding in the interpolation adds a few ulps.
        let slack = 1e-14;
        assert!(
            w_err <= w_bound + slack,
            "{} n = {n}: w error {w_err:e} > bound {w_bound:e}",
            table.name()
        );
        assert!(
            dw_err <= dw_bound + slack,
            "{} n = {n}: w' error {dw_err:e} > bound {dw_bound:e}",
            table.name()
        );
        [w_err, w_bound, dw_err, dw_bound]
    }

    #[test]
    fn table_within_linear_interpolation_bound() {
        for n in [2, 3, 10, 65, 1000, 1025, DEFAULT_TABLE_ENTRIES] {
            check_linear_table(M4, n, m4_d2, m4_d3);
            check_linear_table(WendlandC4, n, wc4_d2, wc4_d3);
        }
        let defaults = [
            (
                "m4-table",
                check_linear_table(M4, DEFAULT_TABLE_ENTRIES, m4_d2, m4_d3),
            ),
            (
                "wendland-c4-table",
                check_linear_table(WendlandC4, DEFAULT_TABLE_ENTRIES, wc4_d2, wc4_d3),
            ),
        ];
        for (name, [w_err, w_bound, dw_err, dw_bound]) in defaults {
            eprintln!("{name}, n = {DEFAULT_TABLE_ENTRIES}: max|Δw|/w(0) = {w_err:.4e} (bound {w_bound:.4e})");
            eprintln!("{name}, n = {DEFAULT_TABLE_ENTRIES}: max|Δw'|/max|w'| = {dw_err:.4e} (bound {dw_bound:.4e})");
        }
    }

    #[test]
    fn hermite_table() {
        // M4 is piecewise cubic with q = 1 on a node (n − 1 even): exact to rounding.
        for n in [3, 65, DEFAULT_TABLE_ENTRIES] {
            let table = Tabulated::new(M4, n).unwrap();
            let err = table_error(|q| table.w_q_hermite(q), |q| M4.w_q(q), 2.0, n - 1);
            assert!(err < 1e-14, "n = {n}: Hermite error {err:e}");
        }
        for n in [10, 65, 1025, DEFAULT_TABLE_ENTRIES] {
            let table = Tabulated::new(WendlandC4, n).unwrap();
            let bound = table.spacing().powi(4) / 384.0 * max_abs(wc4_d4, 0.0, 2.0);
            let err = table_error(|q| table.w_q_hermite(q), |q| WendlandC4.w_q(q), 2.0, n - 1);
            assert!(
                err <= bound + 1e-15,
                "n = {n}: Hermite error {err:e} > bound {bound:e}"
            );
        }
        let table = Tabulated::default_for(WendlandC4);
        for q in [2.0, 2.5, f64::INFINITY] {
            assert_eq!(table.w_q_hermite(q), 0.0);
        }
    }

    #[test]
    fn table_construction() {
        for n in [0, 1] {
            assert!(
                matches!(Tabulated::new(M4, n), Err(Error::InvalidParameter { .. })),
                "n = {n}"
            );
        }
        let table = Tabulated::new(M4, 2).unwrap();
        assert_eq!(table.len(), 2);
        assert_eq!(table.spacing(), 2.0);
        assert_eq!(table.w_q(0.0), M4.w_q(0.0));
        let table = Tabulated::default_for(M4);
        assert_eq!(table.len(), DEFAULT_TABLE_ENTRIES);
        assert!(!table.is_empty());
        assert_eq!(table.name(), "m4-table");
        assert_eq!(table.inner().name(), "m4");
        assert_eq!(
            Tabulated::<WendlandC4>::default().name(),
            "wendland-c4-table"
        );
        // Nodes reproduce the analytic kernel exactly.
        for i in 0..DEFAULT_TABLE_ENTRIES {
            let q = 2.0 * (i as f64 / (DEFAULT_TABLE_ENTRIES - 1) as f64);
            assert!((table.w_q(q) - M4.w_q(q)).abs() < 1e-16, "node {i}");
        }
    }

    #[test]
    fn kernel_choice_names() {
        for choice in KernelChoice::ALL {
            assert_eq!(choice.to_string().parse::<KernelChoice>().unwrap(), choice);
        }
        assert_eq!(KernelChoice::M4.to_string(), M4.name());
        assert_eq!(
            KernelChoice::M4Table.to_string(),
            Tabulated::default_for(M4).name()
        );
        assert_eq!(KernelChoice::WendlandC4.to_string(), WendlandC4.name());
        assert_eq!(KernelChoice::default(), KernelChoice::M4);
        let message = "cubic".parse::<KernelChoice>().unwrap_err().to_string();
        for choice in KernelChoice::ALL {
            assert!(message.contains(choice.name()), "{message}");
        }
        assert!(message.contains("cubic"), "{message}");
    }
}
