//! Profiles of a snapshot along x (shock tubes) or in spherical shells about the origin (blasts,
//! implosions), beside the exact solution where one is known, as a text table that any plotting
//! tool reads (`# x n rho v P u rho_exact v_exact P_exact u_exact`, `r` for radial profiles, where
//! v is the radial velocity).

use crate::exact::{Primitive, RiemannProblem};
use crate::math::Vec3;
use crate::math::{dot, norm};
use crate::params::{EosSection, InitialSection, RunParameters};
use crate::particles::Particles;

/// One bin of a profile (x, or r with the radial velocity, for [`profile_r`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProfileBin {
    /// Bin centre.
    pub x: f64,
    /// Particles in the bin.
    pub count: usize,
    /// Mean density.
    pub density: f64,
    /// Mean velocity along x.
    pub velocity: f64,
    /// Mean pressure.
    pub pressure: f64,
    /// Mean specific internal energy.
    pub internal_energy: f64,
}

/// Means of ρ, v_x, P = (γ − 1)ρu and u in `bins` equal bins of x over [lo, hi) (empty bins are
/// left out). `gamma` converts u to P.
pub fn profile_x(p: &Particles, gamma: f64, lo: f64, hi: f64, bins: usize) -> Vec<ProfileBin> {
    binned(p, gamma, lo, hi, bins, |x, v| (x[0], v[0]))
}

/// Means of ρ, the radial velocity v·r̂, P = (γ − 1)ρu and u in `bins` spherical shells of equal
/// width about the origin over 0 ≤ r < `r_max` (empty shells are left out).
pub fn profile_r(p: &Particles, gamma: f64, r_max: f64, bins: usize) -> Vec<ProfileBin> {
    binned(p, gamma, 0.0, r_max, bins, |x, v| {
        let r = norm(x);
        (r, if r > 0.0 { dot(v, x) / r } else { 0.0 })
    })
}

/// The bins of [`profile_x`] and [`profile_r`]: `coordinate(x, v)` gives each particle's binned
/// coordinate and velocity component.
fn binned(
    p: &Particles,
    gamma: f64,
    lo: f64,
    hi: f64,
    bins: usize,
    coordinate: impl Fn(&Vec3, &Vec3) -> (f64, f64),
) -> Vec<ProfileBin> {
    let mut acc = vec![(0usize, 0.0, 0.0, 0.0, 0.0); bins];
    let dx = (hi - lo) / bins as f64;
    for i in 0..p.len() {
        let (x, v) = coordinate(&p.position[i], &p.velocity[i]);
        if !(x >= lo && x < hi) {
            continue;
        }
        let k = (((x - lo) / dx) as usize).min(bins - 1);
        let a = &mut acc[k];
        a.0 += 1;
        a.1 += p.density[i];
        a.2 += v;
        a.3 += (gamma - 1.0) * p.density[i] * p.internal_energy[i];
        a.4 += p.internal_energy[i];
    }
    acc.iter()
        .enumerate()
        .filter(|(_, a)| a.0 > 0)
        .map(|(k, a)| {
            let n = a.0 as f64;
            ProfileBin {
                x: lo + (k as f64 + 0.5) * dx,
                count: a.0,
                density: a.1 / n,
                velocity: a.2 / n,
                pressure: a.3 / n,
                internal_energy: a.4 / n,
            }
        })
        .collect()
}

/// An exact solution, as a function of the profile coordinate (x or r) and t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ExactSolution {
    /// A shock tube: the Riemann problem with its interface at x₀.
    Riemann {
        /// The left and right states.
        problem: RiemannProblem,
        /// The interface position x₀.
        interface: f64,
    },
    /// The spherical Noh implosion (radial coordinate, radial velocity).
    Noh(crate::setup::implosion::Implosion, f64),
}

impl ExactSolution {
    /// The exact state at coordinate `x` (x or r) and time `t`.
    pub fn state(&self, x: f64, t: f64) -> Primitive {
        match *self {
            ExactSolution::Riemann { problem, interface } => {
                if t > 0.0 {
                    problem.sample((x - interface) / t)
                } else if x < interface {
                    problem.left
                } else {
                    problem.right
                }
            }
            ExactSolution::Noh(imp, gamma) => {
                let (density, velocity, pressure) =
                    crate::setup::implosion::noh_exact(&imp, gamma, x, t);
                Primitive {
                    density,
                    velocity,
                    pressure,
                }
            }
        }
    }
}

/// Whether a run's profile is radial (spherical problems: Sedov blast, Noh implosion) rather than
/// along x.
pub fn is_radial(params: &RunParameters) -> bool {
    matches!(
        params.initial,
        InitialSection::Sedov(_) | InitialSection::Noh(_)
    )
}

/// The exact solution that a run's parameters have, where there is one (shock tubes, by
/// [`RiemannProblem`]; the Noh implosion).
pub fn exact_solution(params: &RunParameters) -> Option<ExactSolution> {
    match (&params.initial, &params.eos) {
        (
            InitialSection::ShockTube(crate::setup::tube::ShockTubeSetup {
                interface,
                rho_left,
                p_left,
                rho_right,
                p_right,
                ..
            }),
            EosSection::Ideal { gamma },
        ) => {
            let l = Primitive {
                density: *rho_left,
                velocity: 0.0,
                pressure: *p_left,
            };
            let r = Primitive {
                density: *rho_right,
                velocity: 0.0,
                pressure: *p_right,
            };
            RiemannProblem::new(l, r, *gamma)
                .ok()
                .map(|problem| ExactSolution::Riemann {
                    problem,
                    interface: *interface,
                })
        }
        (
            InitialSection::Noh(crate::setup::implosion::NohSetup {
                radius,
                density,
                speed,
                background_pressure,
                ..
            }),
            EosSection::Ideal { gamma },
        ) => {
            let imp = crate::setup::implosion::Implosion {
                density: *density,
                background_pressure: *background_pressure,
                speed: *speed,
                radius: *radius,
            };
            Some(ExactSolution::Noh(imp, *gamma))
        }
        _ => None,
    }
}

/// The profile table: a header line naming the coordinate (`x` or `r`), then one line per bin,
/// `%.17g` reals; exact columns where `exact` is given, at time `t`.
pub fn profile_table(
    bins: &[ProfileBin],
    coordinate: &str,
    exact: Option<&ExactSolution>,
    t: f64,
    gamma: f64,
) -> String {
    use crate::io::text::format_g17 as g;
    let mut s = format!("# {coordinate} n rho v P u");
    if exact.is_some() {
        s.push_str(" rho_exact v_exact P_exact u_exact");
    }
    s.push('\n');
    for b in bins {
        s.push_str(&format!(
            "{} {} {} {} {} {}",
            g(b.x),
            b.count,
            g(b.density),
            g(b.velocity),
            g(b.pressure),
            g(b.internal_energy)
        ));
        if let Some(exact) = exact {
            let e = exact.state(b.x, t);
            let u = e.pressure / ((gamma - 1.0) * e.density);
            s.push_str(&format!(
                " {} {} {} {}",
                g(e.density),
                g(e.velocity),
                g(e.pressure),
                g(u)
            ));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_average_and_skip_empty() {
        let mut p = Particles::zeroed(3);
        p.position = vec![[0.1, 0.0, 0.0], [0.15, 0.0, 0.0], [0.9, 0.0, 0.0]];
        p.density = vec![1.0, 3.0, 5.0];
        p.internal_energy = vec![1.0, 1.0, 2.0];
        let b = profile_x(&p, 1.5, 0.0, 1.0, 5);
        assert_eq!(b.len(), 2);
        assert_eq!(b[0].count, 2);
        assert_eq!(b[0].density, 2.0);
        assert_eq!(b[0].pressure, 0.5 * (0.5 * 1.0 + 0.5 * 3.0));
        assert_eq!(b[1].x, 0.9);
        let t = profile_table(&b, "x", None, 0.0, 1.5);
        assert_eq!(t.lines().count(), 3);
    }

    #[test]
    fn radial_bins_use_the_radial_velocity() {
        let mut p = Particles::zeroed(3);
        p.position = vec![[0.3, 0.4, 0.0], [0.0, -0.5, 0.0], [2.0, 0.0, 0.0]];
        p.velocity = vec![[-0.6, -0.8, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]];
        p.density = vec![1.0, 3.0, 5.0];
        let b = profile_r(&p, 5.0 / 3.0, 1.0, 4);
        assert_eq!(b.len(), 1, "the particle at r = 2 is outside r_max");
        assert_eq!(b[0].count, 2);
        assert!((b[0].x - 0.625).abs() < 1e-15);
        assert!((b[0].velocity + 1.0).abs() < 1e-15, "v·r̂ = −1 for both");
        assert_eq!(b[0].density, 2.0);
    }

    #[test]
    fn noh_exact_columns_jump_at_the_shock() {
        let imp = crate::setup::implosion::Implosion {
            density: 1.0,
            background_pressure: 0.0,
            speed: 1.0,
            radius: 1.0,
        };
        let e = ExactSolution::Noh(imp, 5.0 / 3.0);
        let bins = [0.1, 0.3].map(|x| ProfileBin {
            x,
            count: 1,
            density: 1.0,
            velocity: 0.0,
            pressure: 0.0,
            internal_energy: 0.0,
        });
        let table = profile_table(&bins, "r", Some(&e), 0.6, 5.0 / 3.0);
        let rows: Vec<Vec<f64>> = table
            .lines()
            .skip(1)
            .map(|l| l.split_whitespace().map(|w| w.parse().unwrap()).collect())
            .collect();
        assert!(table.starts_with("# r n rho v P u rho_exact"));
        assert!(
            (rows[0][6] - 64.0).abs() < 1e-12
                && rows[0][7] == 0.0
                && (rows[0][9] - 0.5).abs() < 1e-12
        );
        assert!(
            (rows[1][6] - 9.0).abs() < 1e-12 && rows[1][7] == -1.0,
            "(1 + 0.6/0.3)² = 9, v = −1"
        );
    }
}
