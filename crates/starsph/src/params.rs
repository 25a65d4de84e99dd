//! Run parameters: the TOML file that `starsph run` reads.
//!
//! Every table and key is checked: an unknown key, a wrong type or an out-of-range value is an
//! error that names the key (and, for parse errors, the line). Defaults follow StarSmasher where it
//! has one (N_N = 48, α = 1, β = 2, Courant factor 0.3).
//!
//! ```toml
//! [run]
//! end_time = 0.2           # required, ≥ 0
//! output_interval = 0.05   # required, > 0
//! courant = 0.3            # dt ≤ courant · h / v_sig
//! acceleration = 0.3       # dt ≤ acceleration · √(h / |a|)
//! max_steps = 100000
//!
//! [sph]
//! neighbours = 48
//! kernel = "m4"            # m4 | m4-table | wendland-c4
//! smoothing = "exact"      # exact | starcrash
//!
//! [eos]
//! kind = "ideal"           # ideal (gamma) | isothermal (sound_speed) | polytropic (k, gamma)
//! gamma = 1.4
//!
//! [viscosity]
//! kind = "balsara"         # balsara | monaghan | off
//! alpha = 1.0
//! beta = 2.0
//!
//! [boundary]
//! lo = [0.0, 0.0, 0.0]
//! hi = [1.0, 0.1, 0.1]
//! periodic = [false, true, true]
//!
//! [initial]
//! kind = "file"            # or a generator: lattice, ...
//! path = "particles.sph"
//! ```

use crate::error::{Error, Result};
use crate::kernel::KernelChoice;
use crate::math::Vec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The whole parameter file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RunParameters {
    /// Times, steps and time-step factors.
    pub run: RunSection,
    /// Kernel and smoothing lengths.
    #[serde(default)]
    pub sph: SphSection,
    /// Equation of state.
    pub eos: EosSection,
    /// Artificial viscosity.
    #[serde(default)]
    pub viscosity: ViscositySection,
    /// The box and which of its axes are periodic.
    #[serde(default)]
    pub boundary: BoundarySection,
    /// Self-gravity (none when the section is absent).
    #[serde(default)]
    pub gravity: Option<GravitySection>,
    /// Drag relaxation toward equilibrium (a free run when the section is absent).
    #[serde(default)]
    pub relaxation: Option<RelaxationSection>,
    /// Initial conditions.
    pub initial: InitialSection,
}

/// `[gravity]`: kernel-softened self-gravity (see [`crate::gravity`]), softened by the `[sph]`
/// kernel with each particle's h.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GravitySection {
    /// `tree` (Barnes–Hut, the default) or `direct` (O(N²)).
    #[serde(default = "default_gravity_solver")]
    pub solver: String,
    /// Opening angle θ of the tree.
    #[serde(default = "default_theta")]
    pub theta: f64,
    /// The gravitational constant G (1 in code units).
    #[serde(default = "one")]
    pub constant: f64,
}

fn default_gravity_solver() -> String {
    "tree".into()
}
fn default_theta() -> f64 {
    crate::gravity::DEFAULT_OPENING_ANGLE
}

impl GravitySection {
    /// The solver options, with the `[sph]` kernel as the softening.
    pub fn options(&self, kernel: KernelChoice) -> Result<crate::gravity::GravityOptions> {
        let solver = self
            .solver
            .parse::<crate::gravity::SolverKind>()
            .map_err(|_| {
                bad(
                    "gravity.solver",
                    format!("unknown solver '{}'; choices are tree, direct", self.solver),
                )
            })?;
        Ok(crate::gravity::GravityOptions {
            solver,
            opening_angle: self.theta,
            gravitational_constant: self.constant,
            kernel,
        })
    }
}

/// `[relaxation]`: StarSmasher's drag relaxation (nrelax = 1): each particle feels −v/t_relax
/// besides its hydro and gravity accelerations, and its u is held on the entropy it started with,
/// u = A ρ^{γ−1}/(γ − 1), A = (γ − 1) u₀ / ρ₀^{γ−1} from the initial u₀ and ρ₀ (Rasio & Shapiro
/// 1992, §2.3; Lombardi et al. 1999, §2.1). Needs an ideal-gas EOS.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RelaxationSection {
    /// The drag time t_relax (code units).
    pub damping_time: f64,
}

/// `[run]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// End time (code units).
    pub end_time: f64,
    /// Interval between snapshots.
    pub output_interval: f64,
    /// Courant factor C: dt ≤ C h_i / v_sig,i.
    #[serde(default = "default_courant")]
    pub courant: f64,
    /// Acceleration factor C_a: dt ≤ C_a √(h_i / |a_i|).
    #[serde(default = "default_courant")]
    pub acceleration: f64,
    /// Largest number of steps before the run stops with an error.
    #[serde(default = "default_max_steps")]
    pub max_steps: u64,
}

fn default_courant() -> f64 {
    0.3
}
fn default_max_steps() -> u64 {
    1_000_000
}

/// How smoothing lengths follow the flow.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SmoothingMode {
    /// Exact N_N every step (see [`crate::smoothing`]).
    #[default]
    Exact,
    /// The StarCrash update h·½[1 + (N_N/N_i)^{1/3}] every step.
    Starcrash,
}

/// `[sph]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SphSection {
    /// N_N.
    #[serde(default = "default_neighbours")]
    pub neighbours: usize,
    /// Kernel name.
    #[serde(default = "default_kernel")]
    pub kernel: String,
    /// Smoothing-length mode.
    #[serde(default)]
    pub smoothing: SmoothingMode,
}

fn default_neighbours() -> usize {
    48
}
fn default_kernel() -> String {
    "m4".into()
}

impl Default for SphSection {
    fn default() -> Self {
        SphSection {
            neighbours: default_neighbours(),
            kernel: default_kernel(),
            smoothing: SmoothingMode::Exact,
        }
    }
}

/// `[eos]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum EosSection {
    /// P = (γ − 1) ρ u.
    Ideal {
        /// γ (> 1).
        #[serde(default = "default_gamma")]
        gamma: f64,
    },
    /// P = c² ρ.
    Isothermal {
        /// c (> 0).
        sound_speed: f64,
    },
    /// P = K ρ^γ.
    Polytropic {
        /// K (> 0).
        k: f64,
        /// γ (> 1).
        gamma: f64,
    },
}

fn default_gamma() -> f64 {
    5.0 / 3.0
}

/// `[viscosity]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ViscositySection {
    /// Monaghan (1992) with the Balsara (1995) switch.
    Balsara {
        /// α.
        #[serde(default = "default_alpha")]
        alpha: f64,
        /// β.
        #[serde(default = "default_beta")]
        beta: f64,
    },
    /// Monaghan (1992) without a switch.
    Monaghan {
        /// α.
        #[serde(default = "default_alpha")]
        alpha: f64,
        /// β.
        #[serde(default = "default_beta")]
        beta: f64,
    },
    /// No artificial viscosity.
    Off,
}

fn default_alpha() -> f64 {
    1.0
}
fn default_beta() -> f64 {
    2.0
}

impl Default for ViscositySection {
    fn default() -> Self {
        ViscositySection::Balsara {
            alpha: 1.0,
            beta: 2.0,
        }
    }
}

/// `[boundary]`: open by default.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoundarySection {
    /// Lower corner of the box (needed when any axis is periodic).
    pub lo: Option<Vec3>,
    /// Upper corner.
    pub hi: Option<Vec3>,
    /// Periodic axes.
    #[serde(default)]
    pub periodic: [bool; 3],
}

/// `[initial]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum InitialSection {
    /// Particles from a file (`.sph` or a text table, as `starsph density` reads them); a path
    /// relative to the parameter file's folder.
    File {
        /// The file.
        path: PathBuf,
    },
    /// A lattice filling the boundary box (`[boundary] lo, hi` required), at rest, uniform density
    /// and internal energy.
    Lattice {
        /// sc | bcc | fcc | hcp.
        lattice: String,
        /// Approximate particle count.
        particles: usize,
        /// Density.
        #[serde(default = "one")]
        density: f64,
        /// Specific internal energy.
        internal_energy: f64,
    },
    /// A shock tube filling the boundary box (periodic in every axis), see
    /// [`crate::setup::tube`]; needs an ideal-gas EOS. Defaults: Sod (1978).
    ShockTube {
        /// Interface position x₀.
        #[serde(default = "half")]
        interface: f64,
        /// fcc cells per unit length on the left.
        resolution: usize,
        /// Left density.
        #[serde(default = "one")]
        rho_left: f64,
        /// Left pressure.
        #[serde(default = "one")]
        p_left: f64,
        /// Right density.
        #[serde(default = "sod_rho_right")]
        rho_right: f64,
        /// Right pressure.
        #[serde(default = "sod_p_right")]
        p_right: f64,
    },
    /// A Sedov–Taylor point explosion filling the boundary box, see [`crate::setup::blast`]; needs
    /// an ideal-gas EOS. Defaults: E = 1 into ρ₀ = 1, P₀ = 10⁻⁶.
    Sedov {
        /// sc | bcc | fcc | hcp.
        #[serde(default = "sedov_lattice")]
        lattice: String,
        /// Lattice cells per unit length.
        resolution: usize,
        /// Background density ρ₀.
        #[serde(default = "one")]
        density: f64,
        /// Background pressure P₀.
        #[serde(default = "sedov_background_pressure")]
        background_pressure: f64,
        /// Injected energy E.
        #[serde(default = "one")]
        energy: f64,
        /// Support radius 2 h_inj of the M4 kernel that spreads E. Keep a few lattice spacings:
        /// a narrower profile leaves cold particles beside hot ones, which the symmetric energy
        /// equation drives below u = 0 (see [`crate::setup::blast`]).
        injection_radius: f64,
    },
    /// A Gresho–Chan vortex about the z axis through the centre of the boundary box (a thin slab,
    /// periodic in every axis), see [`crate::setup::vortex`]; needs an ideal-gas EOS. Defaults:
    /// ρ = 1, P₀ = 5 (Liska & Wendroff 2003), simple cubic lattice.
    Gresho {
        /// sc | bcc | fcc | hcp.
        #[serde(default = "gresho_lattice")]
        lattice: String,
        /// Lattice cells per unit length.
        resolution: usize,
        /// Density ρ.
        #[serde(default = "one")]
        density: f64,
        /// Pressure P₀ on the axis.
        #[serde(default = "gresho_background_pressure")]
        background_pressure: f64,
    },
    /// One star from a profile (polytrope, text table or MESA file), centred at the origin and at
    /// rest, see [`crate::setup::star::StarSpec`] for the keys; open boundaries, ideal gas (its γ
    /// is the star's `gamma`). With `[relaxation]` the run is StarSmasher's relaxation.
    Star(crate::setup::star::StarSpec),
    /// Two stars on a Keplerian orbit ([`crate::setup::collision`]), each relaxed first for
    /// `relax_time` dynamical times t_dyn = √(R³/GM) with the drag of `[relaxation]`
    /// (`damping_time` in units of t_dyn here); open boundaries, ideal gas, `[gravity]` needed.
    /// Parabolic unless `vinf` (hyperbolic) or `eccentricity` is given; `circular = true` puts
    /// them on a circular orbit of radius `separation`.
    Collision {
        /// The first star (and the second, unless `star2` is given).
        star: crate::setup::star::StarSpec,
        /// The second star.
        #[serde(default)]
        star2: Option<crate::setup::star::StarSpec>,
        /// Dynamical times of relaxation for each star before they are placed (0: none).
        #[serde(default)]
        relax_time: f64,
        /// Drag time of the relaxation, in t_dyn.
        #[serde(default = "one")]
        damping_time: f64,
        /// Periastron separation r_p (ignored when circular).
        #[serde(default)]
        periastron: f64,
        /// Separation D at the start.
        separation: f64,
        /// Speed at infinity (hyperbolic orbit).
        #[serde(default)]
        vinf: Option<f64>,
        /// Eccentricity.
        #[serde(default)]
        eccentricity: Option<f64>,
        /// A circular binary.
        #[serde(default)]
        circular: bool,
    },
    /// The Evrard (1988) collapse: a cold sphere at rest with ρ ∝ 1/r, see
    /// [`crate::setup::collapse`]; open boundaries, ideal gas, `[gravity]` needed. Defaults:
    /// M = R = 1, u = 0.05, fcc.
    Evrard {
        /// sc | bcc | fcc | hcp.
        #[serde(default = "sedov_lattice")]
        lattice: String,
        /// Lattice cells per unit length of the unit sphere before the stretch.
        resolution: usize,
        /// Mass M.
        #[serde(default = "one")]
        mass: f64,
        /// Radius R.
        #[serde(default = "one")]
        radius: f64,
        /// Specific internal energy u.
        #[serde(default = "evrard_internal_energy")]
        internal_energy: f64,
    },
    /// The spherical Noh implosion (Noh 1987): a sphere of radius R₀ about the origin, cut from a
    /// lattice, falling in radially at speed v₀, see [`crate::setup::implosion`]; open boundaries
    /// (no periodic axis), an ideal-gas EOS. Defaults: ρ₀ = 1, v₀ = 1, P₀ = 10⁻⁶, R₀ = 1, fcc.
    Noh {
        /// sc | bcc | fcc | hcp.
        #[serde(default = "sedov_lattice")]
        lattice: String,
        /// Lattice cells per unit length.
        resolution: usize,
        /// Radius R₀ of the sphere.
        #[serde(default = "one")]
        radius: f64,
        /// Density ρ₀.
        #[serde(default = "one")]
        density: f64,
        /// Inflow speed v₀.
        #[serde(default = "one")]
        speed: f64,
        /// Pressure P₀ of the cold gas.
        #[serde(default = "sedov_background_pressure")]
        background_pressure: f64,
    },
}

fn gresho_lattice() -> String {
    "sc".into()
}
fn gresho_background_pressure() -> f64 {
    crate::setup::vortex::GRESHO_BACKGROUND_PRESSURE
}

fn sedov_lattice() -> String {
    "fcc".into()
}
fn sedov_background_pressure() -> f64 {
    1e-6
}

fn half() -> f64 {
    0.5
}
fn sod_rho_right() -> f64 {
    0.125
}
fn sod_p_right() -> f64 {
    0.1
}

fn one() -> f64 {
    1.0
}
fn evrard_internal_energy() -> f64 {
    0.05
}

impl RunParameters {
    /// Parses TOML text; `path` names the file in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let params: RunParameters = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(0, |s| {
                text[..s.start.min(text.len())].matches('\n').count() + 1
            });
            Error::Parse {
                path: path.to_path_buf(),
                line,
                message: e.message().to_string(),
            }
        })?;
        params.validate()?;
        Ok(params)
    }

    /// Reads and parses a parameter file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// The kernel named in `[sph] kernel`.
    pub fn kernel(&self) -> Result<KernelChoice> {
        self.sph.kernel.parse::<KernelChoice>().map_err(|_| {
            bad(
                "sph.kernel",
                format!(
                    "unknown kernel '{}'; choices are m4, m4-table, wendland-c4",
                    self.sph.kernel
                ),
            )
        })
    }

    /// Checks every value's range; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let r = &self.run;
        if !(r.end_time.is_finite() && r.end_time >= 0.0) {
            return Err(bad(
                "run.end_time",
                format!("must be a finite number ≥ 0, got {}", r.end_time),
            ));
        }
        if !(r.output_interval.is_finite() && r.output_interval > 0.0) {
            return Err(bad(
                "run.output_interval",
                format!("must be > 0, got {}", r.output_interval),
            ));
        }
        for (name, v) in [
            ("run.courant", r.courant),
            ("run.acceleration", r.acceleration),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(bad(name, format!("must be in (0, 1], got {v}")));
            }
        }
        if r.max_steps == 0 {
            return Err(bad("run.max_steps", "must be at least 1".into()));
        }
        if self.sph.neighbours < 2 {
            return Err(bad(
                "sph.neighbours",
                format!("must be at least 2, got {}", self.sph.neighbours),
            ));
        }
        self.kernel()?;
        match self.eos {
            EosSection::Ideal { gamma } => positive_above("eos.gamma", gamma, 1.0)?,
            EosSection::Isothermal { sound_speed } => {
                positive_above("eos.sound_speed", sound_speed, 0.0)?
            }
            EosSection::Polytropic { k, gamma } => {
                positive_above("eos.k", k, 0.0)?;
                positive_above("eos.gamma", gamma, 1.0)?;
            }
        }
        if let ViscositySection::Balsara { alpha, beta }
        | ViscositySection::Monaghan { alpha, beta } = self.viscosity
        {
            for (name, v) in [("viscosity.alpha", alpha), ("viscosity.beta", beta)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(name, format!("must be a finite number ≥ 0, got {v}")));
                }
            }
        }
        if let Some(g) = &self.gravity {
            g.options(KernelChoice::M4)?;
            if !(g.theta.is_finite() && g.theta >= 0.0 && g.theta < 1.5) {
                return Err(bad(
                    "gravity.theta",
                    format!("must be in [0, 1.5), got {}", g.theta),
                ));
            }
            positive_above("gravity.constant", g.constant, 0.0)?;
            if self.boundary.periodic.iter().any(|&p| p) {
                return Err(bad("gravity", "self-gravity needs open boundaries: periodic gravity (Ewald sums) is not implemented".into()));
            }
        }
        if let Some(r) = &self.relaxation {
            positive_above("relaxation.damping_time", r.damping_time, 0.0)?;
            if !matches!(self.eos, EosSection::Ideal { .. }) {
                return Err(bad(
                    "eos.kind",
                    "relaxation holds u on each particle's entropy, which needs kind = \"ideal\""
                        .into(),
                ));
            }
        }
        if let InitialSection::Star(spec) = &self.initial {
            spec.validate("initial")?;
            if !matches!(self.eos, EosSection::Ideal { gamma } if gamma == spec.gamma) {
                return Err(bad(
                    "eos.gamma",
                    format!(
                        "a star needs kind = \"ideal\" with the star's gamma = {}",
                        spec.gamma
                    ),
                ));
            }
        }
        if let InitialSection::Collision {
            star,
            star2,
            relax_time,
            damping_time,
            periastron,
            separation,
            vinf,
            eccentricity,
            circular,
        } = &self.initial
        {
            star.validate("initial.star")?;
            if let Some(s2) = star2 {
                s2.validate("initial.star2")?;
                if s2.gamma != star.gamma {
                    return Err(bad(
                        "initial.star2.gamma",
                        "both stars need the same gamma (one EOS)".into(),
                    ));
                }
            }
            if !matches!(self.eos, EosSection::Ideal { gamma } if gamma == star.gamma) {
                return Err(bad(
                    "eos.gamma",
                    format!(
                        "a collision needs kind = \"ideal\" with the stars' gamma = {}",
                        star.gamma
                    ),
                ));
            }
            if self.gravity.is_none() {
                return Err(bad(
                    "gravity",
                    "a collision needs self-gravity: add a [gravity] section".into(),
                ));
            }
            if !(relax_time.is_finite() && *relax_time >= 0.0) {
                return Err(bad(
                    "initial.relax_time",
                    format!("must be a finite number ≥ 0, got {relax_time}"),
                ));
            }
            positive_above("initial.damping_time", *damping_time, 0.0)?;
            positive_above("initial.separation", *separation, 0.0)?;
            if vinf.is_some() && eccentricity.is_some() {
                return Err(bad(
                    "initial.vinf",
                    "give vinf or eccentricity, not both".into(),
                ));
            }
            if *circular {
                if vinf.is_some() || eccentricity.is_some() {
                    return Err(bad(
                        "initial.circular",
                        "a circular orbit takes neither vinf nor eccentricity".into(),
                    ));
                }
            } else {
                positive_above("initial.periastron", *periastron, 0.0)?;
                if let Some(v) = vinf {
                    if !(v.is_finite() && *v >= 0.0) {
                        return Err(bad(
                            "initial.vinf",
                            format!("must be a finite number ≥ 0, got {v}"),
                        ));
                    }
                }
            }
        }
        if let InitialSection::Evrard {
            lattice,
            resolution,
            mass,
            radius,
            internal_energy,
        } = &self.initial
        {
            lattice
                .parse::<crate::setup::lattice::LatticeKind>()
                .map_err(|e| bad("initial.lattice", e.to_string()))?;
            if *resolution == 0 {
                return Err(bad("initial.resolution", "must be at least 1".into()));
            }
            positive_above("initial.mass", *mass, 0.0)?;
            positive_above("initial.radius", *radius, 0.0)?;
            if !(internal_energy.is_finite() && *internal_energy >= 0.0) {
                return Err(bad(
                    "initial.internal_energy",
                    format!("must be a finite number ≥ 0, got {internal_energy}"),
                ));
            }
            if self.gravity.is_none() {
                return Err(bad(
                    "gravity",
                    "an Evrard collapse needs self-gravity: add a [gravity] section".into(),
                ));
            }
            if !matches!(self.eos, EosSection::Ideal { .. }) {
                return Err(bad(
                    "eos.kind",
                    "an Evrard collapse needs kind = \"ideal\"".into(),
                ));
            }
        }
        let b = &self.boundary;
        let needs_box = b.periodic.iter().any(|&p| p)
            || matches!(
                self.initial,
                InitialSection::Lattice { .. }
                    | InitialSection::ShockTube { .. }
                    | InitialSection::Sedov { .. }
                    | InitialSection::Gresho { .. }
            );
        if matches!(self.initial, InitialSection::ShockTube { .. }) {
            if b.periodic != [true; 3] {
                return Err(bad("boundary.periodic", "a shock tube needs a box periodic in every axis: periodic = [true, true, true]".into()));
            }
            if !matches!(self.eos, EosSection::Ideal { .. }) {
                return Err(bad(
                    "eos.kind",
                    "a shock tube needs kind = \"ideal\"".into(),
                ));
            }
        }
        if matches!(self.initial, InitialSection::Sedov { .. })
            && !matches!(self.eos, EosSection::Ideal { .. })
        {
            return Err(bad(
                "eos.kind",
                "a Sedov blast needs kind = \"ideal\"".into(),
            ));
        }
        if matches!(self.initial, InitialSection::Gresho { .. }) {
            if b.periodic != [true; 3] {
                return Err(bad("boundary.periodic", "a Gresho vortex needs a box periodic in every axis: periodic = [true, true, true]".into()));
            }
            if !matches!(self.eos, EosSection::Ideal { .. }) {
                return Err(bad(
                    "eos.kind",
                    "a Gresho vortex needs kind = \"ideal\"".into(),
                ));
            }
        }
        if matches!(self.initial, InitialSection::Noh { .. }) {
            if b.periodic.iter().any(|&p| p) {
                return Err(bad("boundary.periodic", "a Noh implosion has open boundaries: leave out [boundary] periodic (or set it to [false, false, false])".into()));
            }
            if !matches!(self.eos, EosSection::Ideal { .. }) {
                return Err(bad(
                    "eos.kind",
                    "a Noh implosion needs kind = \"ideal\"".into(),
                ));
            }
        }
        match (b.lo, b.hi) {
            (Some(lo), Some(hi)) => {
                for k in 0..3 {
                    if !(lo[k].is_finite() && hi[k].is_finite() && hi[k] > lo[k]) {
                        return Err(bad("boundary.hi", format!("every component must be finite and above boundary.lo (axis {k}: lo = {}, hi = {})", lo[k], hi[k])));
                    }
                }
            }
            (None, None) if !needs_box => {}
            _ => return Err(bad("boundary", "periodic axes and lattice initial conditions need both boundary.lo and boundary.hi".into())),
        }
        if let InitialSection::Lattice {
            lattice,
            particles,
            density,
            internal_energy,
        } = &self.initial
        {
            lattice
                .parse::<crate::setup::lattice::LatticeKind>()
                .map_err(|e| bad("initial.lattice", e.to_string()))?;
            if *particles == 0 {
                return Err(bad("initial.particles", "must be at least 1".into()));
            }
            positive_above("initial.density", *density, 0.0)?;
            if !(internal_energy.is_finite() && *internal_energy >= 0.0) {
                return Err(bad(
                    "initial.internal_energy",
                    format!("must be a finite number ≥ 0, got {internal_energy}"),
                ));
            }
        }
        if let InitialSection::Sedov {
            lattice,
            resolution,
            density,
            background_pressure,
            energy,
            injection_radius,
        } = &self.initial
        {
            lattice
                .parse::<crate::setup::lattice::LatticeKind>()
                .map_err(|e| bad("initial.lattice", e.to_string()))?;
            if *resolution == 0 {
                return Err(bad("initial.resolution", "must be at least 1".into()));
            }
            positive_above("initial.density", *density, 0.0)?;
            positive_above("initial.energy", *energy, 0.0)?;
            if !(background_pressure.is_finite() && *background_pressure >= 0.0) {
                return Err(bad(
                    "initial.background_pressure",
                    format!("must be a finite number ≥ 0, got {background_pressure}"),
                ));
            }
            positive_above("initial.injection_radius", *injection_radius, 0.0)?;
        }
        if let InitialSection::Gresho {
            lattice,
            resolution,
            density,
            background_pressure,
        } = &self.initial
        {
            lattice
                .parse::<crate::setup::lattice::LatticeKind>()
                .map_err(|e| bad("initial.lattice", e.to_string()))?;
            if *resolution == 0 {
                return Err(bad("initial.resolution", "must be at least 1".into()));
            }
            positive_above("initial.density", *density, 0.0)?;
            if !(background_pressure.is_finite() && *background_pressure >= 0.0) {
                return Err(bad(
                    "initial.background_pressure",
                    format!("must be a finite number ≥ 0, got {background_pressure}"),
                ));
            }
        }
        if let InitialSection::Noh {
            lattice,
            resolution,
            radius,
            density,
            speed,
            background_pressure,
        } = &self.initial
        {
            lattice
                .parse::<crate::setup::lattice::LatticeKind>()
                .map_err(|e| bad("initial.lattice", e.to_string()))?;
            if *resolution == 0 {
                return Err(bad("initial.resolution", "must be at least 1".into()));
            }
            positive_above("initial.radius", *radius, 0.0)?;
            positive_above("initial.density", *density, 0.0)?;
            positive_above("initial.speed", *speed, 0.0)?;
            if !(background_pressure.is_finite() && *background_pressure >= 0.0) {
                return Err(bad(
                    "initial.background_pressure",
                    format!("must be a finite number ≥ 0, got {background_pressure}"),
                ));
            }
        }
        Ok(())
    }
}

fn bad(name: &str, message: String) -> Error {
    Error::InvalidParameter {
        name: name.into(),
        message,
    }
}

fn positive_above(name: &str, v: f64, floor: f64) -> Result<()> {
    if v.is_finite() && v > floor {
        Ok(())
    } else {
        Err(bad(
            name,
            format!("must be a finite number > {floor}, got {v}"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[run]
end_time = 0.2
output_interval = 0.05

[eos]
kind = "ideal"
gamma = 1.4

[boundary]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 0.1, 0.1]
periodic = [false, true, true]

[initial]
kind = "lattice"
lattice = "fcc"
particles = 1000
internal_energy = 1.5
"#;

    fn parse(text: &str) -> Result<RunParameters> {
        RunParameters::from_toml(text, Path::new("p.toml"))
    }

    #[test]
    fn good_file_and_defaults() {
        let p = parse(GOOD).unwrap();
        assert_eq!(p.sph.neighbours, 48);
        assert_eq!(p.run.courant, 0.3);
        assert_eq!(
            p.viscosity,
            ViscositySection::Balsara {
                alpha: 1.0,
                beta: 2.0
            }
        );
        assert_eq!(p.eos, EosSection::Ideal { gamma: 1.4 });
        assert_eq!(p.kernel().unwrap(), KernelChoice::M4);
    }

    #[test]
    fn unknown_key_names_key_and_line() {
        let text = GOOD.replace("gamma = 1.4", "gamma = 1.4\ngama = 2");
        match parse(&text) {
            Err(Error::Parse { line, message, .. }) => {
                assert!(message.contains("gama"), "{message}");
                // Tables read through a `kind` tag report the line of their header, `[eos]`.
                assert_eq!(line, 6);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn wrong_type_is_a_parse_error() {
        let text = GOOD.replace("end_time = 0.2", "end_time = \"soon\"");
        assert!(matches!(parse(&text), Err(Error::Parse { line: 3, .. })));
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        for (from, to, key) in [
            ("end_time = 0.2", "end_time = -1.0", "run.end_time"),
            ("gamma = 1.4", "gamma = 1.0", "eos.gamma"),
            (
                "output_interval = 0.05",
                "output_interval = 0.0",
                "run.output_interval",
            ),
            (
                "internal_energy = 1.5",
                "internal_energy = -0.5",
                "initial.internal_energy",
            ),
            (
                "lattice = \"fcc\"",
                "lattice = \"diamond\"",
                "initial.lattice",
            ),
            (
                "hi = [1.0, 0.1, 0.1]",
                "hi = [1.0, 0.1, -0.1]",
                "boundary.hi",
            ),
        ] {
            let text = GOOD.replace(from, to);
            match parse(&text) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key),
                other => panic!("{to}: {other:?}"),
            }
        }
        let text = GOOD.replace("[run]", "[sph]\nkernel = \"gauss\"\n\n[run]");
        assert!(
            matches!(parse(&text), Err(Error::InvalidParameter { name, .. }) if name == "sph.kernel")
        );
    }

    const COLLISION: &str = r#"
[run]
end_time = 1.0
output_interval = 0.5

[eos]
kind = "ideal"
gamma = 1.6666666666666667

[gravity]
solver = "tree"

[initial]
kind = "collision"
star = { profile = { kind = "polytrope", n = 1.5 }, particles = 500 }
periastron = 0.25
separation = 3.0
"#;

    #[test]
    fn gravity_relaxation_star_and_collision_sections() {
        let p = parse(COLLISION).unwrap();
        let g = p.gravity.as_ref().unwrap();
        assert_eq!((g.theta, g.constant), (0.5, 1.0));
        match &p.initial {
            InitialSection::Collision {
                star,
                star2,
                relax_time,
                damping_time,
                vinf,
                eccentricity,
                circular,
                ..
            } => {
                assert_eq!(star.particles, 500);
                assert!(
                    star2.is_none()
                        && *relax_time == 0.0
                        && *damping_time == 1.0
                        && vinf.is_none()
                        && eccentricity.is_none()
                        && !circular
                );
            }
            other => panic!("{other:?}"),
        }
        let star = COLLISION.replace("kind = \"collision\"\nstar = { profile = { kind = \"polytrope\", n = 1.5 }, particles = 500 }\nperiastron = 0.25\nseparation = 3.0", "kind = \"star\"\nparticles = 500\nprofile = { kind = \"polytrope\", n = 3.0 }");
        let star = star.replace("[initial]", "[relaxation]\ndamping_time = 0.5\n\n[initial]");
        let p = parse(&star).unwrap();
        assert_eq!(p.relaxation, Some(RelaxationSection { damping_time: 0.5 }));
        assert!(matches!(p.initial, InitialSection::Star(_)));
        for (from, to, key) in [
            ("solver = \"tree\"", "solver = \"fmm\"", "gravity.solver"),
            ("solver = \"tree\"", "theta = -0.1", "gravity.theta"),
            ("solver = \"tree\"", "constant = 0.0", "gravity.constant"),
            ("n = 1.5", "n = 5.0", "initial.star.profile.n"),
            ("particles = 500", "particles = 0", "initial.star.particles"),
            (
                "separation = 3.0",
                "separation = -3.0",
                "initial.separation",
            ),
            (
                "periastron = 0.25",
                "periastron = 0.25\nvinf = 0.1\neccentricity = 1.2",
                "initial.vinf",
            ),
            ("gamma = 1.6666666666666667", "gamma = 1.4", "eos.gamma"),
        ] {
            let text = COLLISION.replace(from, to);
            match parse(&text) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key, "{to}"),
                other => panic!("{to}: {other:?}"),
            }
        }
        let no_gravity = COLLISION.replace("[gravity]\nsolver = \"tree\"\n", "");
        assert!(
            matches!(parse(&no_gravity), Err(Error::InvalidParameter { name, .. }) if name == "gravity")
        );
        let periodic = COLLISION.replace("[initial]", "[boundary]\nlo = [-5.0, -5.0, -5.0]\nhi = [5.0, 5.0, 5.0]\nperiodic = [true, false, false]\n\n[initial]");
        assert!(
            matches!(parse(&periodic), Err(Error::InvalidParameter { name, .. }) if name == "gravity")
        );
        let relax = COLLISION.replace("[initial]", "[relaxation]\ndamping_time = 0.0\n\n[initial]");
        assert!(
            matches!(parse(&relax), Err(Error::InvalidParameter { name, .. }) if name == "relaxation.damping_time")
        );
        let unknown = COLLISION.replace("solver = \"tree\"", "solver = \"tree\"\nopening = 0.3");
        assert!(matches!(parse(&unknown), Err(Error::Parse { .. })));
    }
}
