//! The Lane–Emden equation of a polytrope of index n,
//!
//! ```text
//! (1/ξ²) d/dξ (ξ² dθ/dξ) = −θⁿ,   θ(0) = 1,  θ′(0) = 0
//! ```
//!
//! (Chandrasekhar 1939, *An Introduction to the Study of Stellar Structure*, ch. IV, eq. 11;
//! Kippenhahn, Weigert & Weiss 2012, *Stellar Structure and Evolution*, eq. 19.10), integrated for
//! any 0 < n < 5 from the centre to the first zero ξ₁ of θ.
//!
//! ## Method
//! - Start at ξ₀ = 10⁻² from the series θ = 1 − ξ²/6 + n ξ⁴/120 − n(8n − 5) ξ⁶/15120 + O(ξ⁸)
//!   (Horedt 2004, *Polytropes*, eq. 2.1.22), whose truncation error there is below 10⁻¹⁶.
//! - Classical fourth-order Runge–Kutta on y = (θ, θ′) with θ″ = −θⁿ − 2θ′/ξ, step
//!   Δξ = [`STEP`] · (1 + ξ) (a constant number of steps per e-fold at large ξ, where θ varies on the
//!   scale ξ), θⁿ evaluated as max(θ, 0)ⁿ so that a stage beyond the zero stays finite.
//! - The step that takes θ through zero is repeated from its start with a step length found by
//!   bisection (60 halvings) so that it ends on θ = 0: ξ₁ is then as accurate as the integration.
//!
//! With [`STEP`] = 2·10⁻⁴ the tabulated ξ₁, −ξ₁²θ′(ξ₁) and ρ_c/ρ̄ are reproduced to better than
//! 10⁻⁹ relative (n = 1, whose exact solution is sin ξ/ξ, to 10⁻¹²); see the tests.

use crate::error::{Error, Result};

/// Step length Δξ = `STEP` · (1 + ξ) of the Runge–Kutta integration.
pub const STEP: f64 = 2e-4;

/// Where the series start hands over to the integration.
const XI_START: f64 = 1e-2;

/// Points tabulated from the series on [0, ξ₀).
const SERIES_POINTS: usize = 8;

/// ξ beyond which the integration gives up (n so close to 5 that the star is practically infinite).
const XI_MAX: f64 = 1e8;

/// A solved Lane–Emden function θ(ξ) of index n, tabulated from ξ = 0 to its first zero ξ₁.
#[derive(Clone, Debug, PartialEq)]
pub struct LaneEmden {
    n: f64,
    xi: Vec<f64>,
    theta: Vec<f64>,
    dtheta: Vec<f64>,
}

/// Right-hand side of the system y = (θ, θ′): (θ′, −max(θ, 0)ⁿ − 2θ′/ξ).
fn rhs(n: f64, xi: f64, theta: f64, dtheta: f64) -> (f64, f64) {
    (dtheta, -theta.max(0.0).powf(n) - 2.0 * dtheta / xi)
}

/// One classical RK4 step of length `h` from (ξ, θ, θ′).
fn rk4(n: f64, xi: f64, theta: f64, dtheta: f64, h: f64) -> (f64, f64) {
    let (k1a, k1b) = rhs(n, xi, theta, dtheta);
    let (k2a, k2b) = rhs(
        n,
        xi + 0.5 * h,
        theta + 0.5 * h * k1a,
        dtheta + 0.5 * h * k1b,
    );
    let (k3a, k3b) = rhs(
        n,
        xi + 0.5 * h,
        theta + 0.5 * h * k2a,
        dtheta + 0.5 * h * k2b,
    );
    let (k4a, k4b) = rhs(n, xi + h, theta + h * k3a, dtheta + h * k3b);
    (
        theta + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
        dtheta + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b),
    )
}

impl LaneEmden {
    /// Integrates the Lane–Emden equation of index `n` to its first zero (see the module docs).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `n` when n is not finite, n ≤ 0 (n = 0 has θ = 1 − ξ²/6
    /// and no use for SPH stars here) or n ≥ 5 (θ has no zero: the star is infinite), or when n is so
    /// close to 5 that ξ₁ exceeds 10⁸.
    pub fn solve(n: f64) -> Result<LaneEmden> {
        if !(n.is_finite() && n > 0.0 && n < 5.0) {
            return Err(Error::InvalidParameter {
                name: "n".into(),
                message: format!(
                    "polytropic index n = {n}: must satisfy 0 < n < 5 (n ≥ 5 has no surface)"
                ),
            });
        }
        let x0 = XI_START;
        let series_theta = 1.0 - x0 * x0 / 6.0 + n * x0.powi(4) / 120.0
            - n * (8.0 * n - 5.0) * x0.powi(6) / 15120.0;
        let series_dtheta =
            -x0 / 3.0 + n * x0.powi(3) / 30.0 - 6.0 * n * (8.0 * n - 5.0) * x0.powi(5) / 15120.0;
        // Table the series itself on [0, ξ₀] too, so that linear interpolation there is as fine as
        // beyond (ξ₀/8 apart: error ≈ (ξ₀/8)²/24 of θ).
        let (mut xi, mut theta, mut dtheta) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..SERIES_POINTS {
            let x = x0 * k as f64 / SERIES_POINTS as f64;
            xi.push(x);
            theta.push(
                1.0 - x * x / 6.0 + n * x.powi(4) / 120.0
                    - n * (8.0 * n - 5.0) * x.powi(6) / 15120.0,
            );
            dtheta.push(
                -x / 3.0 + n * x.powi(3) / 30.0 - 6.0 * n * (8.0 * n - 5.0) * x.powi(5) / 15120.0,
            );
        }
        xi.push(x0);
        theta.push(series_theta);
        dtheta.push(series_dtheta);
        let (mut x, mut t, mut dt) = (x0, series_theta, series_dtheta);
        loop {
            let h = STEP * (1.0 + x);
            let (t_new, dt_new) = rk4(n, x, t, dt, h);
            if t_new > 0.0 {
                x += h;
                t = t_new;
                dt = dt_new;
                xi.push(x);
                theta.push(t);
                dtheta.push(dt);
                if x > XI_MAX {
                    return Err(Error::InvalidParameter {
                        name: "n".into(),
                        message: format!("polytropic index n = {n} is too close to 5: θ has no zero below ξ = {XI_MAX:e}"),
                    });
                }
                continue;
            }
            // θ crosses zero within this step: bisect the step length so that it ends on θ = 0.
            let (mut lo, mut hi) = (0.0, h);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if rk4(n, x, t, dt, mid).0 > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let s = 0.5 * (lo + hi);
            let (_, dt_end) = rk4(n, x, t, dt, s);
            xi.push(x + s);
            theta.push(0.0);
            dtheta.push(dt_end);
            break;
        }
        Ok(LaneEmden {
            n,
            xi,
            theta,
            dtheta,
        })
    }

    /// The polytropic index n.
    pub fn index(&self) -> f64 {
        self.n
    }

    /// The first zero ξ₁ of θ (the surface).
    pub fn xi1(&self) -> f64 {
        self.xi.last().copied().unwrap_or(0.0)
    }

    /// θ′(ξ₁), the slope at the surface (negative).
    pub fn dtheta1(&self) -> f64 {
        self.dtheta.last().copied().unwrap_or(0.0)
    }

    /// −ξ₁² θ′(ξ₁), the dimensionless mass (Chandrasekhar 1939, ch. IV, table 4).
    pub fn mass_coefficient(&self) -> f64 {
        let x1 = self.xi1();
        -x1 * x1 * self.dtheta1()
    }

    /// ρ_c / ρ̄ = −ξ₁ / (3 θ′(ξ₁)), the central over the mean density (Kippenhahn et al. 2012,
    /// eq. 19.20).
    pub fn central_concentration(&self) -> f64 {
        -self.xi1() / (3.0 * self.dtheta1())
    }

    /// The tabulated ξ, from 0 to ξ₁ (increasing).
    pub fn xi(&self) -> &[f64] {
        &self.xi
    }

    /// θ at each [`xi`](Self::xi) (1 at the centre, 0 at ξ₁).
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// θ′ = dθ/dξ at each [`xi`](Self::xi).
    pub fn dtheta(&self) -> &[f64] {
        &self.dtheta
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    /// The table of `docs/VALIDATION.md` (Chandrasekhar 1939, table 4), to its 6 digits (the table
    /// rounds: −ξ₁²θ′ = 2.018236 for n = 3 is 2.01824 there, 2·10⁻⁶ off).
    #[test]
    fn reproduces_the_tabulated_constants() {
        let table = [
            (1.0, PI, PI, 3.28987),
            (1.5, 3.65375, 2.71406, 5.99070),
            (3.0, 6.89685, 2.01824, 54.1825),
        ];
        for (n, xi1, mass, conc) in table {
            let le = LaneEmden::solve(n).unwrap();
            assert!(rel(le.xi1(), xi1) < 1e-5, "n = {n}: ξ₁ = {}", le.xi1());
            assert!(
                rel(le.mass_coefficient(), mass) < 1e-5,
                "n = {n}: −ξ₁²θ′ = {}",
                le.mass_coefficient()
            );
            assert!(
                rel(le.central_concentration(), conc) < 1e-5,
                "n = {n}: ρc/ρ̄ = {}",
                le.central_concentration()
            );
        }
    }

    #[test]
    fn n1_matches_sin_xi_over_xi() {
        let le = LaneEmden::solve(1.0).unwrap();
        assert!(rel(le.xi1(), PI) < 1e-11, "{}", le.xi1() - PI);
        assert!(rel(le.mass_coefficient(), PI) < 1e-10);
        for (k, &x) in le.xi().iter().enumerate().skip(1) {
            let exact = x.sin() / x;
            assert!((le.theta()[k] - exact).abs() < 1e-11, "ξ = {x}");
        }
    }

    #[test]
    fn other_indices_have_a_surface() {
        // ξ₁ for n = 0.5, 2, 4 and 4.5 (Horedt 2004, table 2.1.2; Chandrasekhar 1939, table 4).
        for (n, xi1) in [
            (0.5, 2.752698),
            (2.0, 4.352875),
            (4.0, 14.97155),
            (4.5, 31.83646),
        ] {
            let le = LaneEmden::solve(n).unwrap();
            assert!(rel(le.xi1(), xi1) < 1e-5, "n = {n}: ξ₁ = {}", le.xi1());
            assert!(le.xi().windows(2).all(|w| w[1] > w[0]));
            assert!(le.theta().windows(2).all(|w| w[1] < w[0]));
        }
    }

    #[test]
    fn index_out_of_range_names_n() {
        for n in [5.0, 6.0, 0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(LaneEmden::solve(n), Err(Error::InvalidParameter { name, .. }) if name == "n"),
                "n = {n}"
            );
        }
    }
}
