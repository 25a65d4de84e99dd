//! The debris of a tidal disruption: which gas stays in the star's remnant, which is bound to the
//! point mass (the black hole) and which escapes; the distribution of the debris over specific
//! orbital energy, dM/dE, and the fallback rate that follows from it. Pure computation on a
//! state (no files).
//!
//! ## Classification ([`classify`])
//! 1. **The remnant.** Seeded at the star's core (a point mass, [`DebrisOptions::core`]) or,
//!    without one, at the densest gas particle. Every gas particle starts as a member; then, as
//!    the bound mass of [`crate::remnants`] (Lombardi et al. 2006, ApJ 640, 441, §2.4), each
//!    particle's energy with respect to the remnant is
//!    e = ½|v − V|² + u + φ_rem(|x − X|),
//!    with X, V the remnant's centre and velocity and φ_rem the spherical potential of its
//!    members about X (Binney & Tremaine 2008, eq. 2.28; the core, if any, a point mass with its
//!    softening). A particle is a member when e < 0 and it lies within the remnant's own tidal
//!    radius d (M_rem/M_h)^{1/3} (Rees's r_t with the remnant as the star, d its distance from
//!    the point mass), beyond which the point mass's tide takes it. X and V become the
//!    mass-weighted means of the members (and the core), and this is repeated until no particle
//!    changes side (at most [`MAX_ITERATIONS`] times). The seed is X, V of the first round.
//! 2. **The rest.** Each other particle's specific orbital energy about the point mass is
//!    ε = ½|v − v_h|² − G M_h/|x − x_h|: the two-body energy, without the remnant's potential and
//!    without u (the debris moves ballistically once it leaves the star; Rees 1988, Nature 333,
//!    523; Lodato, King & Pringle 2009, MNRAS 392, 332). ε < 0: bound to the point mass;
//!    ε ≥ 0: unbound.
//!
//! ## Fallback ([`fallback_rates`])
//! Debris of energy ε < 0 returns to periastron after one Kepler period
//! t(ε) = 2π G M_h (−2ε)^{−3/2}, counted from the periastron passage (the energies are frozen in
//! then), so E(t) = −½ (2π G M_h / t)^{2/3} and
//! Ṁ = (dM/dE) |dE/dt|,  dE/dt = (2π G M_h)^{2/3} t^{−5/3} / 3
//! (Rees 1988; Phinney 1989, IAU Symp. 136, 543): for a flat dM/dE, Ṁ ∝ t^{−5/3}.

use crate::error::{Error, Result};
use crate::gravity::Softening;
use crate::kernel::M4;
use crate::math::{distance2, Vec3};
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use std::f64::consts::PI;

/// The most rounds of the remnant's iteration.
pub const MAX_ITERATIONS: usize = 100;

/// What [`classify`] needs beside the particles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DebrisOptions {
    /// The index of the disrupting point mass among the point masses.
    pub hole: usize,
    /// The index of the star's core among the point masses, if it has one.
    pub core: Option<usize>,
    /// G.
    pub gravitational_constant: f64,
}

/// Where a gas particle's mass goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// Bound to the star's remnant.
    Remnant,
    /// Bound to the point mass (ε < 0).
    BoundToHole,
    /// Unbound (ε ≥ 0).
    Unbound,
}

/// The classification of the gas (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Debris {
    /// Each gas particle's fate.
    pub fate: Vec<Fate>,
    /// Each gas particle's specific orbital energy ε about the point mass (remnant members too).
    pub energy: Vec<f64>,
    /// Gas mass in the remnant (its core not included).
    pub remnant_mass: f64,
    /// Gas mass bound to the point mass.
    pub bound_mass: f64,
    /// Unbound gas mass.
    pub unbound_mass: f64,
    /// The remnant's centre and velocity (`None` when it has no members and no core).
    pub remnant: Option<(Vec3, Vec3)>,
    /// Rounds of the remnant's iteration.
    pub iterations: usize,
    /// Whether the iteration stopped because no particle changed side.
    pub converged: bool,
}

fn bad(name: &str, message: String) -> Error {
    Error::InvalidParameter {
        name: name.into(),
        message,
    }
}

/// Classifies each gas particle of `gas` as remnant, bound to the point mass or unbound (module
/// docs).
///
/// # Errors
/// [`Error::InvalidParameter`] naming `hole` or `core` (not a point mass, or the same one),
/// `gravitational_constant` (not finite and > 0), or `density` (no core and no gas particle with
/// ρ > 0 to seed the remnant); [`Error::LengthMismatch`] and [`Error::InvalidPointMass`] for bad
/// stores.
pub fn classify(gas: &Particles, points: &PointMasses, options: &DebrisOptions) -> Result<Debris> {
    gas.check_lengths()?;
    points.validate()?;
    let g = options.gravitational_constant;
    if !(g.is_finite() && g > 0.0) {
        return Err(bad(
            "gravitational_constant",
            format!("{g}: must be finite and > 0"),
        ));
    }
    let h = options.hole;
    if h >= points.len() {
        return Err(bad(
            "hole",
            format!(
                "point mass {h} does not exist ({} point masses)",
                points.len()
            ),
        ));
    }
    if let Some(c) = options.core {
        if c >= points.len() || c == h {
            return Err(bad(
                "core",
                format!(
                    "point mass {c} is not a core beside the point mass {h} ({} point masses)",
                    points.len()
                ),
            ));
        }
    }
    let n = gas.len();
    let (xh, vh, mh) = (points.position[h], points.velocity[h], points.mass[h]);
    let energy: Vec<f64> = (0..n)
        .map(|i| {
            let v2 = distance2(&gas.velocity[i], &vh);
            0.5 * v2 - g * mh / distance2(&gas.position[i], &xh).sqrt()
        })
        .collect();
    // The seed of the remnant.
    let (mut centre, mut velocity) = match options.core {
        Some(c) => (points.position[c], points.velocity[c]),
        None => {
            let densest = (0..n)
                .filter(|&i| gas.density[i] > 0.0)
                .max_by(|&a, &b| gas.density[a].total_cmp(&gas.density[b]))
                .ok_or_else(|| {
                    bad(
                        "density",
                        "no gas particle has a density > 0 to seed the remnant, and no core is given".into(),
                    )
                })?;
            (gas.position[densest], gas.velocity[densest])
        }
    };
    let core = options.core.map(|c| {
        (
            points.mass[c],
            points.softening[c],
            points.position[c],
            points.velocity[c],
        )
    });
    let mut member = vec![true; n];
    let mut iterations = 0;
    let mut converged = false;
    let mut have_remnant = true;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        // Members sorted by distance from the centre; prefix masses and suffix Σ m/r.
        let radius: Vec<f64> = (0..n)
            .map(|i| distance2(&gas.position[i], &centre).sqrt())
            .collect();
        let mut order: Vec<usize> = (0..n).filter(|&i| member[i]).collect();
        order.sort_by(|&a, &b| radius[a].total_cmp(&radius[b]));
        let sorted_r: Vec<f64> = order.iter().map(|&i| radius[i]).collect();
        let mut inner = vec![0.0; order.len() + 1];
        for (k, &i) in order.iter().enumerate() {
            inner[k + 1] = inner[k] + gas.mass[i];
        }
        let mut outer = vec![0.0; order.len() + 1];
        for k in (0..order.len()).rev() {
            let i = order[k];
            outer[k] = outer[k + 1]
                + if radius[i] > 0.0 {
                    gas.mass[i] / radius[i]
                } else {
                    0.0
                };
        }
        let remnant_mass = inner[order.len()] + core.map_or(0.0, |c| c.0);
        let d = distance2(&centre, &xh).sqrt();
        let reach = d * (remnant_mass / mh).cbrt();
        let mut next = vec![false; n];
        for i in 0..n {
            let r = radius[i];
            let k = sorted_r.partition_point(|&s| s < r);
            let mut phi_over_g = -outer[k] - if r > 0.0 { inner[k] / r } else { 0.0 };
            if member[i] && r > 0.0 {
                // Not its own well: a member sits at index ≥ k, in the outer sum.
                phi_over_g += gas.mass[i] / r;
            }
            if let Some((mc, eps, _, _)) = core {
                phi_over_g -= mc * M4.potential_factor(r, eps);
            }
            let e = 0.5 * distance2(&gas.velocity[i], &velocity)
                + gas.internal_energy[i]
                + g * phi_over_g;
            next[i] = e < 0.0 && r < reach;
        }
        let same = next == member;
        member = next;
        // The new centre and velocity: the members (and the core).
        let (mut m, mut x, mut v) = (0.0, [0.0; 3], [0.0; 3]);
        if let Some((mc, _, xc, vc)) = core {
            m += mc;
            for k in 0..3 {
                x[k] += mc * xc[k];
                v[k] += mc * vc[k];
            }
        }
        for i in (0..n).filter(|&i| member[i]) {
            m += gas.mass[i];
            for k in 0..3 {
                x[k] += gas.mass[i] * gas.position[i][k];
                v[k] += gas.mass[i] * gas.velocity[i][k];
            }
        }
        if !(m > 0.0) {
            have_remnant = false;
            converged = true;
            break;
        }
        centre = x.map(|c| c / m);
        velocity = v.map(|c| c / m);
        if same {
            converged = true;
            break;
        }
    }
    let mut fate = Vec::with_capacity(n);
    let (mut remnant_mass, mut bound_mass, mut unbound_mass) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let f = if member[i] {
            remnant_mass += gas.mass[i];
            Fate::Remnant
        } else if energy[i] < 0.0 {
            bound_mass += gas.mass[i];
            Fate::BoundToHole
        } else {
            unbound_mass += gas.mass[i];
            Fate::Unbound
        };
        fate.push(f);
    }
    Ok(Debris {
        fate,
        energy,
        remnant_mass,
        bound_mass,
        unbound_mass,
        remnant: have_remnant.then_some((centre, velocity)),
        iterations,
        converged,
    })
}

/// The debris's mass per bin of specific orbital energy.
#[derive(Clone, Debug, PartialEq)]
pub struct EnergyHistogram {
    /// The bin edges E_0 < E_1 < … < E_K.
    pub edges: Vec<f64>,
    /// The mass in each bin [E_k, E_{k+1}) (K bins).
    pub mass: Vec<f64>,
    /// Debris mass below E_0.
    pub below: f64,
    /// Debris mass at or above E_K.
    pub above: f64,
}

impl EnergyHistogram {
    /// dM/dE of each bin: its mass over its width.
    pub fn dm_de(&self) -> Vec<f64> {
        self.mass
            .iter()
            .zip(self.edges.windows(2))
            .map(|(&m, e)| m / (e[1] - e[0]))
            .collect()
    }
}

/// Checks bin edges: at least 2, finite, strictly increasing; the error names `edges`.
fn check_edges(edges: &[f64]) -> Result<()> {
    if edges.len() < 2 {
        return Err(bad(
            "edges",
            format!("need at least 2 bin edges, got {}", edges.len()),
        ));
    }
    for (k, &e) in edges.iter().enumerate() {
        if !e.is_finite() {
            return Err(bad("edges", format!("edge {k} = {e} is not finite")));
        }
        if k > 0 && e <= edges[k - 1] {
            return Err(bad(
                "edges",
                format!(
                    "edge {k} = {e} does not increase (previous {})",
                    edges[k - 1]
                ),
            ));
        }
    }
    Ok(())
}

/// dM/dE of the debris (every gas particle outside the remnant, bound or not) over the bins
/// `edges` of specific orbital energy ε.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `edges` (fewer than 2, not finite, not strictly increasing);
/// [`Error::LengthMismatch`] when `debris` is not of `gas`.
pub fn energy_histogram(
    debris: &Debris,
    gas: &Particles,
    edges: &[f64],
) -> Result<EnergyHistogram> {
    check_edges(edges)?;
    for (what, len) in [
        ("debris fate", debris.fate.len()),
        ("debris energy", debris.energy.len()),
    ] {
        if len != gas.len() {
            return Err(Error::LengthMismatch {
                what,
                found: len,
                expected: gas.len(),
            });
        }
    }
    let k = edges.len() - 1;
    let mut hist = EnergyHistogram {
        edges: edges.to_vec(),
        mass: vec![0.0; k],
        below: 0.0,
        above: 0.0,
    };
    for i in 0..gas.len() {
        if debris.fate[i] == Fate::Remnant {
            continue;
        }
        let e = debris.energy[i];
        if e < edges[0] {
            hist.below += gas.mass[i];
        } else if e >= edges[k] {
            hist.above += gas.mass[i];
        } else {
            let b = edges.partition_point(|&x| x <= e) - 1;
            hist.mass[b] += gas.mass[i];
        }
    }
    Ok(hist)
}

/// The return time t(ε) = 2π G M_h (−2ε)^{−3/2} of debris of specific energy ε < 0 about a point
/// mass with G M_h = `gm` (∞ for ε ≥ 0).
pub fn return_time(energy: f64, gm: f64) -> f64 {
    if energy >= 0.0 {
        return f64::INFINITY;
    }
    2.0 * PI * gm * (-2.0 * energy).powf(-1.5)
}

/// The specific energy E(t) = −½ (2π G M_h / t)^{2/3} of the debris that returns at time `t`
/// (the inverse of [`return_time`]).
pub fn energy_at_return(t: f64, gm: f64) -> f64 {
    -0.5 * (2.0 * PI * gm / t).powf(2.0 / 3.0)
}

/// The fallback rate Ṁ(t) = (dM/dE) (2π G M_h)^{2/3} t^{−5/3} / 3 for a distribution `dm_de`
/// at the energy E(t) (module docs).
pub fn fallback_rate_at(dm_de: f64, t: f64, gm: f64) -> f64 {
    dm_de * (2.0 * PI * gm).powf(2.0 / 3.0) / 3.0 * t.powf(-5.0 / 3.0)
}

/// The fallback of one bound energy bin: its mass returns between `start` and `end`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FallbackBin {
    /// t(E_k), the return time of the bin's most bound edge.
    pub start: f64,
    /// t(E_{k+1}).
    pub end: f64,
    /// The bin's mass.
    pub mass: f64,
    /// The mean rate over the bin, mass / (end − start): the integral of Ṁ over [start, end]
    /// is the bin's mass exactly.
    pub rate: f64,
}

/// The fallback rate of `hist` about a point mass with G M_h = `gm`: one [`FallbackBin`] per bin
/// wholly bound (E_{k+1} < 0), in order of return.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `gm` (not finite and > 0).
pub fn fallback_rates(hist: &EnergyHistogram, gm: f64) -> Result<Vec<FallbackBin>> {
    if !(gm.is_finite() && gm > 0.0) {
        return Err(bad("gm", format!("G M_h = {gm}: must be finite and > 0")));
    }
    Ok(hist
        .edges
        .windows(2)
        .zip(&hist.mass)
        .filter(|(e, _)| e[1] < 0.0)
        .map(|(e, &mass)| {
            let (start, end) = (return_time(e[0], gm), return_time(e[1], gm));
            FallbackBin {
                start,
                end,
                mass,
                rate: mass / (end - start),
            }
        })
        .collect())
}

/// The header of `bound.csv` in a disruption run ([`bound_row`]).
pub const BOUND_HEADER: &str = "t,remnant,bound_to_point_mass,unbound";

/// The header of `debris.csv` ([`debris_table`]).
pub const DEBRIS_HEADER: &str = "side,e_low,e_high,mass,dm_de,t_start,t_end,fallback_rate";

/// The energy bins of `debris.csv`: [`DEBRIS_BINS`] / 2 on each side of ε = 0.
pub const DEBRIS_BINS: usize = 40;

/// [`classify`], or `None` when there is no gas and no core (everything accreted: nothing to
/// classify).
///
/// # Errors
/// Those of [`classify`].
pub fn classify_if_any(
    gas: &Particles,
    points: &PointMasses,
    options: &DebrisOptions,
) -> Result<Option<Debris>> {
    if gas.is_empty() && options.core.is_none() {
        return Ok(None);
    }
    classify(gas, points, options).map(Some)
}

/// The row of `bound.csv` of a disruption run at time `t`: t, the gas masses in the remnant,
/// bound to the point mass and unbound (`%.17g`; zeros for `None`, no gas left).
pub fn bound_row(t: f64, debris: Option<&Debris>) -> String {
    let (r, b, u) = debris.map_or((0.0, 0.0, 0.0), |d| {
        (d.remnant_mass, d.bound_mass, d.unbound_mass)
    });
    [t, r, b, u]
        .iter()
        .map(|&x| crate::io::text::format_g17(x + 0.0))
        .collect::<Vec<_>>()
        .join(",")
}

/// The text of `debris.csv`: [`DEBRIS_HEADER`], then one row per bin of specific orbital energy
/// of the debris (the gas outside the remnant) about the point mass with G M_h = `gm`, in order
/// of ε: [`DEBRIS_BINS`] equal bins over [−a, a), a = (1 + 10⁻⁹) max |ε| of the debris, so
/// that ε = 0 is an edge and every bin lies wholly on one side of it. Columns: `side` (`bound`
/// for ε < 0, `unbound`), the edges `e_low`, `e_high`, the bin's `mass` and `dm_de`, the return
/// times `t_start` = t(e_low) and `t_end` = t(e_high) after the periastron passage
/// ([`return_time`]; `inf` for ε ≥ 0) and `fallback_rate`, the bin's mass over
/// t_end − t_start (0 where t_end is infinite). With no debris, only the header.
///
/// # Errors
/// Those of [`energy_histogram`]; [`Error::InvalidParameter`] naming `gm` (not finite and > 0).
pub fn debris_table(debris: Option<&Debris>, gas: &Particles, gm: f64) -> Result<String> {
    if !(gm.is_finite() && gm > 0.0) {
        return Err(bad("gm", format!("G M_h = {gm}: must be finite and > 0")));
    }
    let g17 = crate::io::text::format_g17;
    let mut s = format!("{DEBRIS_HEADER}\n");
    let Some(debris) = debris else {
        return Ok(s);
    };
    let a = debris
        .fate
        .iter()
        .zip(&debris.energy)
        .filter(|(f, _)| **f != Fate::Remnant)
        .map(|(_, e)| e.abs())
        .fold(0.0, f64::max)
        * (1.0 + 1e-9);
    if !(a > 0.0 && a.is_finite()) {
        return Ok(s);
    }
    let half = DEBRIS_BINS / 2;
    let edges: Vec<f64> = (0..=DEBRIS_BINS)
        .map(|k| {
            if k == half {
                0.0
            } else {
                a * (k as f64 - half as f64) / half as f64
            }
        })
        .collect();
    let hist = energy_histogram(debris, gas, &edges)?;
    for ((e, &mass), dm_de) in hist.edges.windows(2).zip(&hist.mass).zip(hist.dm_de()) {
        let (start, end) = (return_time(e[0], gm), return_time(e[1], gm));
        let rate = if end.is_finite() {
            mass / (end - start)
        } else {
            0.0
        };
        let side = if e[1] <= 0.0 { "bound" } else { "unbound" };
        s.push_str(&format!(
            "{side},{},{},{},{},{},{},{}\n",
            g17(e[0] + 0.0),
            g17(e[1] + 0.0),
            g17(mass),
            g17(dm_de),
            g17(start),
            g17(end),
            g17(rate)
        ));
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A clump at rest 100 away from a point mass of 10⁴, a particle at rest far from
    /// everything, and one flying off faster than escape.
    fn scene() -> (Particles, PointMasses) {
        let n = 50;
        let mut gas = Particles::zeroed(n + 2);
        for i in 0..n {
            let t = i as f64 * 2.399_963;
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let s = (1.0 - z * z).sqrt();
            let r = 0.2 + 0.3 * (i % 5) as f64 / 5.0;
            gas.position[i] = [100.0 + r * s * t.cos(), r * s * t.sin(), r * z];
            gas.mass[i] = 1.0 / n as f64;
            gas.density[i] = 1.0 + (i == 7) as u8 as f64;
            gas.internal_energy[i] = 1e-3;
        }
        let (far, fast) = (n, n + 1);
        gas.position[far] = [-3000.0, 2000.0, 0.0];
        gas.mass[far] = 0.01;
        gas.position[fast] = [0.0, 150.0, 0.0];
        let escape = (2.0 * 1.0e4 / 150.0f64).sqrt();
        gas.velocity[fast] = [0.0, 1.5 * escape, 0.0];
        gas.mass[fast] = 0.02;
        gas.density[far] = 0.5;
        gas.density[fast] = 0.5;
        let mut pm = PointMasses::new();
        pm.push([0.0; 3], [0.0; 3], 1.0e4, 0.1);
        (gas, pm)
    }

    /// debris.csv of the scene: 40 bins, half on each side of ε = 0, holding the debris mass;
    /// bound.csv's row; no gas gives zeros and no debris only the header; a bad G M_h is named.
    #[test]
    fn the_tables_of_a_disruption_run() {
        let (gas, pm) = scene();
        let options = DebrisOptions {
            hole: 0,
            core: None,
            gravitational_constant: 1.0,
        };
        let d = classify_if_any(&gas, &pm, &options).unwrap().unwrap();
        let row = bound_row(2.5, Some(&d));
        let cols: Vec<f64> = row.split(',').map(|c| c.parse().unwrap()).collect();
        assert_eq!(
            cols,
            vec![2.5, d.remnant_mass, d.bound_mass, d.unbound_mass]
        );
        let text = debris_table(Some(&d), &gas, 1.0e4).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], DEBRIS_HEADER);
        assert_eq!(lines.len(), DEBRIS_BINS + 1);
        let (mut bound, mut unbound) = (0.0, 0.0);
        for (k, l) in lines[1..].iter().enumerate() {
            let c: Vec<&str> = l.split(',').collect();
            let m: f64 = c[3].parse().unwrap();
            if k < DEBRIS_BINS / 2 {
                assert_eq!(c[0], "bound");
                bound += m;
            } else {
                assert_eq!((c[0], c[5], c[7]), ("unbound", "inf", "0"));
                unbound += m;
            }
        }
        assert!((bound - d.bound_mass).abs() < 1e-15 && (unbound - d.unbound_mass).abs() < 1e-15);
        // Everything accreted: zeros; no debris: the header only.
        let empty = Particles::zeroed(0);
        assert!(classify_if_any(&empty, &pm, &options).unwrap().is_none());
        assert_eq!(bound_row(1.0, None), "1,0,0,0");
        assert_eq!(
            debris_table(None, &empty, 1.0).unwrap(),
            format!("{DEBRIS_HEADER}\n")
        );
        assert!(matches!(
            debris_table(Some(&d), &gas, f64::NAN),
            Err(Error::InvalidParameter { name, .. }) if name == "gm"
        ));
    }

    #[test]
    fn rest_far_away_is_bound_to_the_hole_and_faster_than_escape_is_unbound() {
        let (gas, pm) = scene();
        let options = DebrisOptions {
            hole: 0,
            core: None,
            gravitational_constant: 1.0,
        };
        let d = classify(&gas, &pm, &options).unwrap();
        let n = gas.len();
        assert!(d.converged);
        assert!(
            d.fate[..n - 2].iter().all(|&f| f == Fate::Remnant),
            "{:?}",
            d.fate
        );
        assert_eq!(d.fate[n - 2], Fate::BoundToHole);
        assert_eq!(d.fate[n - 1], Fate::Unbound);
        assert!((d.remnant_mass - 1.0).abs() < 1e-12);
        assert_eq!((d.bound_mass, d.unbound_mass), (0.01, 0.02));
        let (x, _) = d.remnant.unwrap();
        assert!((x[0] - 100.0).abs() < 0.1, "{x:?}");
        // The clump blown apart, each particle flying radially out of it far faster than its
        // escape speed (about 2): no remnant, and each particle bound to the hole or not by its
        // own ε = ½v² − 10⁴/100 (speed 5: bound; speed 20: unbound).
        let mut hot = gas.clone();
        for i in 0..n - 2 {
            let x = hot.position[i];
            let dir = [x[0] - 100.0, x[1], x[2]];
            let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            let speed = if i % 2 == 0 { 20.0 } else { 5.0 };
            hot.velocity[i] = dir.map(|c| speed * c / len);
        }
        let d = classify(&hot, &pm, &options).unwrap();
        assert!(
            d.remnant.is_none() && d.remnant_mass == 0.0,
            "{:?}",
            d.remnant
        );
        for i in 0..n - 2 {
            let want = if i % 2 == 0 {
                Fate::Unbound
            } else {
                Fate::BoundToHole
            };
            assert_eq!(d.fate[i], want, "particle {i}");
        }
        // A core point mass seeds the remnant instead of the densest particle.
        let mut with_core = pm.clone();
        with_core.push([100.0, 0.0, 0.0], [0.0; 3], 0.5, 0.2);
        let d = classify(
            &gas,
            &with_core,
            &DebrisOptions {
                core: Some(1),
                ..options
            },
        )
        .unwrap();
        assert!(d.fate[..n - 2].iter().all(|&f| f == Fate::Remnant));
        // Bad indices name the option.
        for (o, key) in [
            (DebrisOptions { hole: 3, ..options }, "hole"),
            (
                DebrisOptions {
                    core: Some(0),
                    ..options
                },
                "core",
            ),
            (
                DebrisOptions {
                    gravitational_constant: 0.0,
                    ..options
                },
                "gravitational_constant",
            ),
        ] {
            assert!(
                matches!(classify(&gas, &pm, &o), Err(Error::InvalidParameter { name, .. }) if name == key),
                "{key}"
            );
        }
        let mut cold = gas.clone();
        cold.density.fill(0.0);
        assert!(
            matches!(classify(&cold, &pm, &options), Err(Error::InvalidParameter { name, .. }) if name == "density")
        );
    }

    #[test]
    fn the_histogram_holds_the_debris_mass() {
        let (gas, pm) = scene();
        let options = DebrisOptions {
            hole: 0,
            core: None,
            gravitational_constant: 1.0,
        };
        let d = classify(&gas, &pm, &options).unwrap();
        let n = gas.len();
        let hist = energy_histogram(&d, &gas, &[-10.0, -1.0, 0.0, 100.0]).unwrap();
        // The far particle: ε = −10⁴/√(13·10⁶) ≈ −2.8 in bin 0; the fast one: ε = 1.25 · 10⁴/150 in bin 2.
        assert!((d.energy[n - 2] + 1.0e4 / 13.0e6f64.sqrt()).abs() < 1e-12);
        assert_eq!(hist.mass, vec![0.01, 0.0, 0.02]);
        assert_eq!((hist.below, hist.above), (0.0, 0.0));
        assert_eq!(hist.dm_de()[0], 0.01 / 9.0);
        for edges in [vec![0.0], vec![0.0, 0.0], vec![0.0, f64::NAN]] {
            assert!(
                matches!(energy_histogram(&d, &gas, &edges), Err(Error::InvalidParameter { name, .. }) if name == "edges")
            );
        }
    }

    /// A flat dM/dE gives Ṁ = A (2πGM)^{2/3} t^{−5/3} / 3: each bin's mean rate is that law's
    /// mean over the bin's return times, and the pointwise rate has slope −5/3.
    #[test]
    fn a_flat_distribution_falls_back_as_t_to_the_minus_five_thirds() {
        let gm = 2.5;
        let a = 0.7; // dM/dE
        let edges: Vec<f64> = (0..=40).map(|k| -2.0 + 0.05 * k as f64).collect();
        let hist = EnergyHistogram {
            mass: edges.windows(2).map(|e| a * (e[1] - e[0])).collect(),
            edges: edges.clone(),
            below: 0.0,
            above: 0.0,
        };
        let bins = fallback_rates(&hist, gm).unwrap();
        assert_eq!(bins.len(), 39); // the last bin reaches E = 0: t = ∞
        let c = (2.0 * PI * gm).powf(2.0 / 3.0);
        for b in &bins {
            // ∫ A c t^{−5/3}/3 dt = A c (t_a^{−2/3} − t_b^{−2/3}) / 2.
            let exact = a * c * (b.start.powf(-2.0 / 3.0) - b.end.powf(-2.0 / 3.0)) / 2.0;
            assert!((b.rate * (b.end - b.start) / exact - 1.0).abs() < 1e-12);
            let mid = (b.start * b.end).sqrt();
            let pointwise = fallback_rate_at(a, mid, gm);
            assert!(
                (b.rate / pointwise - 1.0).abs() < 0.1,
                "{} vs {pointwise}",
                b.rate
            );
        }
        for t in [0.5, 3.0, 40.0] {
            assert!(
                (fallback_rate_at(a, t, gm) / (a * c / 3.0 * t.powf(-5.0 / 3.0)) - 1.0).abs()
                    < 1e-14
            );
            let slope = (fallback_rate_at(a, 1.01 * t, gm) / fallback_rate_at(a, t, gm)).ln()
                / 1.01f64.ln();
            assert!((slope + 5.0 / 3.0).abs() < 1e-9);
            assert!((return_time(energy_at_return(t, gm), gm) / t - 1.0).abs() < 1e-13);
        }
        assert!(
            matches!(fallback_rates(&hist, 0.0), Err(Error::InvalidParameter { name, .. }) if name == "gm")
        );
    }
}
