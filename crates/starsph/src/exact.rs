//! Exact solutions that the test problems are checked against.
//!
//! [`RiemannProblem`]: the exact solution of the Riemann problem of gas dynamics for an ideal gas
//! (Toro 1999, *Riemann Solvers and Numerical Methods for Fluid Dynamics*, 2nd ed., ch. 4): the star
//! pressure p* from the root of f(p) = f_L(p) + f_R(p) + u_R − u_L (eqs. 4.5–4.7) by Newton–Raphson
//! (§4.3.2), the star velocity u* (eq. 4.9), and the self-similar solution sampled at ξ = (x − x₀)/t
//! (§4.5, Fig. 4.14).

use crate::error::{Error, Result};

/// A primitive state (ρ, u, p).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    /// Density.
    pub density: f64,
    /// Velocity.
    pub velocity: f64,
    /// Pressure.
    pub pressure: f64,
}

/// A Riemann problem: left and right states meeting at x₀ at t = 0, ideal gas of index γ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RiemannProblem {
    /// State for x < x₀.
    pub left: Primitive,
    /// State for x > x₀.
    pub right: Primitive,
    /// γ.
    pub gamma: f64,
    /// Star-region pressure p*.
    pub p_star: f64,
    /// Star-region velocity u*.
    pub u_star: f64,
}

impl RiemannProblem {
    /// Solves for p* and u*. Errors: non-positive densities or pressures, γ ≤ 1, or a vacuum-
    /// generating pair of states (Toro eq. 4.40), none of which the tests need.
    pub fn new(left: Primitive, right: Primitive, gamma: f64) -> Result<Self> {
        let bad = |m: String| Error::InvalidParameter {
            name: "riemann".into(),
            message: m,
        };
        if !(gamma > 1.0)
            || [left.density, left.pressure, right.density, right.pressure]
                .iter()
                .any(|&v| !(v > 0.0 && v.is_finite()))
        {
            return Err(bad("densities and pressures must be > 0 and γ > 1".into()));
        }
        let (cl, cr) = (sound(left, gamma), sound(right, gamma));
        if 2.0 * (cl + cr) / (gamma - 1.0) <= right.velocity - left.velocity {
            return Err(bad("the states generate a vacuum".into()));
        }
        // Starting guess: the two-rarefaction approximation (Toro eq. 4.46), then Newton–Raphson.
        let z = (gamma - 1.0) / (2.0 * gamma);
        let mut p = ((cl + cr - 0.5 * (gamma - 1.0) * (right.velocity - left.velocity))
            / (cl / left.pressure.powf(z) + cr / right.pressure.powf(z)))
        .powf(1.0 / z);
        for _ in 0..100 {
            let (fl, dl) = f_k(p, left, gamma);
            let (fr, dr) = f_k(p, right, gamma);
            let f = fl + fr + right.velocity - left.velocity;
            let next = (p - f / (dl + dr)).max(1e-14 * p);
            let change = 2.0 * (next - p).abs() / (next + p);
            p = next;
            if change < 1e-15 {
                break;
            }
        }
        let u = 0.5 * (left.velocity + right.velocity)
            + 0.5 * (f_k(p, right, gamma).0 - f_k(p, left, gamma).0);
        Ok(RiemannProblem {
            left,
            right,
            gamma,
            p_star: p,
            u_star: u,
        })
    }

    /// The solution at ξ = (x − x₀)/t (Toro §4.5).
    pub fn sample(&self, xi: f64) -> Primitive {
        let g = self.gamma;
        let (ps, us) = (self.p_star, self.u_star);
        let g6 = (g - 1.0) / (g + 1.0);
        if xi <= us {
            let w = self.left;
            let c = sound(w, g);
            if ps > w.pressure {
                let s = w.velocity
                    - c * ((g + 1.0) / (2.0 * g) * ps / w.pressure + (g - 1.0) / (2.0 * g)).sqrt();
                if xi <= s {
                    w
                } else {
                    Primitive {
                        density: w.density * (ps / w.pressure + g6) / (g6 * ps / w.pressure + 1.0),
                        velocity: us,
                        pressure: ps,
                    }
                }
            } else {
                let head = w.velocity - c;
                let tail = us - c * (ps / w.pressure).powf((g - 1.0) / (2.0 * g));
                if xi <= head {
                    w
                } else if xi >= tail {
                    Primitive {
                        density: w.density * (ps / w.pressure).powf(1.0 / g),
                        velocity: us,
                        pressure: ps,
                    }
                } else {
                    let u = 2.0 / (g + 1.0) * (c + 0.5 * (g - 1.0) * w.velocity + xi);
                    let cf = 2.0 / (g + 1.0) * (c + 0.5 * (g - 1.0) * (w.velocity - xi));
                    Primitive {
                        density: w.density * (cf / c).powf(2.0 / (g - 1.0)),
                        velocity: u,
                        pressure: w.pressure * (cf / c).powf(2.0 * g / (g - 1.0)),
                    }
                }
            }
        } else {
            let w = self.right;
            let c = sound(w, g);
            if ps > w.pressure {
                let s = w.velocity
                    + c * ((g + 1.0) / (2.0 * g) * ps / w.pressure + (g - 1.0) / (2.0 * g)).sqrt();
                if xi >= s {
                    w
                } else {
                    Primitive {
                        density: w.density * (ps / w.pressure + g6) / (g6 * ps / w.pressure + 1.0),
                        velocity: us,
                        pressure: ps,
                    }
                }
            } else {
                let head = w.velocity + c;
                let tail = us + c * (ps / w.pressure).powf((g - 1.0) / (2.0 * g));
                if xi >= head {
                    w
                } else if xi <= tail {
                    Primitive {
                        density: w.density * (ps / w.pressure).powf(1.0 / g),
                        velocity: us,
                        pressure: ps,
                    }
                } else {
                    let u = 2.0 / (g + 1.0) * (-c + 0.5 * (g - 1.0) * w.velocity + xi);
                    let cf = 2.0 / (g + 1.0) * (c - 0.5 * (g - 1.0) * (w.velocity - xi));
                    Primitive {
                        density: w.density * (cf / c).powf(2.0 / (g - 1.0)),
                        velocity: u,
                        pressure: w.pressure * (cf / c).powf(2.0 * g / (g - 1.0)),
                    }
                }
            }
        }
    }

    /// Speeds of the left rarefaction head and tail (or the left shock, twice), the contact, and the
    /// right shock (or the right rarefaction head), in units of ξ.
    pub fn wave_speeds(&self) -> WaveSpeeds {
        let g = self.gamma;
        let (l, r) = (self.left, self.right);
        let (cl, cr) = (sound(l, g), sound(r, g));
        let left = if self.p_star > l.pressure {
            let s = l.velocity
                - cl * ((g + 1.0) / (2.0 * g) * self.p_star / l.pressure + (g - 1.0) / (2.0 * g))
                    .sqrt();
            (s, s)
        } else {
            (
                l.velocity - cl,
                self.u_star - cl * (self.p_star / l.pressure).powf((g - 1.0) / (2.0 * g)),
            )
        };
        let right = if self.p_star > r.pressure {
            r.velocity
                + cr * ((g + 1.0) / (2.0 * g) * self.p_star / r.pressure + (g - 1.0) / (2.0 * g))
                    .sqrt()
        } else {
            r.velocity + cr
        };
        WaveSpeeds {
            left_head: left.0,
            left_tail: left.1,
            contact: self.u_star,
            right,
        }
    }
}

/// Wave speeds of a Riemann solution (see [`RiemannProblem::wave_speeds`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaveSpeeds {
    /// Left rarefaction head (or left shock).
    pub left_head: f64,
    /// Left rarefaction tail (or left shock).
    pub left_tail: f64,
    /// Contact discontinuity.
    pub contact: f64,
    /// Right shock (or right rarefaction head).
    pub right: f64,
}

fn sound(w: Primitive, gamma: f64) -> f64 {
    (gamma * w.pressure / w.density).sqrt()
}

/// Toro (1999) eqs. 4.6–4.7 and their derivatives (eq. 4.37).
fn f_k(p: f64, w: Primitive, g: f64) -> (f64, f64) {
    if p > w.pressure {
        let a = 2.0 / ((g + 1.0) * w.density);
        let b = (g - 1.0) / (g + 1.0) * w.pressure;
        let q = (a / (p + b)).sqrt();
        (
            (p - w.pressure) * q,
            q * (1.0 - 0.5 * (p - w.pressure) / (b + p)),
        )
    } else {
        let c = sound(w, g);
        let e = (g - 1.0) / (2.0 * g);
        (
            2.0 * c / (g - 1.0) * ((p / w.pressure).powf(e) - 1.0),
            (p / w.pressure).powf(-(g + 1.0) / (2.0 * g)) / (w.density * c),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sod(gamma: f64) -> RiemannProblem {
        RiemannProblem::new(
            Primitive {
                density: 1.0,
                velocity: 0.0,
                pressure: 1.0,
            },
            Primitive {
                density: 0.125,
                velocity: 0.0,
                pressure: 0.1,
            },
            gamma,
        )
        .unwrap()
    }

    #[test]
    fn sod_matches_the_reference_table() {
        // docs/VALIDATION.md, x₀ = 0.5, t = 0.2; the table has 6 decimals.
        for (gamma, ps, us, rl, rr, head, tail, contact, shock) in [
            (
                1.4, 0.303130, 0.927453, 0.426319, 0.265574, 0.263357, 0.485945, 0.685491, 0.850431,
            ),
            (
                5.0 / 3.0,
                0.293945,
                0.841195,
                0.479689,
                0.229806,
                0.241801,
                0.466120,
                0.668239,
                0.868895,
            ),
        ] {
            let r = sod(gamma);
            let tol = 1.5e-6;
            assert!((r.p_star - ps).abs() < tol, "{gamma}: p* {}", r.p_star);
            assert!((r.u_star - us).abs() < tol);
            let x = |xi: f64| 0.5 + 0.2 * xi;
            let w = r.wave_speeds();
            assert!((x(w.left_head) - head).abs() < tol);
            assert!((x(w.left_tail) - tail).abs() < tol);
            assert!((x(w.contact) - contact).abs() < tol);
            assert!((x(w.right) - shock).abs() < tol);
            let rho = |xx: f64| r.sample((xx - 0.5) / 0.2).density;
            assert!((rho(0.5 * (tail + contact)) - rl).abs() < tol);
            assert!((rho(0.5 * (contact + shock)) - rr).abs() < tol);
            assert_eq!(rho(0.1), 1.0);
            assert_eq!(rho(0.95), 0.125);
            // The fan is continuous at its ends.
            let eps = 1e-9;
            assert!((rho(x(w.left_head) + eps) - 1.0).abs() < 1e-6);
            assert!((rho(x(w.left_tail) - eps) - rho(x(w.left_tail) + eps)).abs() < 1e-6);
        }
    }
}
