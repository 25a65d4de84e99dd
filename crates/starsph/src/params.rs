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
//! max_snapshots = 100000   # end_time / output_interval + 1 may not exceed it
//! checkpoint_interval = 600 # wall-clock seconds between checkpoints; 0: no checkpoints
//!
//! [sph]
//! neighbours = 48
//! kernel = "m4"            # m4 | m4-table | wendland-c4
//! smoothing = "exact"      # exact | starcrash
//!
//! [eos]
//! kind = "ideal"           # ideal (gamma) | isothermal (sound_speed) | polytropic (k, gamma)
//! gamma = 1.4              # | gas-radiation (mu, or X, Y, Z; neither: each particle's μ)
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
//!
//! [output]
//! format = "sph"           # sph (out0000.sph, …) | hdf5 (out0000.hdf5, …; feature `hdf5`)
//! ```

use crate::budget::MemoryBudget;
use crate::error::{Error, Result};
use crate::kernel::KernelChoice;
use crate::math::Vec3;
use serde::Deserialize;
use std::path::Path;

/// The whole parameter file.
#[derive(Clone, Deserialize, PartialEq)]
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
    /// How snapshots are written (StarSmasher `.sph` when the section is absent).
    #[serde(default)]
    pub output: OutputSection,
    /// `[[point_masses]]`: point masses added to the initial conditions, whatever they are
    /// (none when absent).
    #[serde(default)]
    pub point_masses: Vec<PointMassEntry>,
}

/// One `[[point_masses]]` entry: a point mass added to the initial conditions
/// ([`crate::point_mass::PointMasses`]). They need `[gravity]` and open boundaries.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PointMassEntry {
    /// Mass (> 0).
    pub mass: f64,
    /// Position.
    pub position: Vec3,
    /// Velocity (default 0).
    #[serde(default)]
    pub velocity: Vec3,
    /// Softening length ε (> 0): the kernel's h of the point mass.
    pub softening: f64,
    /// Accretion radius (≥ 0; default 0: it accretes nothing).
    #[serde(default)]
    pub accretion_radius: f64,
}

impl std::fmt::Debug for RunParameters {
    /// As derived, except that `output` is left out while it is the default, so that the
    /// canonical parameters of a checkpoint ([`crate::checkpoint::canonical_parameters`]) of a
    /// run without an `[output]` section are those of earlier versions.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("RunParameters");
        d.field("run", &self.run)
            .field("sph", &self.sph)
            .field("eos", &self.eos)
            .field("viscosity", &self.viscosity)
            .field("boundary", &self.boundary)
            .field("gravity", &self.gravity)
            .field("relaxation", &self.relaxation)
            .field("initial", &self.initial);
        if self.output != OutputSection::default() {
            d.field("output", &self.output);
        }
        if !self.point_masses.is_empty() {
            d.field("point_masses", &self.point_masses);
        }
        d.finish()
    }
}

/// `[output]`: the format of the snapshots a run writes.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// `sph` (the default) or `hdf5`.
    #[serde(default)]
    pub format: SnapshotFormat,
}

/// The file format of a run's snapshots.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SnapshotFormat {
    /// StarSmasher `out0000.sph`, … (`docs/FORMATS.md` §1).
    #[default]
    Sph,
    /// HDF5 in the GADGET/SWIFT layout, `out0000.hdf5`, … (`docs/FORMATS.md` §2); needs the
    /// feature `hdf5`.
    Hdf5,
}

impl SnapshotFormat {
    /// The file extension of the snapshots, without the dot.
    pub const fn extension(self) -> &'static str {
        match self {
            SnapshotFormat::Sph => "sph",
            SnapshotFormat::Hdf5 => "hdf5",
        }
    }
}

/// `[gravity]`: kernel-softened self-gravity (see [`crate::gravity`]), softened by the `[sph]`
/// kernel with each particle's h.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GravitySection {
    /// `tree` (Barnes–Hut, the default) or `direct` (O(N²)).
    #[serde(default)]
    pub solver: crate::gravity::SolverKind,
    /// Opening angle θ of the tree.
    #[serde(default = "default_theta")]
    pub theta: f64,
    /// The gravitational constant G (1 in code units).
    #[serde(default = "one")]
    pub constant: f64,
}

fn default_theta() -> f64 {
    crate::gravity::DEFAULT_OPENING_ANGLE
}
fn one() -> f64 {
    1.0
}

impl GravitySection {
    /// The solver options, with the `[sph]` kernel as the softening.
    pub fn options(&self, kernel: KernelChoice) -> crate::gravity::GravityOptions {
        crate::gravity::GravityOptions {
            solver: self.solver,
            opening_angle: self.theta,
            gravitational_constant: self.constant,
            kernel,
        }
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
    /// Largest number of snapshots a run may write: [`RunParameters::validate`] refuses a run
    /// whose `end_time / output_interval + 1` exceeds it, so that no interval can fill the disk.
    #[serde(default = "default_max_snapshots")]
    pub max_snapshots: u64,
    /// Wall-clock seconds between the checkpoints of a run (`checkpoint.bin` in the output
    /// folder, see [`crate::checkpoint`]); 0 writes none. The checkpoints do not change the
    /// run's outputs, and a checkpoint made with another value resumes all the same.
    #[serde(default = "default_checkpoint_interval")]
    pub checkpoint_interval: f64,
}

impl RunSection {
    /// The snapshots the run writes, the first at t = 0 included: ⌈end_time / output_interval⌉ + 1
    /// (a float, so that no ratio overflows).
    pub fn snapshot_count(&self) -> f64 {
        (self.end_time / self.output_interval).ceil() + 1.0
    }
}

fn default_courant() -> f64 {
    0.3
}
fn default_max_steps() -> u64 {
    1_000_000
}
fn default_max_snapshots() -> u64 {
    100_000
}
fn default_checkpoint_interval() -> f64 {
    600.0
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
    /// Kernel (`m4`, `m4-table`, `wendland-c4`).
    #[serde(default)]
    pub kernel: KernelChoice,
    /// Smoothing-length mode (the gather-scatter formulation; grad-h solves h with ρ).
    #[serde(default)]
    pub smoothing: SmoothingMode,
    /// `gather-scatter` or `grad-h`; when not given, [`SphSection::formulation_for`] chooses.
    #[serde(default)]
    pub formulation: Option<crate::hydro::Formulation>,
    /// `own-pressure` (default) or `symmetric`.
    #[serde(default)]
    pub energy_equation: crate::hydro::EnergyEquation,
}

impl SphSection {
    /// The formulation of a run: the one given, else the default for a run with or without
    /// self-gravity ([`default_formulation`]).
    pub fn formulation_for(&self, self_gravity: bool) -> crate::hydro::Formulation {
        self.formulation
            .unwrap_or_else(|| default_formulation(self_gravity))
    }
}

/// The formulation a run uses when `[sph] formulation` is not given: grad-h with self-gravity
/// (it conserves energy with the softened gravity; docs/VALIDATION.md), gather-scatter without.
pub fn default_formulation(self_gravity: bool) -> crate::hydro::Formulation {
    if self_gravity {
        crate::hydro::Formulation::GradH
    } else {
        crate::hydro::Formulation::GatherScatter
    }
}

fn default_neighbours() -> usize {
    48
}

impl Default for SphSection {
    fn default() -> Self {
        SphSection {
            neighbours: default_neighbours(),
            kernel: KernelChoice::M4,
            smoothing: SmoothingMode::Exact,
            formulation: None,
            energy_equation: crate::hydro::EnergyEquation::default(),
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
    /// Ideal gas plus radiation (StarSmasher `neos = 1`), μ from `mu`, from `X`, `Y`, `Z` (full
    /// ionisation) or, with neither, from each particle.
    #[serde(alias = "gas_radiation")]
    GasRadiation {
        /// One mean molecular weight for every particle (> 0).
        #[serde(default)]
        mu: Option<f64>,
        /// Hydrogen mass fraction.
        #[serde(default, rename = "X")]
        x: Option<f64>,
        /// Helium mass fraction.
        #[serde(default, rename = "Y")]
        y: Option<f64>,
        /// Metal mass fraction.
        #[serde(default, rename = "Z")]
        z: Option<f64>,
    },
}

impl EosSection {
    /// The one μ of a `gas-radiation` section that sets `mu` or `X`, `Y`, `Z`; `None` when the
    /// particles' own μ are used, and for the other kinds.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `eos.mu` for a μ that is not finite and > 0, or given
    /// together with `X`, `Y`, `Z`; naming `eos.X`, `eos.Y` or `eos.Z` for a fraction that is
    /// missing (when another is given) or out of [0, 1], and `eos.Z` when they do not add up to 1.
    pub fn fixed_mean_molecular_weight(&self) -> Result<Option<f64>> {
        let EosSection::GasRadiation { mu, x, y, z } = *self else {
            return Ok(None);
        };
        let fractions = [("X", x), ("Y", y), ("Z", z)];
        let any = fractions.iter().any(|(_, v)| v.is_some());
        match (mu, any) {
            (Some(_), true) => Err(bad(
                "eos.mu",
                "give either mu or the mass fractions X, Y, Z, not both".into(),
            )),
            (Some(mu), false) => {
                positive_above("eos.mu", mu, 0.0)?;
                Ok(Some(mu))
            }
            (None, true) => {
                if let Some((name, _)) = fractions.iter().find(|(_, v)| v.is_none()) {
                    return Err(bad(
                        &format!("eos.{name}"),
                        "X, Y and Z are needed together (mass fractions of H, He and metals)"
                            .into(),
                    ));
                }
                crate::eos::fully_ionised_mu(x.unwrap_or(0.0), y.unwrap_or(0.0), z.unwrap_or(0.0))
                    .map(Some)
                    .map_err(|e| match e {
                        Error::InvalidParameter { name, message } => Error::InvalidParameter {
                            name: format!("eos.{name}"),
                            message,
                        },
                        other => other,
                    })
            }
            (None, false) => Ok(None),
        }
    }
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

/// `[initial]`: one typed set-up per `kind` (see [`crate::setup::InitialConditions`]).
pub type InitialSection = crate::setup::InitialConditions;

impl RunParameters {
    /// Parses TOML text; `path` names the file in errors.
    ///
    /// # Errors
    /// [`Error::Parse`] (with the line) for TOML syntax, an unknown key or a wrong type;
    /// [`Error::InvalidParameter`] naming the key (`sph.kernel`, `initial.lattice`, …) for a bad
    /// choice or an out-of-range value.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let params: RunParameters = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(0, |s| {
                text[..s.start.min(text.len())].matches('\n').count() + 1
            });
            match decode_bad_choice(e.message()) {
                Some((key, message)) => {
                    let table = table_at_line(text, line);
                    Error::InvalidParameter {
                        name: if table.is_empty() {
                            key.to_string()
                        } else {
                            format!("{table}.{key}")
                        },
                        message: message.to_string(),
                    }
                }
                None => Error::Parse {
                    path: path.to_path_buf(),
                    line,
                    message: e.message().to_string(),
                },
            }
        })?;
        params.validate()?;
        Ok(params)
    }

    /// Reads and parses a parameter file of at most
    /// [`MAX_PARAMETER_FILE_BYTES`](crate::io::limits::MAX_PARAMETER_FILE_BYTES) (16 MiB); a UTF-8
    /// byte-order mark at its start is skipped.
    ///
    /// # Errors
    /// Those of [`crate::io::limits::read_text`] (a file that cannot be read, is not UTF-8, is
    /// larger than the limit or has CR-only line endings), then those of [`Self::from_toml`].
    pub fn read(path: &Path) -> Result<Self> {
        let text = crate::io::limits::read_text(
            path,
            crate::io::limits::MAX_PARAMETER_FILE_BYTES,
            "a parameter file",
        )?;
        Self::from_toml(&text, path)
    }

    /// γ of the `[eos]`, which must be an ideal gas for `what` (e.g. "a shock tube").
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `eos.kind` for another EOS.
    pub fn ideal_gamma(&self, what: &str) -> Result<f64> {
        match self.eos {
            EosSection::Ideal { gamma } => Ok(gamma),
            _ => Err(bad("eos.kind", format!("{what} needs kind = \"ideal\""))),
        }
    }

    /// The `[boundary]` box, which `what` (e.g. "a lattice") needs.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `boundary` when `lo` or `hi` is missing.
    pub fn boundary_box(&self, what: &str) -> Result<crate::math::Aabb> {
        match (self.boundary.lo, self.boundary.hi) {
            (Some(lo), Some(hi)) => Ok(crate::math::Aabb { lo, hi }),
            _ => Err(bad(
                "boundary",
                format!("{what} needs boundary.lo and boundary.hi"),
            )),
        }
    }

    /// The point masses of `[[point_masses]]`, in their order (star tag 0).
    pub fn point_masses(&self) -> crate::point_mass::PointMasses {
        let mut pm = crate::point_mass::PointMasses::new();
        for e in &self.point_masses {
            pm.push(e.position, e.velocity, e.mass, e.softening);
            let k = pm.len() - 1;
            pm.accretion_radius[k] = e.accretion_radius;
        }
        pm
    }

    /// G of `[gravity]` (1 without the section).
    pub fn gravitational_constant(&self) -> f64 {
        self.gravity.as_ref().map_or(1.0, |g| g.constant)
    }

    /// Checks every value's range; the error names the key. The sections first, then the
    /// set-up of `[initial]` ([`crate::setup::SetUp::validate`]), which checks its own keys and
    /// what it needs of the other sections, then the particles it makes against the process-wide
    /// memory budget ([`MemoryBudget::process`]); see [`validate_with`](Self::validate_with).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the key; [`Error::Budget`] for a run over a budget.
    pub fn validate(&self) -> Result<()> {
        self.validate_with(&MemoryBudget::process()?)
    }

    /// [`validate`](Self::validate) with the memory budget `budget`. Besides the ranges it
    /// refuses, before anything is allocated or written:
    /// - more snapshots than `run.max_snapshots` ([`RunSection::snapshot_count`]), naming
    ///   `run.output_interval` and `run.max_snapshots`;
    /// - more outputs than `run.max_steps` steps can reach (each output ends a step), naming
    ///   `run.max_steps`;
    /// - a set-up whose particles need more memory than `budget`
    ///   ([`crate::setup::check_budget`]), naming the key that sets their count.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the key; [`Error::Budget`] for a run over a budget.
    pub fn validate_with(&self, budget: &MemoryBudget) -> Result<()> {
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
        if !(r.checkpoint_interval.is_finite() && r.checkpoint_interval >= 0.0) {
            return Err(bad(
                "run.checkpoint_interval",
                format!(
                    "must be a finite number of seconds ≥ 0 (0: no checkpoints), got {}",
                    r.checkpoint_interval
                ),
            ));
        }
        if r.max_steps == 0 {
            return Err(bad("run.max_steps", "must be at least 1".into()));
        }
        if r.max_snapshots == 0 {
            return Err(bad("run.max_snapshots", "must be at least 1".into()));
        }
        let snapshots = r.snapshot_count();
        if !(snapshots <= r.max_snapshots as f64) {
            return Err(Error::Budget {
                name: "run.output_interval".into(),
                value: format!("{:?}", r.output_interval),
                message: format!(
                    "with run.end_time = {:?} makes {} snapshots, more than run.max_snapshots = {} \
                     (raise run.output_interval, or run.max_snapshots if the disk can hold them)",
                    r.end_time,
                    format_count(snapshots),
                    r.max_snapshots
                ),
            });
        }
        // Every output but the first ends a step, so the run needs at least that many steps.
        if snapshots - 1.0 > r.max_steps as f64 {
            return Err(Error::Budget {
                name: "run.max_steps".into(),
                value: r.max_steps.to_string(),
                message: format!(
                    "is fewer than the {} steps that run.end_time = {:?} needs at one step per \
                     run.output_interval = {:?} (raise run.max_steps or run.output_interval)",
                    format_count(snapshots - 1.0),
                    r.end_time,
                    r.output_interval
                ),
            });
        }
        if self.sph.neighbours < 2 {
            return Err(bad(
                "sph.neighbours",
                format!("must be at least 2, got {}", self.sph.neighbours),
            ));
        }
        if self.sph.formulation_for(self.gravity.is_some()) == crate::hydro::Formulation::GradH
            && self.sph.smoothing == SmoothingMode::Starcrash
        {
            return Err(bad(
                "sph.smoothing",
                "the grad-h formulation solves h with ρ; the StarCrash update needs \
                 formulation = \"gather-scatter\""
                    .into(),
            ));
        }
        match self.eos {
            EosSection::Ideal { gamma } => positive_above("eos.gamma", gamma, 1.0)?,
            EosSection::Isothermal { sound_speed } => {
                positive_above("eos.sound_speed", sound_speed, 0.0)?
            }
            EosSection::Polytropic { k, gamma } => {
                positive_above("eos.k", k, 0.0)?;
                positive_above("eos.gamma", gamma, 1.0)?;
            }
            EosSection::GasRadiation { .. } => {
                self.eos.fixed_mean_molecular_weight()?;
            }
        }
        if let ViscositySection::Balsara { alpha, beta }
        | ViscositySection::Monaghan { alpha, beta } = self.viscosity
        {
            non_negative("viscosity.alpha", alpha)?;
            non_negative("viscosity.beta", beta)?;
        }
        if let Some(g) = &self.gravity {
            crate::gravity::check_opening_angle("gravity.theta", g.theta)?;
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
        let b = &self.boundary;
        match (b.lo, b.hi) {
            (Some(lo), Some(hi)) => {
                for k in 0..3 {
                    if !(lo[k].is_finite() && hi[k].is_finite() && hi[k] > lo[k]) {
                        return Err(bad("boundary.hi", format!("every component must be finite and above boundary.lo (axis {k}: lo = {}, hi = {})", lo[k], hi[k])));
                    }
                }
            }
            (None, None) if !b.periodic.iter().any(|&p| p) => {}
            _ => return Err(bad("boundary", "periodic axes and lattice initial conditions need both boundary.lo and boundary.hi".into())),
        }
        if self.output.format == SnapshotFormat::Hdf5 && !cfg!(feature = "hdf5") {
            return Err(bad(
                "output.format",
                "\"hdf5\" needs a starsph built with the feature hdf5 \
                 (`cargo build --release --features hdf5`)"
                    .into(),
            ));
        }
        self.validate_point_masses()?;
        crate::setup::SetUp::validate(self.initial.set_up(), self)?;
        crate::setup::check_budget(self, budget)
    }

    /// The checks of `[[point_masses]]`: each key's range (the error names it as
    /// `point_masses[i].key`, i from 0), and `[gravity]` with open boundaries when there are any.
    fn validate_point_masses(&self) -> Result<()> {
        for (i, e) in self.point_masses.iter().enumerate() {
            let key = |k: &str| format!("point_masses[{i}].{k}");
            positive_above(&key("mass"), e.mass, 0.0)?;
            positive_above(&key("softening"), e.softening, 0.0)?;
            non_negative(&key("accretion_radius"), e.accretion_radius)?;
            for (name, v) in [("position", e.position), ("velocity", e.velocity)] {
                if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                    return Err(bad(
                        &key(name),
                        format!("every component must be finite, got {x}"),
                    ));
                }
            }
        }
        if !self.point_masses.is_empty() {
            if self.gravity.is_none() {
                return Err(bad(
                    "gravity",
                    "[[point_masses]] need self-gravity: add a [gravity] section".into(),
                ));
            }
            if self.boundary.periodic.iter().any(|&p| p) {
                return Err(bad(
                    "point_masses",
                    "point masses need open boundaries".into(),
                ));
            }
        }
        Ok(())
    }
}

/// A count for an error message: exact below 10¹⁵, else in scientific notation.
fn format_count(n: f64) -> String {
    if n < 1e15 {
        format!("{n}")
    } else {
        format!("{n:.3e}")
    }
}

/// The error of a bad parameter `name`.
pub(crate) fn bad(name: &str, message: String) -> Error {
    Error::InvalidParameter {
        name: name.into(),
        message,
    }
}

/// Checks that `v` is finite and above `floor`; the error names `name`.
pub(crate) fn positive_above(name: &str, v: f64, floor: f64) -> Result<()> {
    if v.is_finite() && v > floor {
        Ok(())
    } else {
        Err(bad(
            name,
            format!("must be a finite number > {floor}, got {v}"),
        ))
    }
}

/// Checks that `v` is finite and ≥ 0; the error names `name`.
pub(crate) fn non_negative(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(name, format!("must be a finite number ≥ 0, got {v}")))
    }
}

/// Checks that a count is at least 1; the error names `name`.
pub(crate) fn at_least_one(name: &str, n: usize) -> Result<()> {
    if n == 0 {
        Err(bad(name, "must be at least 1".into()))
    } else {
        Ok(())
    }
}

/// How a choice that failed its `FromStr` reports itself through serde: `bad value of `KEY`: MESSAGE`,
/// which [`RunParameters::from_toml`] turns back into [`Error::InvalidParameter`] naming
/// `TABLE.KEY`.
const BAD_CHOICE: &str = "bad value of `";

fn encode_bad_choice(e: Error) -> String {
    match e {
        Error::InvalidParameter { name, message } => format!("{BAD_CHOICE}{name}`: {message}"),
        e => e.to_string(),
    }
}

fn decode_bad_choice(message: &str) -> Option<(&str, &str)> {
    message.strip_prefix(BAD_CHOICE)?.split_once("`: ")
}

/// The table (`[name]` header) that line `line` (1-based) of `text` lies in; empty before the
/// first header or when the line is unknown (0).
fn table_at_line(text: &str, line: usize) -> String {
    text.lines()
        .take(line)
        .filter_map(|l| {
            let t = l.trim();
            let t = t.strip_prefix('[')?;
            let end = t.find(']')?;
            Some(t[..end].trim_matches(|c| c == '[' || c == ' ').to_string())
        })
        .last()
        .unwrap_or_default()
}

/// `Deserialize` for the choices written as a name (`kernel = "m4"`, `solver = "tree"`,
/// `lattice = "fcc"`): through their `FromStr`, the one parser of each name, so that the TOML
/// file, the command line and the library accept the same spellings.
macro_rules! deserialize_by_name {
    ($($t:ty),* $(,)?) => {
        $(
            impl<'de> Deserialize<'de> for $t {
                fn deserialize<D: serde::Deserializer<'de>>(
                    d: D,
                ) -> std::result::Result<Self, D::Error> {
                    let name = String::deserialize(d)?;
                    name.parse::<$t>()
                        .map_err(|e| serde::de::Error::custom(encode_bad_choice(e)))
                }
            }
        )*
    };
}

deserialize_by_name!(
    KernelChoice,
    crate::hydro::Formulation,
    crate::hydro::EnergyEquation,
    crate::gravity::SolverKind,
    crate::setup::lattice::LatticeKind,
);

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
        assert_eq!(p.sph.kernel, KernelChoice::M4);
    }

    #[test]
    fn output_format_defaults_to_sph_and_is_checked() {
        let p = parse(GOOD).unwrap();
        assert_eq!(p.output.format, SnapshotFormat::Sph);
        // The default section leaves the canonical (checkpoint) form as it was.
        assert!(!format!("{p:#?}").contains("OutputSection"));
        let sph = parse(&format!("{GOOD}\n[output]\nformat = \"sph\"\n")).unwrap();
        assert_eq!(sph, p);
        let hdf5 = parse(&format!("{GOOD}\n[output]\nformat = \"hdf5\"\n"));
        if cfg!(feature = "hdf5") {
            let hdf5 = hdf5.unwrap();
            assert_eq!(hdf5.output.format, SnapshotFormat::Hdf5);
            assert!(format!("{hdf5:#?}").contains("format: Hdf5"));
        } else {
            match hdf5 {
                Err(Error::InvalidParameter { name, message }) => {
                    assert_eq!(name, "output.format");
                    assert!(message.contains("--features hdf5"), "{message}");
                }
                other => panic!("{other:?}"),
            }
        }
        let e = parse(&format!("{GOOD}\n[output]\nformat = \"vtk\"\n")).unwrap_err();
        assert!(e.to_string().contains("vtk"), "{e}");
        let e = parse(&format!("{GOOD}\n[output]\nformta = \"sph\"\n")).unwrap_err();
        assert!(e.to_string().contains("formta"), "{e}");
    }

    #[test]
    fn gas_radiation_takes_mu_or_a_composition() {
        let with = |keys: &str| {
            parse(&GOOD.replace(
                "kind = \"ideal\"\ngamma = 1.4",
                &format!("kind = \"gas-radiation\"\n{keys}"),
            ))
        };
        let mu = |r: Result<RunParameters>| r.unwrap().eos.fixed_mean_molecular_weight().unwrap();
        assert_eq!(mu(with("mu = 0.62")), Some(0.62));
        assert_eq!(mu(with("")), None);
        let solar = mu(with("X = 0.7\nY = 0.28\nZ = 0.02")).unwrap();
        assert!((solar - 1.0 / 1.62).abs() < 1e-15);
        let alias = GOOD.replace("kind = \"ideal\"\ngamma = 1.4", "kind = \"gas_radiation\"");
        assert_eq!(mu(parse(&alias)), None);
        // The other kinds have no μ.
        assert_eq!(mu(parse(GOOD)), None);
        for (keys, key) in [
            ("mu = 0.0", "eos.mu"),
            ("mu = nan", "eos.mu"),
            ("mu = 0.6\nX = 0.7\nY = 0.28\nZ = 0.02", "eos.mu"),
            ("X = 0.7\nZ = 0.02", "eos.Y"),
            ("X = 0.7\nY = 0.28", "eos.Z"),
            ("X = 0.7\nY = 0.2\nZ = 0.02", "eos.Z"),
            ("X = 1.2\nY = -0.2\nZ = 0.0", "eos.X"),
        ] {
            match with(keys) {
                Err(Error::InvalidParameter { name, message }) => {
                    assert_eq!(name, key, "{keys}: {message}")
                }
                other => panic!("{keys}: {other:?}"),
            }
        }
        // Keys of other kinds are unknown here, named with the line of `[eos]`.
        match with("gamma = 1.4") {
            Err(Error::Parse { line, message, .. }) => {
                assert!(message.contains("gamma"), "{message}");
                assert_eq!(line, 6);
            }
            other => panic!("{other:?}"),
        }
        // Relaxation holds u on an ideal-gas entropy.
        let relax = format!(
            "{}\n[relaxation]\ndamping_time = 1.0\n",
            GOOD.replace("kind = \"ideal\"\ngamma = 1.4", "kind = \"gas-radiation\"")
        );
        assert!(
            matches!(parse(&relax), Err(Error::InvalidParameter { name, .. }) if name == "eos.kind")
        );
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
    fn checkpoint_interval_defaults_to_ten_minutes_and_is_checked() {
        assert_eq!(parse(GOOD).unwrap().run.checkpoint_interval, 600.0);
        for (value, seconds) in [("0", 0.0), ("1e-9", 1e-9), ("3600.5", 3600.5)] {
            let text = GOOD.replace(
                "output_interval = 0.05",
                &format!("output_interval = 0.05\ncheckpoint_interval = {value}"),
            );
            assert_eq!(parse(&text).unwrap().run.checkpoint_interval, seconds);
        }
        for value in ["-1.0", "nan", "inf"] {
            let text = GOOD.replace(
                "output_interval = 0.05",
                &format!("output_interval = 0.05\ncheckpoint_interval = {value}"),
            );
            match parse(&text) {
                Err(Error::InvalidParameter { name, message }) => {
                    assert_eq!(name, "run.checkpoint_interval");
                    assert!(message.contains("seconds"), "{message}");
                }
                other => panic!("{value}: {other:?}"),
            }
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
        for (line, key) in [
            ("formulation = \"grad\"", "sph.formulation"),
            ("energy_equation = \"own\"", "sph.energy_equation"),
            (
                "formulation = \"grad-h\"\nsmoothing = \"starcrash\"",
                "sph.smoothing",
            ),
        ] {
            let text = GOOD.replace("[run]", &format!("[sph]\n{line}\n\n[run]"));
            match parse(&text) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key, "{line}"),
                other => panic!("{line}: {other:?}"),
            }
        }
        let text = GOOD.replace(
            "[run]",
            "[sph]\nformulation = \"grad-h\"\nenergy_equation = \"symmetric\"\n\n[run]",
        );
        let p = parse(&text).unwrap();
        assert_eq!(p.sph.formulation, Some(crate::hydro::Formulation::GradH));
        assert_eq!(
            p.sph.energy_equation,
            crate::hydro::EnergyEquation::Symmetric
        );
    }

    /// The key an error names and its message, for [`Error::Budget`] and
    /// [`Error::InvalidParameter`] alike.
    fn key_of(r: Result<RunParameters>) -> (String, String) {
        let e = r.expect_err("expected an error naming a key");
        match &e {
            Error::Budget { name, .. } | Error::InvalidParameter { name, .. } => {
                (name.clone(), e.to_string())
            }
            other => panic!("expected a budget error, got {other:?}"),
        }
    }

    #[test]
    fn snapshot_count_is_bounded_by_max_snapshots() {
        // An output every 10⁻⁹ of a 0.2 run: 2·10⁸ snapshots.
        let every_step = GOOD.replace("output_interval = 0.05", "output_interval = 1e-9");
        let (name, message) = key_of(parse(&every_step));
        assert_eq!(name, "run.output_interval");
        assert!(message.contains("run.max_snapshots = 100000"), "{message}");
        assert!(message.contains("200000001 snapshots"), "{message}");
        // Accepted once max_snapshots (and max_steps, one step per output) allow it; only
        // validated, not run.
        let allowed = every_step.replace(
            "output_interval = 1e-9",
            "output_interval = 1e-9\nmax_snapshots = 300000000\nmax_steps = 300000000",
        );
        assert_eq!(parse(&allowed).unwrap().run.max_snapshots, 300_000_000);
        // max_steps alone too small for that many outputs.
        let (name, _) = key_of(parse(&every_step.replace(
            "output_interval = 1e-9",
            "output_interval = 1e-9\nmax_snapshots = 300000000",
        )));
        assert_eq!(name, "run.max_steps");
        // A huge end time with a sane interval: refused by the count, not run.
        let (name, message) = key_of(parse(&GOOD.replace("end_time = 0.2", "end_time = 1e300")));
        assert_eq!(name, "run.output_interval");
        assert!(message.contains("run.end_time = 1e300"), "{message}");
        // The default fits the shipped examples: 0.2 / 0.05 + 1 = 5 snapshots.
        let p = parse(GOOD).unwrap();
        assert_eq!(
            (p.run.max_snapshots, p.run.snapshot_count()),
            (100_000, 5.0)
        );
        let (name, _) = key_of(parse(&GOOD.replace("[run]", "[run]\nmax_snapshots = 0")));
        assert_eq!(name, "run.max_snapshots");
    }

    #[test]
    fn particle_counts_over_the_memory_budget_name_the_key() {
        // 10⁹ lattice particles need about 1.9 TiB: refused at validation (no allocation, no
        // abort) on any machine with less.
        let huge = GOOD.replace("particles = 1000", "particles = 1000000000");
        let (name, message) = key_of(parse(&huge));
        assert_eq!(name, "initial.particles");
        assert!(
            message.contains("1.9 TiB") && message.contains("--max-memory"),
            "{message}"
        );
        // With an explicit budget: 1000 particles (2 MiB counted) fit 1 GiB, not 1 MiB.
        let p = parse(GOOD).unwrap();
        assert!(p.validate_with(&MemoryBudget::new(1 << 30)).is_ok());
        match p.validate_with(&MemoryBudget::new(1 << 20)) {
            Err(Error::Budget { name, value, .. }) => {
                assert_eq!(
                    (name.as_str(), value.as_str()),
                    ("initial.particles", "1000")
                )
            }
            other => panic!("{other:?}"),
        }
        // A star and a collision of 10¹² particles: refused at once, before any lattice search.
        let star = COLLISION.replace("kind = \"collision\"\nstar = { profile = { kind = \"polytrope\", n = 1.5 }, particles = 500 }\nperiastron = 0.25\nseparation = 3.0", "kind = \"star\"\nparticles = 1000000000000\nprofile = { kind = \"polytrope\", n = 1.5 }");
        assert_eq!(key_of(parse(&star)).0, "initial.particles");
        let collision = COLLISION.replace("particles = 500", "particles = 1000000000000");
        assert_eq!(key_of(parse(&collision)).0, "initial.star.particles");
        let p = parse(COLLISION).unwrap();
        // Two stars of 500: 1000 particles, about 2 MiB.
        let (name, message) = key_of(
            p.validate_with(&MemoryBudget::new(1 << 20))
                .map(|_| p.clone()),
        );
        assert_eq!(name, "initial.star.particles");
        assert!(message.contains("makes about 1000 particles"), "{message}");
        // A resolution: the count it makes is estimated from the box.
        let sedov = "[run]\nend_time = 0.1\noutput_interval = 0.05\n[eos]\nkind = \"ideal\"\n[boundary]\nlo = [-0.5, -0.5, -0.5]\nhi = [0.5, 0.5, 0.5]\nperiodic = [true, true, true]\n[initial]\nkind = \"sedov\"\nlattice = \"fcc\"\nresolution = 20\nenergy = 1.0\ninjection_radius = 0.18\n";
        let p = parse(sedov).unwrap();
        assert!(p.validate_with(&MemoryBudget::new(1 << 30)).is_ok());
        let (name, message) = key_of(
            p.validate_with(&MemoryBudget::new(1 << 20))
                .map(|_| p.clone()),
        );
        assert_eq!(name, "initial.resolution");
        assert!(message.contains("makes about 32000 particles"), "{message}");
        let (name, _) = key_of(parse(
            &sedov.replace("resolution = 20", "resolution = 100000"),
        ));
        assert_eq!(name, "initial.resolution");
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
            InitialSection::Collision(crate::setup::collision::CollisionSetup {
                star,
                star2,
                relax_time,
                damping_time,
                vinf,
                eccentricity,
                circular,
                ..
            }) => {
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
