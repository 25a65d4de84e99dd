//! Profiles of a snapshot along a coordinate, beside the exact solution where one is known, as a
//! text table that any plotting tool reads (`# x n rho v P u rho_exact v_exact P_exact u_exact`).

use crate::exact::{Primitive, RiemannProblem};
use crate::params::{EosSection, InitialSection, RunParameters};
use crate::particles::Particles;

/// One bin of a profile.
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
    let mut acc = vec![(0usize, 0.0, 0.0, 0.0, 0.0); bins];
    let dx = (hi - lo) / bins as f64;
    for i in 0..p.len() {
        let x = p.position[i][0];
        if !(x >= lo && x < hi) {
            continue;
        }
        let k = (((x - lo) / dx) as usize).min(bins - 1);
        let a = &mut acc[k];
        a.0 += 1;
        a.1 += p.density[i];
        a.2 += p.velocity[i][0];
        a.3 += (gamma - 1.0) * p.density[i] * p.internal_energy[i];
        a.4 += p.internal_energy[i];
    }
    acc.iter()
        .enumerate()
        .filter(|(_, a)| a.0 > 0)
        .map(|(k, a)| {
            let n = a.0 as f64;
            ProfileBin { x: lo + (k as f64 + 0.5) * dx, count: a.0, density: a.1 / n, velocity: a.2 / n, pressure: a.3 / n, internal_energy: a.4 / n }
        })
        .collect()
}

/// The exact solution that a run's parameters have, as a function of (x, t), where there is one
/// (today: shock tubes, by [`RiemannProblem`]).
pub fn exact_solution(params: &RunParameters) -> Option<(RiemannProblem, f64)> {
    match (&params.initial, &params.eos) {
        (InitialSection::ShockTube { interface, rho_left, p_left, rho_right, p_right, .. }, EosSection::Ideal { gamma }) => {
            let l = Primitive { density: *rho_left, velocity: 0.0, pressure: *p_left };
            let r = Primitive { density: *rho_right, velocity: 0.0, pressure: *p_right };
            RiemannProblem::new(l, r, *gamma).ok().map(|rp| (rp, *interface))
        }
        _ => None,
    }
}

/// The profile table: a header line, then one line per bin, `%.17g` reals; exact columns where
/// `exact` is given (problem, x₀) at time `t`.
pub fn profile_table(bins: &[ProfileBin], exact: Option<(RiemannProblem, f64)>, t: f64, gamma: f64) -> String {
    use crate::io::text::format_g17 as g;
    let mut s = String::from("# x n rho v P u");
    if exact.is_some() {
        s.push_str(" rho_exact v_exact P_exact u_exact");
    }
    s.push('\n');
    for b in bins {
        s.push_str(&format!("{} {} {} {} {} {}", g(b.x), b.count, g(b.density), g(b.velocity), g(b.pressure), g(b.internal_energy)));
        if let Some((rp, x0)) = exact {
            let e = if t > 0.0 { rp.sample((b.x - x0) / t) } else if b.x < x0 { rp.left } else { rp.right };
            let u = e.pressure / ((gamma - 1.0) * e.density);
            s.push_str(&format!(" {} {} {} {}", g(e.density), g(e.velocity), g(e.pressure), g(u)));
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
        let t = profile_table(&b, None, 0.0, 1.5);
        assert_eq!(t.lines().count(), 3);
    }
}
