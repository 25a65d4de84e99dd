//! The remnants of a collision, followed by their cores: which mass stays bound to each star's
//! core, which is ejected, how far apart the cores are, when they pass periastron and when (if
//! ever) they coalesce into one remnant. `starsph run` writes `bound.csv`, `remnants.csv` and
//! `events.csv` from here in every self-gravitating run (see docs/FORMATS.md).
//!
//! **Cores.** At the first snapshot of a run each star id's core is the densest
//! [`CORE_FRACTION`] of that star's particles (by SPH density). Particles keep their order through
//! a run, so the core is then followed by particle identity: at each later time its centre and
//! velocity are the mass-weighted means of the densest concentration of those particles (a
//! shrinking sphere, [`CORE_CENTRE_SHARE`], [`CORE_SHRINK`]) and its size their half-mass radius
//! about that centre. A star's core is where its potential well is as
//! long as the star survives, and it moves on the star's orbit even when the outer layers have
//! been stripped or mixed with the other star's; the centre of mass of all particles carrying a
//! star id does not (it is dragged by the stripped gas).
//!
//! **Bound mass** (Lombardi et al. 2006, ApJ 640, 441, §2.4, with the remnants centred on their
//! cores): a particle is ejected when ½|v − v_cm|² + φ + u > 0 in the frame of the total centre
//! of mass. The bound particles are shared between the remnants by iteration: each remnant k
//! starts with the bound particles of its own star; its well is the spherical potential φ_k of
//! its particles about its core's centre X_k (Binney & Tremaine 2008, eq. 2.28), and a particle's
//! energy with respect to it is e_k = ½|v − V_k|² + u + φ_k(|x − X_k|), V_k the core's velocity. A
//! particle goes to the remnant with the lowest e_k when that is negative and either its own
//! remnant does not bind it (e_own ≥ 0) or binds it less than [`SWITCH_FACTOR`] times as strongly
//! (e_k < SWITCH_FACTOR · e_own); otherwise it stays (when no remnant binds it, it is bound to the
//! system, to no core in particular, and counted with its own star). The wells are rebuilt and
//! this repeated until no particle changes hands.
//!
//! Lombardi et al. move every particle to the remnant with the lowest energy. That rule has an
//! unstable fixed point where two remnants' envelopes overlap, as they do between the passages of
//! a grazing collision: each particle that changes hands deepens the well that took it, and the
//! iteration hands the whole shared envelope, and then the other core, to one side (measured on
//! examples/collision at 800 particles per star, t = 5.75, cores 1.7 R apart: 0.006 and 1.926
//! bound; with the rule here 0.910 and 1.022). The margin leaves the envelope that both wells
//! hold about equally with its star, and still moves the gas that sits deep in the other star.
//!
//! **Mergers.** Two cores have coalesced when their separation d stays below
//! d_merge = [`MERGE_SEPARATION_FACTOR`] × (r_a + r_b) (r the cores' half-mass radii) for at least
//! [`MERGE_HOLD_PERIODS`] Kepler periods P = 2π √(d_merge³ / G(M_a + M_b)) of the two stars'
//! masses at that separation. A run cannot know the future, so this is how "stays below from then
//! on" is decided: a bound pair on an orbit that still leaves d_merge spends less than about one
//! such period inside it (the longest stay inside a sphere of radius d_merge is that of an orbit
//! whose apocentre just grazes it, of semimajor axis at most d_merge). In examples/collision the
//! cores' closest approach, 0.46 R at t ≈ 1.85, stays above d_merge (0.30 R then, the cores
//! squeezed); later d_merge ≈ 0.6 R and P ≈ 2 time units. Once merged, the pair stays
//! merged: their remnants are one, under the smaller id (the other then holds 0), and the merger
//! time reported is the time the separation went below d_merge for good. With more than two stars
//! the pairs are followed separately and merged pairs joined transitively.
//!
//! **Periastron passages** are the local minima of the core separation in time: a minimum counts
//! once the separation has risen above it by [`PERIASTRON_RISE`] of the larger of the minimum and
//! d_merge (so that the jitter of a few particles' motion is not a passage). [`RemnantTracker::observe`]
//! takes every step of a run (it costs O(core particles)); the snapshots alone give the same
//! detector a coarser series. Minima after a merger's start are not passages and are dropped.

use crate::error::{Error, Result};
use crate::io::text::format_g17 as g17;
use crate::math::{cross, distance2, Vec3};
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Share of each star's particles, the densest at the first snapshot, that make its core. A tenth
/// of an n = 1.5 polytrope's particles (equal masses) lie within about 0.2 R of its centre: deep in
/// the well, far from the layers that a grazing passage strips, and still a few hundred particles
/// at the resolutions of the examples, so that the core's centre is not noisy.
pub const CORE_FRACTION: f64 = 0.1;

/// Two cores may have coalesced when their separation is below this factor times the sum of their
/// half-mass radii: 1 is where the two cores' half-mass spheres start to overlap (their inner
/// halves interpenetrate). It is met briefly at a close periastron, which [`MERGE_HOLD_PERIODS`] sorts
/// out.
pub const MERGE_SEPARATION_FACTOR: f64 = 1.0;

/// How long the separation must stay below the merger threshold d_merge before the pair counts as
/// merged, in Kepler periods 2π √(d_merge³ / G(M_a + M_b)): an orbit that still leaves d_merge
/// stays inside it for less than about one such period (see the module docs).
pub const MERGE_HOLD_PERIODS: f64 = 1.0;

/// The shrinking sphere that finds a core's centre stops before fewer than this share of the core
/// particles are inside it: up to half the core may be stripped without moving the centre, and the
/// centre is still a mean over enough particles (half of a few hundred) not to be noisy.
pub const CORE_CENTRE_SHARE: f64 = 0.5;

/// Radius factor of each round of the shrinking sphere (Power et al. 2003 use 0.975 on haloes of
/// 10⁶ particles; a core of a few hundred needs fewer, coarser rounds).
pub const CORE_SHRINK: f64 = 0.9;

/// Hysteresis of the periastron detector: a minimum of the separation counts once the separation
/// has risen above it by this share of max(minimum, d_merge).
pub const PERIASTRON_RISE: f64 = 0.05;

/// A particle bound to its remnant (e < 0) changes to another only when that binds it this many
/// times more strongly: the particles deep in the other star's well go over, those of an envelope
/// that both wells hold about equally stay (see the module docs).
pub const SWITCH_FACTOR: f64 = 2.0;

/// Rounds of the iteration that shares the bound particles between the remnants (it stops as soon
/// as no particle changes hands, in a few rounds in practice).
const BOUND_ITERATIONS: usize = 50;

/// The state of one core at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CoreState {
    /// Mass of the core particles.
    pub mass: f64,
    /// Mass-weighted mean position of the core particles.
    pub centre: Vec3,
    /// Mass-weighted mean velocity of the core particles.
    pub velocity: Vec3,
    /// Half-mass radius of the core particles about `centre` (the mass-weighted median distance).
    pub radius: f64,
}

/// Mass, mass-weighted mean position and velocity of the particles `members` (radius left 0).
fn mean_state(p: &Particles, members: &[usize]) -> CoreState {
    let mut s = CoreState::default();
    for &i in members {
        s.mass += p.mass[i];
        for a in 0..3 {
            s.centre[a] += p.mass[i] * p.position[i][a];
            s.velocity[a] += p.mass[i] * p.velocity[i][a];
        }
    }
    if s.mass > 0.0 {
        s.centre = s.centre.map(|c| c / s.mass);
        s.velocity = s.velocity.map(|c| c / s.mass);
    }
    s
}

/// The state of the core made of the particles `members`: its centre and velocity by a shrinking
/// sphere (Power et al. 2003, MNRAS 338, 14, §2.3: the mean of the particles inside a sphere
/// about the last centre, the sphere shrunk by [`CORE_SHRINK`] each round), stopped before fewer
/// than [`CORE_CENTRE_SHARE`] of the members are inside, so that core particles stripped or
/// mixed into the other star do not drag the centre; its radius the mass-weighted half-mass
/// distance of all members from that centre; its mass that of all members.
fn core_state(p: &Particles, members: &[usize]) -> CoreState {
    let mut s = mean_state(p, members);
    if s.mass <= 0.0 {
        return s;
    }
    let keep = ((CORE_CENTRE_SHARE * members.len() as f64).ceil() as usize).max(1);
    let mut r2 = members
        .iter()
        .map(|&i| distance2(&p.position[i], &s.centre))
        .fold(0.0, f64::max);
    let mut inside: Vec<usize> = Vec::with_capacity(members.len());
    // At most ~100 rounds: the sphere shrinks geometrically, and it stops at `keep` particles.
    for _ in 0..200 {
        r2 *= CORE_SHRINK * CORE_SHRINK;
        inside.clear();
        inside.extend(
            members
                .iter()
                .copied()
                .filter(|&i| distance2(&p.position[i], &s.centre) <= r2),
        );
        if inside.len() < keep {
            break;
        }
        let m = mean_state(p, &inside);
        s.centre = m.centre;
        s.velocity = m.velocity;
    }
    let mut d: Vec<(f64, f64)> = members
        .iter()
        .map(|&i| (distance2(&p.position[i], &s.centre), p.mass[i]))
        .collect();
    d.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut enclosed = 0.0;
    for (r2, m) in d {
        enclosed += m;
        if enclosed >= 0.5 * s.mass {
            s.radius = r2.sqrt();
            break;
        }
    }
    s
}

/// The potential per unit G of a spherical mass distribution (Binney & Tremaine 2008, eq. 2.28):
/// φ(r)/G = −[M(<r)/r + Σ_{r_j ≥ r} m_j/r_j], from the distances r_j and masses m_j of its
/// particles about a centre, with distances floored at 10⁻⁶ of `scale` (the particle at the centre).
struct SphericalWell {
    /// Distances, ascending.
    radius: Vec<f64>,
    /// Mass inside radius[j] (j excluded; one longer: the total mass at the end).
    inner: Vec<f64>,
    /// Σ m/r from j outwards (one longer: 0 at the end).
    outer: Vec<f64>,
    floor: f64,
}

impl SphericalWell {
    /// The well of the particles (distance, mass); `None` when there are none.
    fn new(particles: impl Iterator<Item = (f64, f64)>, scale: f64) -> Option<SphericalWell> {
        let floor = (1e-6 * scale).max(1e-300);
        let mut d: Vec<(f64, f64)> = particles.map(|(r, m)| (r.max(floor), m)).collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut inner = Vec::with_capacity(d.len() + 1);
        let mut m = 0.0;
        for &(_, mj) in &d {
            inner.push(m);
            m += mj;
        }
        inner.push(m);
        let mut outer = vec![0.0; d.len() + 1];
        for j in (0..d.len()).rev() {
            outer[j] = outer[j + 1] + d[j].1 / d[j].0;
        }
        Some(SphericalWell {
            radius: d.iter().map(|x| x.0).collect(),
            inner,
            outer,
            floor,
        })
    }

    /// φ(r)/G.
    fn potential(&self, r: f64) -> f64 {
        let r = r.max(self.floor);
        // The first particle at r_j ≥ r.
        let j = self.radius.partition_point(|&rj| rj < r);
        -(self.inner[j] / r + self.outer[j])
    }
}

/// One periastron passage: a local minimum of a pair's core separation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Periastron {
    /// Time of the minimum.
    pub time: f64,
    /// The separation there.
    pub separation: f64,
}

/// Local minima of a time series, with hysteresis (see the module docs): `push` the samples in
/// time order; a minimum is reported once the series has risen above it by the hysteresis.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MinimumDetector {
    /// `None` until the first sample; then whether a minimum is being sought (the series has
    /// fallen from its last maximum by the hysteresis) and the extreme found so far (t, value).
    pub(crate) state: Option<(bool, f64, f64)>,
}

impl MinimumDetector {
    /// A detector that has seen nothing.
    pub fn new() -> MinimumDetector {
        MinimumDetector::default()
    }

    /// Takes the sample `value` at time `t`, with hysteresis `rise` × max(extreme, `floor`) on
    /// the turns; returns the minimum that this sample confirms, if any. A series that starts
    /// by rising has no minimum at its start (a minimum needs a fall before it).
    pub fn push(&mut self, t: f64, value: f64, rise: f64, floor: f64) -> Option<Periastron> {
        let Some((seeking_min, t_x, x)) = self.state else {
            self.state = Some((false, t, value));
            return None;
        };
        let band = rise * x.max(floor);
        if seeking_min {
            if value < x {
                self.state = Some((true, t, value));
            } else if value > x + band {
                self.state = Some((false, t, value));
                return Some(Periastron {
                    time: t_x,
                    separation: x,
                });
            }
        } else if value > x {
            self.state = Some((false, t, value));
        } else if value < x - band {
            self.state = Some((true, t, value));
        }
        None
    }
}

/// The merger state of two cores (a state machine over the observed times).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PairTrack {
    /// The two cores (indices into the tracker's cores, a < b).
    pub(crate) a: usize,
    pub(crate) b: usize,
    /// Since when the separation has been below the threshold, and the separation then.
    pub(crate) below_since: Option<(f64, f64)>,
    /// The merger (time, separation at that time), once confirmed.
    pub(crate) merger: Option<(f64, f64)>,
    pub(crate) detector: MinimumDetector,
    pub(crate) periastra: Vec<Periastron>,
    /// The last separation observed.
    pub(crate) separation: f64,
}

impl PairTrack {
    /// Takes separation `d` at time `t`, with threshold `d_merge` and hold time `hold`.
    fn observe(&mut self, t: f64, d: f64, d_merge: f64, hold: f64) {
        self.separation = d;
        if self.merger.is_some() {
            return;
        }
        if let Some(p) = self
            .detector
            .push(t, d, PERIASTRON_RISE, d_merge.max(f64::MIN_POSITIVE))
        {
            self.periastra.push(p);
        }
        if d < d_merge {
            let (since, d_since) = *self.below_since.get_or_insert((t, d));
            if t - since >= hold {
                self.merger = Some((since, d_since));
                // Minima inside the coalescing pair are not passages.
                self.periastra.retain(|p| p.time <= since);
            }
        } else {
            self.below_since = None;
        }
    }
}

/// What happened to one pair of cores: its periastron passages and its merger.
#[derive(Clone, Debug, PartialEq)]
pub struct PairEvents {
    /// The two star ids (smaller first).
    pub stars: (i32, i32),
    /// The periastron passages found so far, in time order.
    pub periastra: Vec<Periastron>,
    /// The merger time (when the separation went below the threshold for good) and the
    /// separation then, if the pair has merged.
    pub merger: Option<(f64, f64)>,
}

/// One remnant at one time.
#[derive(Clone, Debug, PartialEq)]
pub struct Remnant {
    /// The star id it is named after (for a merged remnant, the smallest id of its stars).
    pub id: i32,
    /// Bound mass (0 for a star absorbed by a merger into the remnant of a smaller id).
    pub mass: f64,
    /// Its core's centre and velocity (a merged remnant: all its cores' particles together; an
    /// absorbed star: its own core still).
    pub core: CoreState,
    /// Angular momentum of its bound particles about their centre of mass, in their centre of
    /// mass frame: Σ m (x − X) × (v − V) (0 for an absorbed star).
    pub spin: Vec3,
}

/// The core separation of one pair at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairSeparation {
    /// The two star ids.
    pub stars: (i32, i32),
    /// Distance between the two cores' centres.
    pub separation: f64,
    /// Whether the pair has merged by now.
    pub merged: bool,
}

/// The remnants and ejecta at one time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Remnants {
    /// One per star id (ascending).
    pub remnants: Vec<Remnant>,
    /// Unbound mass: ½|v − v_cm|² + φ + u > 0.
    pub ejected: f64,
    /// One per pair of star ids.
    pub pairs: Vec<PairSeparation>,
}

/// Follows the cores of the stars of a run (see the module docs).
/// Its whole state is kept in a run's checkpoint ([`crate::checkpoint`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RemnantTracker {
    pub(crate) gravitational_constant: f64,
    pub(crate) particles: usize,
    /// Star id, core particles and total mass of each star, ids ascending.
    pub(crate) stars: Vec<(i32, Vec<usize>, f64)>,
    pub(crate) pairs: Vec<PairTrack>,
    pub(crate) last_time: Option<f64>,
}

impl RemnantTracker {
    /// Picks the cores in `p` (the first snapshot): the densest [`CORE_FRACTION`] of each star id's
    /// particles (at least one; equal densities by index). `gravitational_constant` is G of the
    /// run.
    ///
    /// Errors: [`Error::InvalidParticle`] for a density or mass that is not finite and > 0 (a run
    /// has computed its densities before its first snapshot), [`Error::InvalidParameter`] for G
    /// not finite and > 0.
    pub fn new(p: &Particles, gravitational_constant: f64) -> Result<RemnantTracker> {
        if !(gravitational_constant.is_finite() && gravitational_constant > 0.0) {
            return Err(Error::InvalidParameter {
                name: "gravity.constant".into(),
                message: format!("must be finite and > 0, got {gravitational_constant}"),
            });
        }
        crate::error::check_lengths(
            p.len(),
            &[
                ("density", p.density.len()),
                ("star", p.star.len()),
                ("mass", p.mass.len()),
            ],
        )?;
        for i in 0..p.len() {
            for (field, v) in [("rho", p.density[i]), ("m", p.mass[i])] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Error::InvalidParticle {
                        index: i,
                        field,
                        value: v,
                        reason: "the cores of the remnants need a finite density and mass > 0",
                    });
                }
            }
        }
        let mut ids = p.star.clone();
        ids.sort_unstable();
        ids.dedup();
        let stars: Vec<(i32, Vec<usize>, f64)> = ids
            .iter()
            .map(|&id| {
                let mut members: Vec<usize> = (0..p.len()).filter(|&i| p.star[i] == id).collect();
                let mass = members.iter().map(|&i| p.mass[i]).fold(0.0, |a, m| a + m);
                // Densest first; equal densities in index order (the sort is stable).
                members.sort_by(|&i, &j| p.density[j].total_cmp(&p.density[i]));
                let keep = ((CORE_FRACTION * members.len() as f64).ceil() as usize)
                    .clamp(1, members.len());
                members.truncate(keep);
                members.sort_unstable();
                (id, members, mass)
            })
            .collect();
        let mut pairs = Vec::new();
        for a in 0..stars.len() {
            for b in a + 1..stars.len() {
                pairs.push(PairTrack {
                    a,
                    b,
                    below_since: None,
                    merger: None,
                    detector: MinimumDetector::new(),
                    periastra: Vec::new(),
                    separation: f64::NAN,
                });
            }
        }
        Ok(RemnantTracker {
            gravitational_constant,
            particles: p.len(),
            stars,
            pairs,
            last_time: None,
        })
    }

    /// The star ids, ascending.
    pub fn ids(&self) -> Vec<i32> {
        self.stars.iter().map(|s| s.0).collect()
    }

    /// Follows the removal of the particles `removed` (indices before it, ascending; gas absorbed
    /// by point masses): the core members among them are dropped, the others renumbered as the
    /// surviving particles keep their order, and the particle count lowered. A star's total mass
    /// is kept (its absorbed gas went into a point mass). Indices out of range are ignored.
    pub fn remove_particles(&mut self, removed: &[usize]) {
        if removed.is_empty() {
            return;
        }
        for star in &mut self.stars {
            star.1 = star
                .1
                .iter()
                .filter(|i| removed.binary_search(i).is_err())
                .map(|&i| i - removed.partition_point(|&r| r < i))
                .collect();
        }
        let gone = removed.iter().filter(|&&r| r < self.particles).count();
        self.particles -= gone;
    }

    /// The core particles of each star (indices, ascending), in the order of [`Self::ids`].
    pub fn core_members(&self) -> Vec<&[usize]> {
        self.stars.iter().map(|s| s.1.as_slice()).collect()
    }

    /// The cores' states in `p`, in the order of [`Self::ids`].
    ///
    /// Errors: [`Error::LengthMismatch`] when `p` has not as many particles as the first snapshot.
    pub fn cores(&self, p: &Particles) -> Result<Vec<CoreState>> {
        crate::error::check_lengths(
            self.particles,
            &[
                ("particles", p.len()),
                ("velocity", p.velocity.len()),
                ("mass", p.mass.len()),
            ],
        )?;
        Ok(self.stars.iter().map(|s| core_state(p, &s.1)).collect())
    }

    /// The merger threshold d_merge and hold time of pair `k` for the cores `c`.
    fn threshold(&self, k: usize, c: &[CoreState]) -> (f64, f64) {
        let (a, b) = (self.pairs[k].a, self.pairs[k].b);
        let d_merge = MERGE_SEPARATION_FACTOR * (c[a].radius + c[b].radius);
        // Kepler's third law for the two stars' masses at separation d_merge.
        let m = self.stars[a].2 + self.stars[b].2;
        let period = 2.0
            * std::f64::consts::PI
            * (d_merge.powi(3) / (self.gravitational_constant * m)).sqrt();
        (d_merge, MERGE_HOLD_PERIODS * period)
    }

    /// Takes the state `p` at time `t`: the core separations, the periastron detectors and the
    /// merger state machines. Times must increase; a time not after the last one is ignored (so
    /// that a snapshot may observe the step that reached it again).
    ///
    /// Errors as [`Self::cores`].
    pub fn observe(&mut self, p: &Particles, t: f64) -> Result<()> {
        if self.pairs.is_empty() {
            // One star: no separation to follow.
            return Ok(());
        }
        let c = self.cores(p)?;
        if self.last_time.is_some_and(|last| !(t > last)) {
            return Ok(());
        }
        self.last_time = Some(t);
        for k in 0..self.pairs.len() {
            let (d_merge, hold) = self.threshold(k, &c);
            let pair = &mut self.pairs[k];
            let d = distance2(&c[pair.a].centre, &c[pair.b].centre).sqrt();
            pair.observe(t, d, d_merge, hold);
        }
        Ok(())
    }

    /// For each star, the index of the star that names its remnant (the smallest index of the
    /// stars it has merged with, transitively).
    fn groups(&self) -> Vec<usize> {
        let mut lead: Vec<usize> = (0..self.stars.len()).collect();
        loop {
            let mut changed = false;
            for pair in self.pairs.iter().filter(|q| q.merger.is_some()) {
                let m = lead[pair.a].min(lead[pair.b]);
                for s in [pair.a, pair.b] {
                    if lead[s] != m {
                        lead[s] = m;
                        changed = true;
                    }
                }
            }
            if !changed {
                return lead;
            }
        }
    }

    /// The remnants in `p` (the state last observed; see the module docs): bound masses, centres,
    /// spins, ejected mass, and the pairs' separations and merger flags.
    ///
    /// Errors as [`Self::cores`], and [`Error::LengthMismatch`] for a particle field of the wrong
    /// length.
    pub fn remnants(&self, p: &Particles) -> Result<Remnants> {
        self.remnants_with_point_masses(p, &PointMasses::new())
    }

    /// [`remnants`](Self::remnants) of the gas `p` with the point masses `pm`: each point mass
    /// takes part as a particle with u = 0 (its mass, position, velocity and potential, which
    /// holds the gas's gravity and the other point masses'; it starts with the star of its tag,
    /// or the first), so that it is bound or ejected by the same energies, its mass counts in
    /// the remnant that binds it (or in the ejected mass) and in that remnant's well. The gas
    /// potentials hold the point masses' gravity already. The cores stay those of the gas.
    ///
    /// Errors as [`remnants`](Self::remnants).
    pub fn remnants_with_point_masses(&self, p: &Particles, pm: &PointMasses) -> Result<Remnants> {
        let cores = self.cores(p)?;
        let joined;
        let p = if pm.is_empty() {
            p
        } else {
            pm.check_lengths()?;
            let mut q = p.clone();
            for k in 0..pm.len() {
                q.position.push(pm.position[k]);
                q.velocity.push(pm.velocity[k]);
                q.acceleration.push(pm.acceleration[k]);
                q.mass.push(pm.mass[k]);
                q.smoothing_length.push(pm.softening[k]);
                q.density.push(0.0);
                q.internal_energy.push(0.0);
                q.internal_energy_rate.push(0.0);
                q.potential.push(pm.potential[k]);
                q.mean_molecular_weight.push(0.0);
                q.star.push(pm.star[k]);
                q.velocity_divergence.push(0.0);
                q.neighbour_count.push(0);
            }
            joined = q;
            &joined
        };
        let n = p.len();
        crate::error::check_lengths(
            n,
            &[
                ("position", p.position.len()),
                ("potential", p.potential.len()),
                ("internal_energy", p.internal_energy.len()),
                ("star", p.star.len()),
            ],
        )?;
        let mut out = Remnants::default();
        let lead = self.groups();
        let ns = self.stars.len();
        // Each group's core: the particles of all its stars' cores together.
        let group_core: Vec<CoreState> = (0..ns)
            .map(|k| {
                if lead[k] != k {
                    return cores[k];
                }
                let members: Vec<usize> = (0..ns)
                    .filter(|&s| lead[s] == k)
                    .flat_map(|s| self.stars[s].1.iter().copied())
                    .collect();
                core_state(p, &members)
            })
            .collect();
        let total = p.mass.iter().fold(0.0, |a, m| a + m);
        let mut v_cm = [0.0; 3];
        if total > 0.0 {
            for i in 0..n {
                for a in 0..3 {
                    v_cm[a] += p.mass[i] * p.velocity[i][a] / total;
                }
            }
        }
        let kinetic_and_internal = |i: usize, w: &Vec3| -> f64 {
            0.5 * distance2(&p.velocity[i], w) + p.internal_energy[i]
        };
        // Ejected: positive energy in the centre-of-mass frame (Lombardi et al. 2006, §2.4).
        let ids = self.ids();
        let mut owner: Vec<Option<usize>> = (0..n)
            .map(|i| {
                if kinetic_and_internal(i, &v_cm) + p.potential[i] > 0.0 {
                    None
                } else {
                    // Star ids do not change in a run; a stray one goes with the first star.
                    Some(lead[ids.binary_search(&p.star[i]).unwrap_or(0)])
                }
            })
            .collect();
        out.ejected = (0..n)
            .filter(|&i| owner[i].is_none())
            .map(|i| p.mass[i])
            .fold(0.0, |a, m| a + m);
        let groups: Vec<usize> = (0..ns).filter(|&k| lead[k] == k).collect();
        let g = self.gravitational_constant;
        for _ in 0..BOUND_ITERATIONS {
            // Each remnant's well: the spherical potential of its bound particles about its core.
            let wells: Vec<Option<SphericalWell>> = (0..ns)
                .map(|k| {
                    let c = &group_core[k];
                    let members = (0..n)
                        .filter(|&i| owner[i] == Some(k))
                        .map(|i| (distance2(&p.position[i], &c.centre).sqrt(), p.mass[i]));
                    SphericalWell::new(members, c.radius)
                })
                .collect();
            let mut changed = false;
            for i in 0..n {
                let Some(current) = owner[i] else { continue };
                // Two-body energy about remnant k's core (Lombardi et al. 2006, §2.4).
                let energy = |k: usize| -> Option<f64> {
                    let well = wells[k].as_ref()?;
                    let c = &group_core[k];
                    let d = distance2(&p.position[i], &c.centre).sqrt();
                    Some(kinetic_and_internal(i, &c.velocity) + g * well.potential(d))
                };
                // It goes to the remnant it is most bound to, if that binds it SWITCH_FACTOR
                // times more strongly than its own, or if its own does not bind it (see the docs).
                let own = energy(current).unwrap_or(f64::INFINITY);
                let bar = if own < 0.0 { SWITCH_FACTOR * own } else { 0.0 };
                let best = groups
                    .iter()
                    .filter_map(|&k| energy(k).map(|e| (e, k)))
                    .fold((bar, current), |b, x| if x.0 < b.0 { x } else { b });
                if best.1 != current {
                    owner[i] = Some(best.1);
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        for k in 0..ns {
            let members: Vec<usize> = (0..n).filter(|&i| owner[i] == Some(k)).collect();
            let bound = mean_state(p, &members);
            let mut spin = [0.0; 3];
            for &i in &members {
                let r = crate::math::sub(&p.position[i], &bound.centre);
                let v = crate::math::sub(&p.velocity[i], &bound.velocity);
                let l = cross(&r, &v);
                for a in 0..3 {
                    spin[a] += p.mass[i] * l[a];
                }
            }
            out.remnants.push(Remnant {
                id: self.stars[k].0,
                mass: bound.mass,
                core: group_core[k],
                spin,
            });
        }
        out.pairs = self
            .pairs
            .iter()
            .map(|q| PairSeparation {
                stars: (self.stars[q.a].0, self.stars[q.b].0),
                separation: distance2(&cores[q.a].centre, &cores[q.b].centre).sqrt(),
                merged: q.merger.is_some(),
            })
            .collect();
        Ok(out)
    }

    /// The periastron passages and mergers found so far, one entry per pair of stars.
    pub fn events(&self) -> Vec<PairEvents> {
        self.pairs
            .iter()
            .map(|q| PairEvents {
                stars: (self.stars[q.a].0, self.stars[q.b].0),
                periastra: q.periastra.clone(),
                merger: q.merger,
            })
            .collect()
    }

    /// The header of `remnants.csv`: `t`, then for each star id k
    /// `m_k,x_k,y_k,z_k,vx_k,vy_k,vz_k,rcore_k,lx_k,ly_k,lz_k`, then for each pair a < b
    /// `separation_a_b,merged_a_b` (none with a single star).
    pub fn remnants_header(&self) -> String {
        let mut h = vec!["t".to_string()];
        for id in self.ids() {
            for c in [
                "m", "x", "y", "z", "vx", "vy", "vz", "rcore", "lx", "ly", "lz",
            ] {
                h.push(format!("{c}_{id}"));
            }
        }
        for q in &self.pairs {
            let (a, b) = (self.stars[q.a].0, self.stars[q.b].0);
            h.push(format!("separation_{a}_{b}"));
            h.push(format!("merged_{a}_{b}"));
        }
        h.join(",")
    }

    /// The header of `bound.csv`: `t`, `bound_star<id>` for each star id, `ejected`.
    pub fn bound_header(&self) -> String {
        std::iter::once("t".to_string())
            .chain(self.ids().iter().map(|id| format!("bound_star{id}")))
            .chain(std::iter::once("ejected".to_string()))
            .collect::<Vec<_>>()
            .join(",")
    }
}

impl Remnants {
    /// The row of `remnants.csv` at time `t` (`%.17g`; merged flags 0 or 1).
    pub fn remnants_row(&self, t: f64) -> String {
        let mut row = vec![g17(t)];
        for r in &self.remnants {
            let c = &r.core;
            row.push(g17(r.mass));
            row.extend(c.centre.iter().chain(&c.velocity).map(|&v| g17(v)));
            row.push(g17(c.radius));
            row.extend(r.spin.iter().map(|&v| g17(v)));
        }
        for q in &self.pairs {
            row.push(g17(q.separation));
            row.push(u8::from(q.merged).to_string());
        }
        row.join(",")
    }

    /// The row of `bound.csv` at time `t`.
    pub fn bound_row(&self, t: f64) -> String {
        std::iter::once(g17(t))
            .chain(self.remnants.iter().map(|r| g17(r.mass)))
            .chain(std::iter::once(g17(self.ejected)))
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// Header of `events.csv`.
pub const EVENTS_HEADER: &str = "event,t,star_a,star_b,separation";

/// `events.csv`: a header, then a row `periastron,t,a,b,d` per passage and `merger,t,a,b,d` per
/// merged pair (its time and separation), in time order.
pub fn events_table(events: &[PairEvents]) -> String {
    let mut rows: Vec<(f64, String)> = Vec::new();
    for e in events {
        let (a, b) = e.stars;
        for p in &e.periastra {
            rows.push((
                p.time,
                format!("periastron,{},{a},{b},{}", g17(p.time), g17(p.separation)),
            ));
        }
        if let Some((t, d)) = e.merger {
            rows.push((t, format!("merger,{},{a},{b},{}", g17(t), g17(d))));
        }
    }
    rows.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut s = format!("{EVENTS_HEADER}\n");
    for (_, r) in rows {
        s.push_str(&r);
        s.push('\n');
    }
    s
}

/// The remnant outputs of a self-gravitating run: `bound.csv` and `remnants.csv` (a row per
/// snapshot, each flushed as it is written) and `events.csv` (rewritten, by
/// [`crate::io::atomic_write`], at every snapshot). In a disruption run (`debris` given),
/// `bound.csv` holds the classification of [`crate::disruption::classify`] instead
/// ([`crate::disruption::BOUND_HEADER`]).
pub struct RemnantFiles {
    tracker: RemnantTracker,
    debris: Option<crate::disruption::DebrisOptions>,
    bound: Table,
    table: Table,
    events: PathBuf,
    /// The text of `events.csv` as last written.
    events_text: String,
}

/// An append-only table of a run: its writer, its path and the bytes written into it so far.
struct Table {
    w: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    length: u64,
}

impl Table {
    fn line(&mut self, line: &str) -> Result<()> {
        writeln!(self.w, "{line}")
            .and_then(|_| self.w.flush())
            .map_err(|e| Error::io(&self.path, e))?;
        self.length += line.len() as u64 + 1;
        Ok(())
    }
}

/// The table `path` of an interrupted run opened to append at byte `length`, where its
/// checkpoint left it: the rows written after that are cut off.
///
/// # Errors
/// [`Error::Io`] when it cannot be opened or cut; [`Error::File`] when it holds fewer than
/// `length` bytes (it is not the table the checkpoint was made with).
pub(crate) fn reopen_table(path: &Path, length: u64) -> Result<std::fs::File> {
    let file = std::fs::File::options()
        .read(true)
        .write(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    let found = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if found < length {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: format!(
                "holds {found} bytes, fewer than the {length} it held at the checkpoint: it is                  not the table of the run the checkpoint belongs to (start the run again with                  `starsph run --overwrite`)"
            ),
        });
    }
    file.set_len(length).map_err(|e| Error::io(path, e))?;
    let mut file = file;
    std::io::Seek::seek(&mut file, std::io::SeekFrom::Start(length))
        .map_err(|e| Error::io(path, e))?;
    Ok(file)
}

impl RemnantFiles {
    /// Picks the cores in `p` (the run's first state; see [`RemnantTracker::new`]) and writes the
    /// headers into `out_dir`.
    ///
    /// Errors as [`RemnantTracker::new`], and [`Error::Io`] naming the file.
    pub fn create(
        out_dir: &Path,
        p: &Particles,
        gravitational_constant: f64,
    ) -> Result<RemnantFiles> {
        RemnantFiles::create_with_debris(out_dir, p, gravitational_constant, None)
    }

    /// [`create`](Self::create); with `debris`, `bound.csv` is that of a disruption run (the
    /// classification of [`crate::disruption::classify`] with these options).
    ///
    /// Errors as [`create`](Self::create).
    pub fn create_with_debris(
        out_dir: &Path,
        p: &Particles,
        gravitational_constant: f64,
        debris: Option<crate::disruption::DebrisOptions>,
    ) -> Result<RemnantFiles> {
        let tracker = RemnantTracker::new(p, gravitational_constant)?;
        let open = |name: &str, header: String| -> Result<Table> {
            let path = out_dir.join(name);
            let w = std::io::BufWriter::new(
                std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?,
            );
            let mut t = Table { w, path, length: 0 };
            t.line(&header)?;
            Ok(t)
        };
        let bound_header = match debris {
            Some(_) => crate::disruption::BOUND_HEADER.to_string(),
            None => tracker.bound_header(),
        };
        Ok(RemnantFiles {
            debris,
            bound: open("bound.csv", bound_header)?,
            table: open("remnants.csv", tracker.remnants_header())?,
            events: out_dir.join("events.csv"),
            events_text: String::new(),
            tracker,
        })
    }

    /// The files of an interrupted run in `out_dir` taken up again where its checkpoint left
    /// them: the tracker `tracker`, `bound.csv` and `remnants.csv` cut to `bound_length` and
    /// `remnants_length` bytes (see [`reopen_table`]) and `events.csv` rewritten as `events`;
    /// `debris` as in [`create_with_debris`](Self::create_with_debris).
    ///
    /// # Errors
    /// Those of [`reopen_table`] and [`crate::io::atomic_write`].
    pub(crate) fn resume(
        out_dir: &Path,
        tracker: RemnantTracker,
        bound_length: u64,
        remnants_length: u64,
        events: String,
        debris: Option<crate::disruption::DebrisOptions>,
    ) -> Result<RemnantFiles> {
        let open = |name: &str, length: u64| -> Result<Table> {
            let path = out_dir.join(name);
            let w = std::io::BufWriter::new(reopen_table(&path, length)?);
            Ok(Table { w, path, length })
        };
        let files = RemnantFiles {
            debris,
            bound: open("bound.csv", bound_length)?,
            table: open("remnants.csv", remnants_length)?,
            events: out_dir.join("events.csv"),
            events_text: events,
            tracker,
        };
        if !files.events_text.is_empty() {
            crate::io::atomic_write(&files.events, |w| w.write_all(files.events_text.as_bytes()))?;
        }
        Ok(files)
    }

    /// [`RemnantTracker::observe`] (every step of a run).
    pub fn observe(&mut self, p: &Particles, t: f64) -> Result<()> {
        self.tracker.observe(p, t)
    }

    /// A snapshot at time `t`: observes it, appends the rows of `bound.csv` and `remnants.csv`
    /// and rewrites `events.csv`.
    pub fn snapshot(&mut self, p: &Particles, t: f64) -> Result<()> {
        self.snapshot_with_point_masses(p, &PointMasses::new(), t)
    }

    /// [`snapshot`](Self::snapshot) with the point masses `pm`
    /// ([`RemnantTracker::remnants_with_point_masses`]).
    ///
    /// Errors as [`snapshot`](Self::snapshot).
    pub fn snapshot_with_point_masses(
        &mut self,
        p: &Particles,
        pm: &PointMasses,
        t: f64,
    ) -> Result<()> {
        self.tracker.observe(p, t)?;
        let r = self.tracker.remnants_with_point_masses(p, pm)?;
        let bound = match &self.debris {
            Some(o) => crate::disruption::bound_row(
                t,
                crate::disruption::classify_if_any(p, pm, o)?.as_ref(),
            ),
            None => r.bound_row(t),
        };
        self.bound.line(&bound)?;
        self.table.line(&r.remnants_row(t))?;
        self.events_text = events_table(&self.tracker.events());
        crate::io::atomic_write(&self.events, |w| w.write_all(self.events_text.as_bytes()))
    }

    /// The tracker.
    pub fn tracker(&self) -> &RemnantTracker {
        &self.tracker
    }

    /// [`RemnantTracker::remove_particles`] on the tracker.
    pub fn remove_particles(&mut self, removed: &[usize]) {
        self.tracker.remove_particles(removed);
    }

    /// The bytes written into `bound.csv` and `remnants.csv` so far, and the text of
    /// `events.csv` as last written: what a checkpoint records of these files.
    pub(crate) fn written(&self) -> (u64, u64, &str) {
        (self.bound.length, self.table.length, &self.events_text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gravity::{DirectSum, GravitySolver};

    /// A Plummer sphere of `n` particles, mass `m`, scale radius `a`, star id `id`, centred at
    /// `centre` and moving at `velocity`, in virial equilibrium only as far as its u goes (the
    /// particles are at rest in its frame), with its analytic density.
    fn clump(
        n: usize,
        m: f64,
        a: f64,
        id: i32,
        centre: Vec3,
        velocity: Vec3,
        seed: u64,
    ) -> Particles {
        let mut p = crate::setup::clustered::plummer(n, a, 5.0, m, seed).unwrap();
        for i in 0..n {
            let r2 = crate::math::norm2(&p.position[i]);
            // Plummer (1911): ρ = 3M/(4πa³) (1 + r²/a²)^(−5/2).
            p.density[i] = 3.0 * m / (4.0 * std::f64::consts::PI * a.powi(3))
                * (1.0 + r2 / (a * a)).powf(-2.5);
            for k in 0..3 {
                p.position[i][k] += centre[k];
            }
            p.velocity[i] = velocity;
            p.star[i] = id;
            p.smoothing_length[i] = 0.02 * a;
        }
        p
    }

    fn join(a: &Particles, b: &Particles) -> Particles {
        let mut p = a.clone();
        p.position.extend(&b.position);
        p.velocity.extend(&b.velocity);
        p.acceleration.extend(&b.acceleration);
        p.mass.extend(&b.mass);
        p.smoothing_length.extend(&b.smoothing_length);
        p.density.extend(&b.density);
        p.internal_energy.extend(&b.internal_energy);
        p.internal_energy_rate.extend(&b.internal_energy_rate);
        p.potential.extend(&b.potential);
        p.mean_molecular_weight.extend(&b.mean_molecular_weight);
        p.star.extend(&b.star);
        p.velocity_divergence.extend(&b.velocity_divergence);
        p.neighbour_count.extend(&b.neighbour_count);
        p
    }

    /// Fills in the potentials (direct sum, G = 1).
    fn with_potential(mut p: Particles) -> Particles {
        let mut acc = vec![[0.0; 3]; p.len()];
        DirectSum::default()
            .accelerations(
                &p.position,
                &p.mass,
                &p.smoothing_length,
                &mut acc,
                &mut p.potential,
            )
            .unwrap();
        p
    }

    #[test]
    fn cores_are_the_densest_tenth_of_each_star() {
        let p = join(
            &clump(400, 1.0, 0.1, 1, [-1.0, 0.0, 0.0], [0.0; 3], 1),
            &clump(200, 0.5, 0.1, 2, [1.0, 0.0, 0.0], [0.0; 3], 2),
        );
        let t = RemnantTracker::new(&p, 1.0).unwrap();
        assert_eq!(t.ids(), vec![1, 2]);
        let members = t.core_members();
        assert_eq!((members[0].len(), members[1].len()), (40, 20));
        for (k, m) in members.iter().enumerate() {
            let rho_min = m
                .iter()
                .map(|&i| p.density[i])
                .fold(f64::INFINITY, f64::min);
            let outside_max = (0..p.len())
                .filter(|i| p.star[*i] == k as i32 + 1 && !m.contains(i))
                .map(|i| p.density[i])
                .fold(0.0, f64::max);
            assert!(
                rho_min >= outside_max,
                "star {}: {rho_min} < {outside_max}",
                k + 1
            );
        }
        // The cores' centres are the clumps' centres to within the core radius / √N_core.
        let c = t.cores(&p).unwrap();
        for (s, x0) in c.iter().zip([-1.0, 1.0]) {
            assert!(
                (s.centre[0] - x0).abs() < 2.0 * s.radius / (20f64).sqrt(),
                "{s:?}"
            );
            // The inner tenth of a Plummer sphere lies within r = a·(0.1^(−2/3) − 1)^(−1/2) = 0.52a,
            // where the density is nearly flat: half its mass within 0.52a/2^(1/3) = 0.41a, to the
            // sampling noise of 20–40 particles (the 20 innermost of star 2 reach 0.6a).
            assert!(s.radius > 0.3 * 0.1 && s.radius < 0.6 * 0.1, "{s:?}");
        }
        let mut bad = p.clone();
        bad.density[7] = 0.0;
        assert!(matches!(
            RemnantTracker::new(&bad, 1.0),
            Err(Error::InvalidParticle {
                index: 7,
                field: "rho",
                ..
            })
        ));
    }

    #[test]
    fn two_separate_clumps_are_two_remnants_not_merged() {
        // Two self-bound Plummer spheres (masses 1 and 0.6), 2 apart, approaching slowly.
        let p = with_potential(join(
            &clump(500, 1.0, 0.1, 1, [-0.75, 0.0, 0.0], [0.05, 0.0, 0.0], 3),
            &clump(
                300,
                0.6,
                0.1,
                2,
                [1.25, 0.0, 0.0],
                [-0.05 / 0.6, 0.0, 0.0],
                4,
            ),
        ));
        let mut t = RemnantTracker::new(&p, 1.0).unwrap();
        for k in 0..5 {
            t.observe(&p, k as f64).unwrap();
        }
        let r = t.remnants(&p).unwrap();
        println!("{r:?}");
        assert_eq!(r.remnants.len(), 2);
        assert!((r.remnants[0].mass - 1.0).abs() < 1e-9, "{r:?}");
        assert!((r.remnants[1].mass - 0.6).abs() < 1e-9, "{r:?}");
        assert!(
            r.ejected == 0.0 && r.ejected.is_sign_positive(),
            "0, not −0 in bound.csv"
        );
        assert_eq!(r.pairs.len(), 1);
        let q = r.pairs[0];
        assert!(!q.merged && (q.separation - 2.0).abs() < 0.05, "{q:?}");
        assert!((r.remnants[0].core.centre[0] + 0.75).abs() < 0.02);
        // At rest in their frames: no spin to round-off.
        for rem in &r.remnants {
            assert!(crate::math::norm(&rem.spin) < 1e-12, "{rem:?}");
        }
        assert!(t.events()[0].merger.is_none() && t.events()[0].periastra.is_empty());
        let header = t.remnants_header();
        assert_eq!(header.split(',').count(), 1 + 2 * 11 + 2);
        assert!(
            header.ends_with(",lz_2,separation_1_2,merged_1_2"),
            "{header}"
        );
        assert_eq!(
            r.remnants_row(4.0).split(',').count(),
            header.split(',').count()
        );
        assert_eq!(t.bound_header(), "t,bound_star1,bound_star2,ejected");
    }

    #[test]
    fn transferred_gas_goes_over_and_overlapping_envelopes_stay() {
        // Ten particles of star 2 (u = 0.05) sitting in the centre of clump 1, moving with it:
        // clump 1 binds them far more strongly (φ₁ ≈ −1/a = −10 against φ₂ ≈ −0.3 two apart).
        let mut p = join(
            &clump(500, 1.0, 0.1, 1, [-0.75, 0.0, 0.0], [0.05, 0.0, 0.0], 3),
            &clump(
                300,
                0.6,
                0.1,
                2,
                [1.25, 0.0, 0.0],
                [-0.05 / 0.6, 0.0, 0.0],
                4,
            ),
        );
        let mass2 = p.mass[500];
        for k in 0..10 {
            let i = 500 + 30 * k;
            p.position[i] = [-0.75 + 0.01 * k as f64, 0.005, 0.0];
            p.velocity[i] = [0.05, 0.0, 0.0];
            p.internal_energy[i] = 0.05;
        }
        let p = with_potential(p);
        let t = RemnantTracker::new(&p, 1.0).unwrap();
        let r = t.remnants(&p).unwrap();
        assert!(
            (r.remnants[0].mass - (1.0 + 10.0 * mass2)).abs() < 1e-9,
            "{r:?}"
        );
        assert!(
            (r.remnants[1].mass - (0.6 - 10.0 * mass2)).abs() < 1e-9,
            "{r:?}"
        );
        // Two equal clumps of scale radius 0.3 whose centres are 0.9 apart: their envelopes
        // overlap, and neither well takes the other's: each keeps its own mass to 10 % (the
        // lowest-energy rule alone, SWITCH_FACTOR = 1, drifts to 0.898 and 1.102 here).
        let p = with_potential(join(
            &clump(500, 1.0, 0.3, 1, [-0.45, 0.0, 0.0], [0.0; 3], 8),
            &clump(500, 1.0, 0.3, 2, [0.45, 0.0, 0.0], [0.0; 3], 9),
        ));
        let t = RemnantTracker::new(&p, 1.0).unwrap();
        let r = t.remnants(&p).unwrap();
        println!(
            "overlapping: {:?}",
            r.remnants.iter().map(|x| x.mass).collect::<Vec<_>>()
        );
        for rem in &r.remnants {
            assert!((rem.mass - 1.0).abs() < 0.1, "{r:?}");
        }
        assert!((r.remnants[0].mass + r.remnants[1].mass + r.ejected - 2.0).abs() < 1e-9);
    }

    #[test]
    fn concentric_clumps_merge_after_the_hold_time() {
        let p = with_potential(join(
            &clump(500, 1.0, 0.1, 1, [0.0; 3], [0.0; 3], 5),
            &clump(500, 1.0, 0.1, 2, [0.0; 3], [0.0; 3], 6),
        ));
        let mut t = RemnantTracker::new(&p, 1.0).unwrap();
        let c = t.cores(&p).unwrap();
        let d_merge = MERGE_SEPARATION_FACTOR * (c[0].radius + c[1].radius);
        let hold = MERGE_HOLD_PERIODS * 2.0 * std::f64::consts::PI * (d_merge.powi(3) / 2.0).sqrt();
        // Snapshots every hold/2.5: merged at the third one (t = 1.2 hold ≥ hold), not before.
        let dt = hold / 2.5;
        for k in 0..6 {
            let time = 3.0 + k as f64 * dt;
            t.observe(&p, time).unwrap();
            let r = t.remnants(&p).unwrap();
            let merged = r.pairs[0].merged;
            assert_eq!(merged, k >= 3, "snapshot {k} at t = {time}: {r:?}");
            if merged {
                assert!((r.remnants[0].mass - 2.0).abs() < 1e-9 && r.remnants[1].mass == 0.0);
                assert!(crate::math::norm(&r.remnants[0].core.centre) < 0.02);
            } else {
                assert!((r.remnants[0].mass + r.remnants[1].mass - 2.0).abs() < 1e-9);
            }
        }
        let e = t.events();
        assert_eq!(
            e[0].merger.map(|m| m.0),
            Some(3.0),
            "merged since the first snapshot"
        );
        let table = events_table(&e);
        assert_eq!(table.lines().count(), 2, "{table}");
        assert!(
            table.lines().nth(1).unwrap().starts_with("merger,3,1,2,"),
            "{table}"
        );
    }

    #[test]
    fn a_fast_shell_is_ejected() {
        // A bound clump of mass 1 and a shell of 100 particles (mass 0.1 in all) at r = 0.5
        // flying outwards at 5 (escape speed √(2·1.1/0.5) = 2.1); u = 0 on the shell.
        let mut p = clump(500, 1.0, 0.1, 1, [0.0; 3], [0.0; 3], 7);
        let mut shell = Particles::zeroed(100);
        for i in 0..100 {
            // Fibonacci points on the sphere.
            let z = 1.0 - (2 * i + 1) as f64 / 100.0;
            let s = (1.0 - z * z).sqrt();
            let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let n = [s * phi.cos(), s * phi.sin(), z];
            shell.position[i] = n.map(|c| 0.5 * c);
            shell.velocity[i] = n.map(|c| 5.0 * c);
            shell.mass[i] = 0.001;
            shell.density[i] = 1e-3;
            shell.smoothing_length[i] = 0.002;
            shell.star[i] = 1;
        }
        p = with_potential(join(&p, &shell));
        let mut t = RemnantTracker::new(&p, 1.0).unwrap();
        t.observe(&p, 0.0).unwrap();
        let r = t.remnants(&p).unwrap();
        assert!((r.ejected - 0.1).abs() < 1e-9, "{r:?}");
        assert!((r.remnants[0].mass - 1.0).abs() < 1e-9, "{r:?}");
        assert!(r.pairs.is_empty());
        let header = t.remnants_header();
        assert!(
            !header.contains("separation"),
            "one star: no pair columns: {header}"
        );
        assert_eq!(r.remnants_row(0.0).split(',').count(), 12);
        assert_eq!(r.bound_row(0.0).split(',').count(), 3);
    }

    #[test]
    fn periastra_are_the_minima_of_the_separation() {
        // A bound pair: separation 1 + 0.8 cos(2π t / 3) (minima 0.2 at t = 1.5, 4.5, 7.5), with
        // a jitter of ±0.2 % that must not count, sampled every 0.01 to t = 9; then it settles at
        // 0.01 (merged: no passages after the merger starts).
        let mut det = MinimumDetector::new();
        let mut minima = Vec::new();
        for k in 0..=900 {
            let t = k as f64 * 0.01;
            let jitter = if k % 2 == 0 { 0.002 } else { -0.002 };
            let d = 1.0 + 0.8 * (2.0 * std::f64::consts::PI * t / 3.0).cos() + jitter;
            if let Some(m) = det.push(t, d, PERIASTRON_RISE, 0.0) {
                minima.push(m);
            }
        }
        let times: Vec<f64> = minima.iter().map(|m| m.time).collect();
        assert_eq!(times.len(), 3, "{minima:?}");
        for (t, t0) in times.iter().zip([1.5, 4.5, 7.5]) {
            assert!((t - t0).abs() <= 0.1, "{times:?}");
        }
        for m in &minima {
            assert!((m.separation - 0.2).abs() < 0.01, "{m:?}");
        }
        // A series that starts by rising has no minimum at its start.
        let mut det = MinimumDetector::new();
        let found: Vec<_> = (0..100)
            .filter_map(|k| det.push(k as f64, 1.0 + k as f64, PERIASTRON_RISE, 0.0))
            .collect();
        assert!(found.is_empty());
        // Through the pair state machine: passages kept, the dip of the final plunge dropped.
        let mut pair = PairTrack {
            a: 0,
            b: 1,
            below_since: None,
            merger: None,
            detector: MinimumDetector::new(),
            periastra: Vec::new(),
            separation: f64::NAN,
        };
        for k in 0..=1200 {
            let t = k as f64 * 0.01;
            let d = if t < 9.0 {
                1.0 + 0.8 * (2.0 * std::f64::consts::PI * t / 3.0).cos()
            } else {
                // Falls in and wobbles inside the threshold 0.1.
                0.05 + 0.02 * (20.0 * t).sin()
            };
            pair.observe(t, d, 0.1, 0.5);
        }
        let merger = pair.merger.expect("merged");
        assert!((merger.0 - 9.0).abs() < 0.011, "{merger:?}");
        let times: Vec<f64> = pair.periastra.iter().map(|m| m.time).collect();
        assert_eq!(times.len(), 3, "{times:?}");
    }
}
