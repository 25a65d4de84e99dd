//! Stars: a spherical profile (polytrope, text table or MESA model) and SPH particles placed on it.
//!
//! | item | what it does |
//! |---|---|
//! | [`LaneEmden`] | θ(ξ) of a polytrope of index 0 < n < 5, its zero ξ₁ and constants |
//! | [`StellarProfile`] | ρ(r), P(r), m(r) in code units; r(m), A(r) = P/ρ^γ, u(r); homologous scaling |
//! | [`read_table`] / [`read_mesa`] | tabulated profiles: plain text (`# r rho P`) or MESA `profile*.data` |
//! | [`hcp_sphere`] | the sites of a hexagonal close-packed lattice inside a sphere, ≈ N of them |
//! | [`place_star`] | particles on the profile: [`PlacementMode::Stretch`] or [`PlacementMode::EqualSpacing`] |
//! | [`check_star`] | the check before a run: finite values, no coincident particles, mass and radius |
//! | [`set_smoothing_lengths`] | exact h for N_N neighbours ([`crate::smoothing`]) |
//! | [`StarSpec`] | the serde description of a star (`[initial] kind = "star"`), validated key by key |
//! | [`CompositePolytrope`] | a giant-like test profile: a polytropic core, a density jump, a polytropic envelope |
//! | [`soften_core`] | a point mass and a softened gas core in hydrostatic equilibrium with it, in place of the profile's centre |
//!
//! ## Placement
//! Both modes start from an hcp lattice (StarSmasher's choice: Gaburov, Lombardi & Portegies Zwart
//! 2010, MNRAS 402, 105, §2; Lombardi et al. 2006, ApJ 640, 441, §2.1) cut to a sphere.
//! - **stretch** (equal masses M/N, as Phantom's `set_star`, Price et al. 2018, PASA 35, e031,
//!   §3.2.2): the lattice fills the uniform sphere of radius R, and a site at radius r_u moves
//!   radially to the r with m(r)/M = (r_u/R)³, so the number density follows ρ.
//! - **equal spacing** (StarSmasher's default, Lombardi et al. 2006, §2.1): the lattice sites keep
//!   their positions and each carries a mass m_i ∝ ρ(r_i), normalised so that Σ m_i = M.
//!
//! In both, u_i = P(r_i)/((γ − 1) ρ(r_i)), velocities zero, `star` = the given id; h, ρ and the
//! other fields are zero (h from [`set_smoothing_lengths`] or the run's own solve).
//!
//! The lattice spacing is chosen by bisection so that the number of sites inside R is as close to
//! the requested N as the lattice allows; the actual N is `particles.len()`.

pub mod composite;
pub mod lane_emden;
pub mod profile;
pub mod read;
pub mod softened_core;
pub mod units;

pub use composite::CompositePolytrope;
pub use lane_emden::LaneEmden;
pub use profile::{Polytrope, StellarProfile};
pub use read::{read_mesa, read_table};
pub use softened_core::{soften_core, CoreSize, PointCore, SoftenedCore};

use crate::math::{norm, norm2};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::Deserialize;

use super::check_particle_count;
use super::lattice::LatticeKind;
use super::{Demand, SetUp};
use crate::error::{Error, Result};
use crate::kernel::{Kernel, M4};
use crate::math::Vec3;
use crate::params::{EosSection, RunParameters};
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use crate::smoothing::check_neighbour_number;
use crate::smoothing::exact_smoothing_lengths;
use crate::tree::Tree;

/// The ratio of specific heats used when none is given: 5/3, a monatomic ideal gas.
pub const DEFAULT_GAMMA: f64 = 5.0 / 3.0;

/// How particles sample the profile (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlacementMode {
    /// Equal masses; a uniform hcp sphere stretched radially so that m(r)/M = (r_u/R)³.
    #[default]
    Stretch,
    /// An hcp lattice of uniform spacing with masses m_i ∝ ρ(r_i).
    EqualSpacing,
}

impl PlacementMode {
    /// The name on the command line and in parameter files: `stretch`, `equal-spacing`.
    pub fn name(self) -> &'static str {
        match self {
            PlacementMode::Stretch => "stretch",
            PlacementMode::EqualSpacing => "equal-spacing",
        }
    }
}

impl fmt::Display for PlacementMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PlacementMode {
    type Err = Error;

    /// Parses `stretch` or `equal-spacing` (any case; `equal_spacing` too).
    fn from_str(s: &str) -> Result<Self> {
        let t = s.trim().replace('_', "-");
        [PlacementMode::Stretch, PlacementMode::EqualSpacing]
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(&t))
            .ok_or_else(|| Error::InvalidParameter {
                name: "mode".into(),
                message: format!("unknown placement mode '{s}'; choose stretch or equal-spacing"),
            })
    }
}

/// What [`place_star`] makes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlacementOptions {
    /// Requested particle count N (the lattice gives the nearest count it can).
    pub particles: usize,
    /// Stretch or equal spacing.
    pub mode: PlacementMode,
    /// Ratio of specific heats γ of u = P/((γ − 1)ρ).
    pub gamma: f64,
    /// The value of the particles' `star` field.
    pub star_id: i32,
}

impl PlacementOptions {
    /// `particles` particles, stretch mode, γ = 5/3, star id 1.
    pub fn new(particles: usize) -> Self {
        PlacementOptions {
            particles,
            mode: PlacementMode::Stretch,
            gamma: DEFAULT_GAMMA,
            star_id: 1,
        }
    }
}

/// Particles placed on a profile, with what [`check_star`] needs to know about the lattice.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedStar {
    /// The particles, centred on the origin.
    pub particles: Particles,
    /// Nearest-neighbour distance a of the hcp lattice (of the uniform sphere, before any stretch).
    pub spacing: f64,
    /// How far inside R the outermost particle may lie: √2 a for equal spacing (the hcp lattice
    /// leaves no hole wider than a/√2), R − r(M ((R − √2 a)/R)³) for stretch.
    pub outer_tolerance: f64,
}

/// The most sites [`hcp_sphere`] counts for a target of `n_target`: 4 N + 64. A spacing whose
/// sphere holds more is not counted to the end (the count stops there), so that no step of the
/// search costs more than a few times the sites asked for.
fn hcp_count_cap(n_target: usize) -> usize {
    n_target.saturating_mul(4).saturating_add(64)
}

/// Calls `f` for every site of the hcp lattice of nearest-neighbour distance `spacing` strictly
/// inside the sphere of radius `radius` about the origin, until `f` returns `false`. The lattice
/// is the orthorhombic hcp cell of [`LatticeKind::Hcp`] tiled symmetrically about the origin (no
/// site on the origin).
fn for_each_hcp_site(spacing: f64, radius: f64, mut f: impl FnMut(Vec3) -> bool) {
    let aspect = LatticeKind::Hcp.cell_aspect();
    let edge: Vec3 = std::array::from_fn(|k| aspect[k] * spacing);
    // An even number of cells per axis, at least one cell beyond the sphere on each side (the
    // float-to-integer cast saturates; `f` stops the sweep long before such a count is reached).
    let cells: [usize; 3] = std::array::from_fn(|k| {
        ((radius / edge[k]).ceil() as usize)
            .saturating_add(1)
            .saturating_mul(2)
    });
    let lo: Vec3 = std::array::from_fn(|k| -0.5 * cells[k] as f64 * edge[k]);
    let r2_max = radius * radius;
    for iz in 0..cells[2] {
        for iy in 0..cells[1] {
            for ix in 0..cells[0] {
                let index = [ix as f64, iy as f64, iz as f64];
                for site in LatticeKind::Hcp.basis() {
                    let p: Vec3 = std::array::from_fn(|k| lo[k] + (index[k] + site[k]) * edge[k]);
                    if norm2(&p) < r2_max && !f(p) {
                        return;
                    }
                }
            }
        }
    }
}

/// The sites of an hcp lattice strictly inside the sphere of radius `radius` about the origin,
/// with the spacing (nearest-neighbour distance, returned second) whose site count is nearest to
/// `n_target`: starting from a = (√2 V/N)^{1/3} (hcp number density √2/a³), a bracket of at most
/// 20 steps either side and a bisection on a of at most 60 steps, stopping early on an exact hit.
/// Each count stops at 4 N + 64 sites, so the whole search costs a bounded multiple of N.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `particles` (0, too many to store, or no spacing found with
/// fewer than 4 N + 64 sites) or `radius` (not finite and > 0); [`Error::Budget`] naming
/// `particles` when they do not fit the process-wide memory budget
/// ([`crate::budget::MemoryBudget::process`]). Both are checked before any site is counted.
pub fn hcp_sphere(n_target: usize, radius: f64) -> Result<(Vec<Vec3>, f64)> {
    if n_target == 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "need at least one particle".into(),
        });
    }
    check_particle_count(n_target, "particles")?;
    profile::check_positive("radius", radius)?;
    let cap = hcp_count_cap(n_target);
    let count = |a: f64| {
        let mut c = 0usize;
        for_each_hcp_site(a, radius, |_| {
            c += 1;
            c < cap
        });
        c
    };
    let volume = 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
    let a0 = (std::f64::consts::SQRT_2 * volume / n_target as f64).cbrt();
    let mut best = (usize::MAX, a0);
    let consider = |best: &mut (usize, f64), a: f64, c: usize| {
        let miss = c.abs_diff(n_target);
        if miss < best.0 {
            *best = (miss, a);
        }
    };
    // Bracket: count(lo) ≥ N > count(hi) (the count falls as a grows).
    let (mut lo, mut hi) = (0.9 * a0, 1.1 * a0);
    let mut c_lo = count(lo);
    consider(&mut best, lo, c_lo);
    for _ in 0..20 {
        if c_lo >= n_target {
            break;
        }
        lo *= 0.9;
        c_lo = count(lo);
        consider(&mut best, lo, c_lo);
    }
    let mut c_hi = count(hi);
    consider(&mut best, hi, c_hi);
    for _ in 0..20 {
        if c_hi < n_target || c_hi == 0 {
            break;
        }
        hi *= 1.1;
        c_hi = count(hi);
        consider(&mut best, hi, c_hi);
    }
    for _ in 0..60 {
        if best.0 == 0 {
            break;
        }
        let mid = 0.5 * (lo + hi);
        let c = count(mid);
        consider(&mut best, mid, c);
        if c >= n_target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    if best.0 >= cap - n_target {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: format!(
                "no hcp spacing puts fewer than {cap} sites in the sphere of radius {radius}"
            ),
        });
    }
    let spacing = best.1;
    let mut sites = Vec::with_capacity(n_target + best.0);
    for_each_hcp_site(spacing, radius, |p| {
        sites.push(p);
        true
    });
    if sites.is_empty() {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: format!("{n_target} particles give no lattice site inside the sphere"),
        });
    }
    Ok((sites, spacing))
}

/// Places particles on `profile` (see the module docs), centred on the origin.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `particles` (0 or too many), `gamma` (not finite and > 1), or
/// `profile` when a particle would fall where ρ = 0.
pub fn place_star(profile: &StellarProfile, options: &PlacementOptions) -> Result<PlacedStar> {
    if !(options.gamma.is_finite() && options.gamma > 1.0) {
        return Err(Error::InvalidParameter {
            name: "gamma".into(),
            message: format!("γ = {}: must be finite and > 1", options.gamma),
        });
    }
    let (radius, mass) = (profile.radius(), profile.total_mass());
    let (mut sites, spacing) = hcp_sphere(options.particles, radius)?;
    let n = sites.len();
    let masses = match options.mode {
        PlacementMode::Stretch => {
            for p in sites.iter_mut() {
                let r_u = norm(p);
                if r_u > 0.0 {
                    // m(r)/M = (r_u/R)³: equal-mass shells of the uniform sphere map to equal-mass shells of the star.
                    let r = profile.radius_of_mass(mass * (r_u / radius).powi(3));
                    let f = r / r_u;
                    *p = [p[0] * f, p[1] * f, p[2] * f];
                }
            }
            vec![mass / n as f64; n]
        }
        PlacementMode::EqualSpacing => {
            let rho: Vec<f64> = sites.iter().map(|p| profile.density(norm(p))).collect();
            let total: f64 = rho.iter().sum();
            rho.iter().map(|&d| d * mass / total).collect()
        }
    };
    let mut internal_energy = Vec::with_capacity(n);
    for (i, p) in sites.iter().enumerate() {
        let r = norm(p);
        let rho = profile.density(r);
        if !(rho > 0.0 && masses[i] > 0.0) {
            return Err(Error::InvalidParameter {
                name: "profile".into(),
                message: format!("particle {i} at r = {r} falls where the density is {rho}; the profile needs ρ > 0 inside R"),
            });
        }
        // u = P/((γ − 1)ρ), the ideal-gas energy of the profile's pressure (Kippenhahn et al. 2012, eq. 13.9).
        internal_energy.push(profile.pressure(r) / ((options.gamma - 1.0) * rho));
    }
    let outer_tolerance = match options.mode {
        PlacementMode::EqualSpacing => std::f64::consts::SQRT_2 * spacing,
        PlacementMode::Stretch => {
            let inner = (radius - std::f64::consts::SQRT_2 * spacing).max(0.0);
            radius - profile.radius_of_mass(mass * (inner / radius).powi(3))
        }
    };
    let mut particles = Particles::from_positions_masses(sites, masses)?;
    particles.internal_energy = internal_energy;
    particles.star.fill(options.star_id);
    Ok(PlacedStar {
        particles,
        spacing,
        outer_tolerance,
    })
}

/// The check before a run (Phantom-style): every field the right length; positions, velocities, u
/// and masses finite; m > 0 and u ≥ 0; no two particles at one position; Σ m = `mass` to 10⁻⁹
/// relative; the outermost particle within [`radius` − `outer_tolerance`, `radius` (1 + 10⁻⁹)] of the
/// origin.
///
/// # Errors
/// [`Error::InvalidParticle`] naming the particle and field for a bad value; [`Error::SetupCheck`]
/// naming the check (`particles`, `coincident`, `mass`, `radius`).
pub fn check_star(p: &Particles, mass: f64, radius: f64, outer_tolerance: f64) -> Result<()> {
    p.check_lengths()?;
    if p.is_empty() {
        return Err(Error::SetupCheck {
            check: "particles",
            message: "no particles".into(),
        });
    }
    p.validate_for_run()?;
    // Coincident particles: sort by position (exact comparison) and compare neighbours in that order.
    let mut order: Vec<usize> = (0..p.len()).collect();
    let key = |i: usize| p.position[i];
    order.sort_by(|&a, &b| {
        let (pa, pb) = (key(a), key(b));
        pa[0]
            .total_cmp(&pb[0])
            .then(pa[1].total_cmp(&pb[1]))
            .then(pa[2].total_cmp(&pb[2]))
    });
    for w in order.windows(2) {
        if p.position[w[0]] == p.position[w[1]] {
            let (i, j) = (w[0].min(w[1]), w[0].max(w[1]));
            return Err(Error::SetupCheck {
                check: "coincident",
                message: format!(
                    "particles {i} and {j} (0-based) are both at {:?}",
                    p.position[i]
                ),
            });
        }
    }
    let total: f64 = p.mass.iter().sum();
    if !total.is_finite() || (total - mass).abs() > 1e-9 * mass.abs() {
        return Err(Error::SetupCheck {
            check: "mass",
            message: format!("the particles hold {total}, the star should hold {mass}"),
        });
    }
    let r_max = p.position.iter().map(norm).fold(0.0, f64::max);
    if r_max > radius * (1.0 + 1e-9) || r_max < radius - outer_tolerance {
        return Err(Error::SetupCheck {
            check: "radius",
            message: format!("the outermost particle is at r = {r_max}; the star's radius is {radius} (allowed {} .. {radius})", radius - outer_tolerance),
        });
    }
    Ok(())
}

/// Sets exact smoothing lengths for N_N = `neighbours` (M4 support 2h) with
/// [`smoothing::exact_smoothing_lengths`](crate::smoothing::exact_smoothing_lengths).
///
/// # Errors
/// Those of [`Tree::build`] and of the solve (N_N < 2, fewer than N_N + 1 particles, N_N + 1
/// coincident particles).
pub fn set_smoothing_lengths(p: &mut Particles, neighbours: usize) -> Result<()> {
    let tree = Tree::build(&p.position)?;
    p.smoothing_length = exact_smoothing_lengths(&tree, neighbours, M4.support())?;
    Ok(())
}

/// Where a star's profile comes from (`profile = { kind = "polytrope", n = 1.5 }`,
/// `{ kind = "table", path = "star.txt" }`, `{ kind = "mesa", path = "profile1.data" }`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ProfileSource {
    /// A polytrope of index n (0 < n < 5).
    Polytrope {
        /// Polytropic index.
        n: f64,
    },
    /// A text table (see [`read_table`]).
    Table {
        /// The file; relative paths are taken from the parameter file's folder.
        path: PathBuf,
    },
    /// A MESA `profile*.data` file (see [`read_mesa`]).
    Mesa {
        /// The file; relative paths are taken from the parameter file's folder.
        path: PathBuf,
    },
}

fn default_gamma() -> f64 {
    DEFAULT_GAMMA
}

/// The description of one star, e.g. under `[initial]` with `kind = "star"`:
///
/// ```toml
/// particles = 20000
/// mass = 1.0                 # M☉ (code units); default 1 for a polytrope, the table's own mass otherwise
/// radius = 1.0               # R☉; default 1 for a polytrope, the table's own radius otherwise
/// mode = "stretch"           # stretch | equal-spacing
/// gamma = 1.6666666666666667 # u = P/((γ − 1)ρ)
/// profile = { kind = "polytrope", n = 1.5 }
/// core_mass = 0.3            # optional: a softened core of this point mass (or core_radius)
/// ```
///
/// With `core_mass` or `core_radius` (one of the two) the profile's centre is replaced by a point
/// mass and a softened gas core in hydrostatic equilibrium with it ([`soften_core`]); the
/// particles then sample the gas and the point mass comes as a [`PointMasses`]
/// ([`StarSpec::star_on_entropy`]).
///
/// Every key but `profile` and `particles` has a default; unknown keys are rejected. Outside the
/// library build one with [`StarSpec::new`] and the `with_…` methods (keys may be added).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[non_exhaustive]
pub struct StarSpec {
    /// Where the profile comes from.
    pub profile: ProfileSource,
    /// Total mass; a table is scaled homologously to it ([`StellarProfile::scaled`]).
    #[serde(default)]
    pub mass: Option<f64>,
    /// Outer radius; a table is scaled homologously to it.
    #[serde(default)]
    pub radius: Option<f64>,
    /// Requested particle count.
    pub particles: usize,
    /// Placement mode.
    #[serde(default)]
    pub mode: PlacementMode,
    /// Ratio of specific heats γ.
    #[serde(default = "default_gamma")]
    pub gamma: f64,
    /// The particles' `star` field (default 1).
    #[serde(default = "default_star_id")]
    pub star_id: i32,
    /// Ω of a rigid rotation about the z axis (StarSmasher's `omega_spin`; 0: none, the
    /// default): where a set-up relaxes the star (a collision's stars, with `relax_time` > 0),
    /// it relaxes in the frame rotating at Ω, with the centrifugal term Ω² (x, y, 0) about its
    /// centre of mass, and then turns with v = Ω ẑ × r ([`crate::corotating`]). Refused where the
    /// star is not relaxed inside the set-up (`kind = "star"`) and on a binary's stars (they
    /// corotate with the orbit).
    #[serde(default)]
    pub omega_spin: f64,
    /// The mass M_c of a softened core's point mass (the core radius follows; excludes
    /// `core_radius`).
    #[serde(default)]
    pub core_mass: Option<f64>,
    /// The radius r_c of a softened core (= 2ε, the point mass's softening support; its mass
    /// follows; excludes `core_mass`).
    #[serde(default)]
    pub core_radius: Option<f64>,
}

fn default_star_id() -> i32 {
    1
}

/// A star built by [`StarSpec::build`]: its profile and its particles.
#[derive(Clone, Debug, PartialEq)]
pub struct Star {
    /// The profile the particles sample (scaled to the requested mass and radius; with a
    /// softened core, the gas alone: its m(r) excludes the point mass).
    pub profile: StellarProfile,
    /// The particles and lattice facts.
    pub placed: PlacedStar,
    /// The point mass of a softened core, when the spec asks for one.
    pub core: Option<PointCore>,
}

impl Star {
    /// The star's point masses: none, or its core at the origin, at rest, tagged `star_id`.
    pub fn point_masses(&self, star_id: i32) -> PointMasses {
        self.core
            .map_or_else(PointMasses::new, |c| c.point_masses(star_id))
    }
}

impl StarSpec {
    /// `particles` particles sampling `profile`, with the defaults of the keys: the profile's own
    /// mass and radius (1 for a polytrope), stretch mode, γ = 5/3, star id 1.
    pub fn new(profile: ProfileSource, particles: usize) -> Self {
        StarSpec {
            profile,
            mass: None,
            radius: None,
            particles,
            mode: PlacementMode::Stretch,
            gamma: DEFAULT_GAMMA,
            star_id: 1,
            omega_spin: 0.0,
            core_mass: None,
            core_radius: None,
        }
    }

    /// A polytrope of index `n`, mass and radius 1, `particles` particles, stretch mode, γ = 5/3.
    pub fn polytrope(n: f64, particles: usize) -> Self {
        StarSpec::new(ProfileSource::Polytrope { n }, particles)
    }

    /// With total mass `mass` (`None`: the profile's own).
    pub fn with_mass(mut self, mass: Option<f64>) -> Self {
        self.mass = mass;
        self
    }

    /// With outer radius `radius` (`None`: the profile's own).
    pub fn with_radius(mut self, radius: Option<f64>) -> Self {
        self.radius = radius;
        self
    }

    /// With placement mode `mode`.
    pub fn with_mode(mut self, mode: PlacementMode) -> Self {
        self.mode = mode;
        self
    }

    /// With ratio of specific heats `gamma`.
    pub fn with_gamma(mut self, gamma: f64) -> Self {
        self.gamma = gamma;
        self
    }

    /// With the particles' `star` field `star_id`.
    pub fn with_star_id(mut self, star_id: i32) -> Self {
        self.star_id = star_id;
        self
    }

    /// With the rigid rotation Ω = `omega_spin` of a relaxed star (0: none).
    pub fn with_omega_spin(mut self, omega_spin: f64) -> Self {
        self.omega_spin = omega_spin;
        self
    }

    /// With a softened core of the given size (`None`: none), setting `core_mass` or
    /// `core_radius`.
    pub fn with_core(mut self, size: Option<CoreSize>) -> Self {
        (self.core_mass, self.core_radius) = match size {
            None => (None, None),
            Some(CoreSize::Mass(m)) => (Some(m), None),
            Some(CoreSize::Radius(r)) => (None, Some(r)),
        };
        self
    }

    /// The softened core the keys ask for (`core_mass` first; [`validate`](Self::validate)
    /// refuses both).
    pub fn core_size(&self) -> Option<CoreSize> {
        match (self.core_mass, self.core_radius) {
            (Some(m), _) => Some(CoreSize::Mass(m)),
            (None, Some(r)) => Some(CoreSize::Radius(r)),
            (None, None) => None,
        }
    }

    /// The key of the softened core's size as `prefix.key` (`core_mass` or `core_radius`), when
    /// one is given.
    pub fn core_key(&self, prefix: &str) -> Option<String> {
        let k = match self.core_size()? {
            CoreSize::Mass(_) => "core_mass",
            CoreSize::Radius(_) => "core_radius",
        };
        Some(if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        })
    }

    /// Checks every value; the error names the key as `prefix.key` (just `key` when `prefix` is
    /// empty): `particles` ≥ 1, `mass` and `radius` finite and > 0 when given, `gamma` finite
    /// and > 1, `profile.n` in (0, 5), `profile.path` not empty, `core_mass` and `core_radius`
    /// finite and > 0 when given, and not both.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the key.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let key = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        let bad = |k: &str, message: String| Error::InvalidParameter {
            name: key(k),
            message,
        };
        if self.particles == 0 {
            return Err(bad("particles", "need at least one particle".into()));
        }
        check_particle_count(self.particles, &key("particles"))?;
        if self.core_mass.is_some() && self.core_radius.is_some() {
            return Err(bad(
                "core_radius",
                "give core_mass or core_radius, not both (the other follows from the profile)"
                    .into(),
            ));
        }
        for (k, v) in [
            ("mass", self.mass),
            ("radius", self.radius),
            ("core_mass", self.core_mass),
            ("core_radius", self.core_radius),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad(k, format!("{v}: must be finite and > 0")));
                }
            }
        }
        if !(self.gamma.is_finite() && self.gamma > 1.0) {
            return Err(bad(
                "gamma",
                format!("γ = {}: must be finite and > 1", self.gamma),
            ));
        }
        if !self.omega_spin.is_finite() {
            return Err(bad(
                "omega_spin",
                format!("Ω = {}: must be finite", self.omega_spin),
            ));
        }
        match &self.profile {
            ProfileSource::Polytrope { n } => {
                if !(n.is_finite() && *n > 0.0 && *n < 5.0) {
                    return Err(bad("profile.n", format!("polytropic index n = {n}: must satisfy 0 < n < 5 (n ≥ 5 has no surface)")));
                }
            }
            ProfileSource::Table { path } | ProfileSource::Mesa { path } => {
                if path.as_os_str().is_empty() {
                    return Err(bad("profile.path", "empty path".into()));
                }
            }
        }
        Ok(())
    }

    /// The file the profile is read from (a relative path taken from `base_dir`, as
    /// [`profile`](Self::profile) reads it); `None` for a polytrope.
    pub fn profile_path(&self, base_dir: &Path) -> Option<PathBuf> {
        match &self.profile {
            ProfileSource::Table { path } | ProfileSource::Mesa { path } => {
                Some(base_dir.join(path))
            }
            ProfileSource::Polytrope { .. } => None,
        }
    }

    /// The profile, read (relative paths from `base_dir`) or integrated, scaled to `mass` and
    /// `radius` where given. Does not validate: call [`validate`](Self::validate) first.
    ///
    /// # Errors
    /// Those of [`StellarProfile::polytrope`], [`read_table`], [`read_mesa`] and
    /// [`StellarProfile::scaled`].
    pub fn profile(&self, base_dir: &Path) -> Result<StellarProfile> {
        let resolve = |p: &Path| base_dir.join(p);
        let profile = match &self.profile {
            ProfileSource::Polytrope { n } => {
                return StellarProfile::polytrope(
                    *n,
                    self.mass.unwrap_or(1.0),
                    self.radius.unwrap_or(1.0),
                )
            }
            ProfileSource::Table { path } => read_table(&resolve(path), self.gamma)?,
            ProfileSource::Mesa { path } => read_mesa(&resolve(path))?,
        };
        if self.mass.is_none() && self.radius.is_none() {
            return Ok(profile);
        }
        profile.scaled(
            self.mass.unwrap_or(profile.total_mass()),
            self.radius.unwrap_or(profile.radius()),
        )
    }

    /// Validates (keys named as `prefix.key`), builds the profile, places the particles and runs
    /// [`check_star`] on them.
    ///
    /// # Errors
    /// Those of [`validate`](Self::validate), [`profile`](Self::profile), [`place_star`] and
    /// [`check_star`].
    pub fn build(&self, base_dir: &Path, prefix: &str) -> Result<Star> {
        self.validate(prefix)?;
        let mut profile = self.profile(base_dir)?;
        let mut core = None;
        if let Some(size) = self.core_size() {
            let softened = soften_core(&profile, size).map_err(|e| match e {
                Error::InvalidParameter { name, message } if !prefix.is_empty() => {
                    Error::InvalidParameter {
                        name: format!("{prefix}.{name}"),
                        message,
                    }
                }
                e => e,
            })?;
            profile = softened.gas;
            core = Some(softened.core);
        }
        let options = PlacementOptions {
            particles: self.particles,
            mode: self.mode,
            gamma: self.gamma,
            star_id: self.star_id,
        };
        let placed = place_star(&profile, &options)?;
        check_star(
            &placed.particles,
            profile.total_mass(),
            profile.radius(),
            placed.outer_tolerance,
        )?;
        Ok(Star {
            profile,
            placed,
            core,
        })
    }
}

impl StarSpec {
    /// A star of this spec (keys named `prefix.key`) whose particles carry the profile's entropy:
    /// ρ_i the profile's ρ(r_i) and u_i = A(r_i) ρ_i^{γ−1}/(γ − 1) with A = P/ρ^γ interpolated in
    /// ln A, so that a relaxation holds each particle on A(r_i) (see
    /// [`Simulation::new`](crate::simulation::Simulation::new)). (P/ρ of the linearly interpolated
    /// P and ρ would make A diverge at the surface, where both go to 0.) `neighbours` is the run's
    /// N_N, which the star must have enough particles for.
    ///
    /// # Errors
    /// Those of [`build`](Self::build) and [`check_neighbour_number`].
    ///
    /// A star with a softened core is refused ([`Error::InvalidParameter`] naming `prefix.core_mass`
    /// or `prefix.core_radius`): its point mass would be lost; use
    /// [`star_on_entropy`](Self::star_on_entropy).
    pub fn particles_on_entropy(
        &self,
        base: &Path,
        prefix: &str,
        neighbours: usize,
    ) -> Result<Particles> {
        if let Some(key) = self.core_key(prefix) {
            return Err(Error::InvalidParameter {
                name: key,
                message: "this star has a point-mass core, which only a set-up that carries point masses can use".into(),
            });
        }
        Ok(self.star_on_entropy(base, prefix, neighbours)?.0)
    }

    /// [`particles_on_entropy`](Self::particles_on_entropy) for any star: the gas particles and
    /// the point masses (none, or the softened core at the origin with the star's id).
    ///
    /// # Errors
    /// Those of [`build`](Self::build) and [`check_neighbour_number`].
    pub fn star_on_entropy(
        &self,
        base: &Path,
        prefix: &str,
        neighbours: usize,
    ) -> Result<(Particles, PointMasses)> {
        let star = self.build(base, prefix)?;
        let point_masses = star.point_masses(self.star_id);
        let mut p = star.placed.particles;
        check_neighbour_number(neighbours, p.len())?;
        let gamma = self.gamma;
        for i in 0..p.len() {
            let x = p.position[i];
            let r = norm(&x);
            let rho = star.profile.density(r);
            if rho > 0.0 {
                p.density[i] = rho;
                p.internal_energy[i] =
                    star.profile.entropy(r, gamma) * rho.powf(gamma - 1.0) / (gamma - 1.0);
            }
        }
        Ok((p, point_masses))
    }
}

/// `kind = "star"`: one star, centred at the origin and at rest; open boundaries, ideal gas (its
/// γ is the star's `gamma`). A softened core needs `[gravity]`, and comes only from
/// [`SetUp::build_with_point_masses`]: [`SetUp::build`] refuses it, naming the key.
impl SetUp for StarSpec {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        StarSpec::validate(self, "initial")?;
        if self.omega_spin != 0.0 {
            return Err(Error::InvalidParameter {
                name: "initial.omega_spin".into(),
                message: "a spinning star is relaxed inside its set-up: give omega_spin to a \
                          star of kind = \"collision\" (with relax_time > 0)"
                    .into(),
            });
        }
        if let (Some(key), None) = (self.core_key("initial"), &run.gravity) {
            return Err(Error::InvalidParameter {
                name: "gravity".into(),
                message: format!("{key}: a point-mass core needs gravity: add a [gravity] section"),
            });
        }
        if !matches!(run.eos, EosSection::Ideal { gamma } if gamma == self.gamma) {
            return Err(Error::InvalidParameter {
                name: "eos.gamma".into(),
                message: format!(
                    "a star needs kind = \"ideal\" with the star's gamma = {}",
                    self.gamma
                ),
            });
        }
        Ok(())
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
        Some(Demand::new(
            "initial.particles",
            self.particles,
            self.particles as f64,
        ))
    }

    fn build(&self, run: &RunParameters, base: &Path) -> Result<Particles> {
        let mut star = self.particles_on_entropy(base, "initial", run.sph.neighbours)?;
        star.star.fill(self.star_id);
        Ok(star)
    }

    fn build_with_point_masses(
        &self,
        run: &RunParameters,
        base: &Path,
    ) -> Result<(Particles, PointMasses)> {
        let (mut star, core) = self.star_on_entropy(base, "initial", run.sph.neighbours)?;
        star.star.fill(self.star_id);
        Ok((star, core))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_star_of_too_many_particles_is_refused_before_the_search() {
        // 10¹² sites would take the bisection hours of counting; the count is refused first.
        for n in [1_000_000_000_000usize, usize::MAX / 4] {
            match hcp_sphere(n, 1.0) {
                Err(Error::Budget { name, .. } | Error::InvalidParameter { name, .. }) => {
                    assert_eq!(name, "particles")
                }
                other => panic!("{n}: {other:?}"),
            }
        }
        let spec = StarSpec::polytrope(1.5, 1_000_000_000_000);
        assert!(
            matches!(spec.build(Path::new("."), "initial.star"), Err(Error::Budget { name, .. }) if name == "initial.star.particles")
        );
        // The count cap: a sweep stops at 4 N + 64 sites.
        assert_eq!(hcp_count_cap(100), 464);
        let mut c = 0;
        for_each_hcp_site(1e-3, 1.0, |_| {
            c += 1;
            c < 464
        });
        assert_eq!(c, 464);
    }

    #[test]
    fn hcp_sphere_hits_the_count_and_has_hcp_spacing() {
        for n in [100, 1000, 5000] {
            let (sites, a) = hcp_sphere(n, 2.0).unwrap();
            let miss = sites.len().abs_diff(n) as f64 / n as f64;
            assert!(miss < 0.01, "N = {n}: got {}", sites.len());
            assert!(sites.iter().all(|p| norm(p) < 2.0));
            let tree = Tree::build(&sites).unwrap();
            let centre = tree.nearest(&[0.0; 3], 1)[0].1;
            let near = tree.nearest(&sites[centre], 13);
            assert!(
                (near[1].0 / a - 1.0).abs() < 1e-9 && (near[12].0 / a - 1.0).abs() < 1e-9,
                "{near:?}"
            );
        }
    }

    #[test]
    fn both_modes_pass_the_check() {
        let profile = StellarProfile::polytrope(1.5, 1.0, 1.0).unwrap();
        for mode in [PlacementMode::Stretch, PlacementMode::EqualSpacing] {
            let options = PlacementOptions {
                mode,
                star_id: 3,
                ..PlacementOptions::new(2000)
            };
            let star = place_star(&profile, &options).unwrap();
            check_star(&star.particles, 1.0, 1.0, star.outer_tolerance).unwrap();
            assert!(star.particles.star.iter().all(|&s| s == 3));
            assert!(star.particles.internal_energy.iter().all(|&u| u > 0.0));
        }
    }

    #[test]
    fn check_names_what_is_wrong() {
        let profile = StellarProfile::polytrope(1.0, 1.0, 1.0).unwrap();
        let star = place_star(&profile, &PlacementOptions::new(500)).unwrap();
        let tol = star.outer_tolerance;
        let mut p = star.particles.clone();
        p.position[7] = p.position[3];
        assert!(matches!(
            check_star(&p, 1.0, 1.0, tol),
            Err(Error::SetupCheck {
                check: "coincident",
                ..
            })
        ));
        let mut p = star.particles.clone();
        p.position[2][1] = f64::NAN;
        assert!(matches!(
            check_star(&p, 1.0, 1.0, tol),
            Err(Error::InvalidParticle {
                index: 2,
                field: "y",
                ..
            })
        ));
        let mut p = star.particles.clone();
        p.internal_energy[4] = f64::INFINITY;
        assert!(matches!(
            check_star(&p, 1.0, 1.0, tol),
            Err(Error::InvalidParticle {
                index: 4,
                field: "u",
                ..
            })
        ));
        assert!(matches!(
            check_star(&star.particles, 1.1, 1.0, tol),
            Err(Error::SetupCheck { check: "mass", .. })
        ));
        assert!(matches!(
            check_star(&star.particles, 1.0, 0.5, tol),
            Err(Error::SetupCheck {
                check: "radius",
                ..
            })
        ));
        assert!(matches!(
            check_star(&star.particles, 1.0, 2.0, tol),
            Err(Error::SetupCheck {
                check: "radius",
                ..
            })
        ));
    }

    #[test]
    fn mode_parses() {
        assert_eq!(
            "stretch".parse::<PlacementMode>().unwrap(),
            PlacementMode::Stretch
        );
        assert_eq!(
            "Equal_Spacing".parse::<PlacementMode>().unwrap(),
            PlacementMode::EqualSpacing
        );
        assert!(
            matches!("grid".parse::<PlacementMode>(), Err(Error::InvalidParameter { name, .. }) if name == "mode")
        );
    }

    /// A softened core: the point mass beside the gas, the mass of both the star's, the keys
    /// checked and named, and the entry points that would drop the point mass refusing.
    #[test]
    fn a_softened_core_is_a_point_mass_beside_the_gas() {
        let base = StarSpec::polytrope(3.0, 1000).with_mass(Some(2.0));
        for size in [CoreSize::Mass(0.4), CoreSize::Radius(0.15)] {
            let spec = base.clone().with_core(Some(size));
            assert_eq!(spec.core_size(), Some(size));
            let star = spec.build(Path::new("."), "initial").unwrap();
            let core = star.core.unwrap();
            let gas: f64 = star.placed.particles.mass.iter().sum();
            assert!(
                (gas + core.mass - 2.0).abs() < 1e-10,
                "{gas} + {}",
                core.mass
            );
            assert_eq!(core.softening, 0.5 * core.radius);
            let (p, pm) = spec.star_on_entropy(Path::new("."), "initial", 48).unwrap();
            assert_eq!(p.len(), star.placed.particles.len());
            assert_eq!(
                (pm.len(), pm.mass[0], pm.softening[0]),
                (1, core.mass, core.softening)
            );
            assert_eq!((pm.position[0], pm.star[0]), ([0.0; 3], 1));
            let key = spec.core_key("initial").unwrap();
            assert!(
                matches!(spec.particles_on_entropy(Path::new("."), "initial", 48), Err(Error::InvalidParameter { name, .. }) if name == key)
            );
        }
        let both = StarSpec {
            core_mass: Some(0.1),
            core_radius: Some(0.1),
            ..base.clone()
        };
        let cases = [
            (both, "initial.core_radius"),
            (
                base.clone().with_core(Some(CoreSize::Mass(-1.0))),
                "initial.core_mass",
            ),
            (
                base.clone().with_core(Some(CoreSize::Radius(f64::NAN))),
                "initial.core_radius",
            ),
            // Checked against the profile when it is built.
            (
                base.clone().with_core(Some(CoreSize::Radius(1.5))),
                "initial.core_radius",
            ),
            (
                base.clone().with_core(Some(CoreSize::Mass(2.0))),
                "initial.core_mass",
            ),
        ];
        for (spec, key) in cases {
            assert!(
                matches!(spec.build(Path::new("."), "initial"), Err(Error::InvalidParameter { name, .. }) if name == key),
                "{key}"
            );
        }
        let text = "kind = \"star\"\nparticles = 500\ncore_radius = 0.2\nprofile = { kind = \"polytrope\", n = 3.0 }\n";
        let Initial::Star(spec) = toml::from_str::<Initial>(text).unwrap();
        assert_eq!(spec.core_size(), Some(CoreSize::Radius(0.2)));
    }

    /// How the integrator will embed it: `[initial] kind = "star"` as a variant of a tagged enum.
    #[derive(Debug, Deserialize)]
    #[serde(tag = "kind", rename_all = "kebab-case")]
    enum Initial {
        Star(StarSpec),
    }

    #[test]
    fn spec_deserialises_and_validates_each_key() {
        let text = "kind = \"star\"\nparticles = 500\nmass = 2.0\nmode = \"equal-spacing\"\nprofile = { kind = \"polytrope\", n = 3.0 }\n";
        let Initial::Star(spec) = toml::from_str::<Initial>(text).unwrap();
        assert_eq!(spec.mode, PlacementMode::EqualSpacing);
        assert_eq!(spec.gamma, DEFAULT_GAMMA);
        let star = spec.build(Path::new("."), "initial").unwrap();
        assert_eq!(star.profile.total_mass(), 2.0);
        assert!((star.placed.particles.mass.iter().sum::<f64>() - 2.0).abs() < 1e-12);
        assert!(toml::from_str::<Initial>(&format!("{text}colour = 1\n")).is_err());

        let base = StarSpec::polytrope(1.5, 100);
        let cases: [(StarSpec, &str); 6] = [
            (
                StarSpec {
                    particles: 0,
                    ..base.clone()
                },
                "initial.particles",
            ),
            (
                StarSpec {
                    mass: Some(-1.0),
                    ..base.clone()
                },
                "initial.mass",
            ),
            (
                StarSpec {
                    radius: Some(f64::NAN),
                    ..base.clone()
                },
                "initial.radius",
            ),
            (
                StarSpec {
                    gamma: 1.0,
                    ..base.clone()
                },
                "initial.gamma",
            ),
            (
                StarSpec {
                    profile: ProfileSource::Polytrope { n: 5.0 },
                    ..base.clone()
                },
                "initial.profile.n",
            ),
            (
                StarSpec {
                    profile: ProfileSource::Mesa {
                        path: PathBuf::new(),
                    },
                    ..base.clone()
                },
                "initial.profile.path",
            ),
        ];
        for (spec, key) in cases {
            assert!(
                matches!(spec.validate("initial"), Err(Error::InvalidParameter { name, .. }) if name == key),
                "{key}"
            );
        }
    }
}
