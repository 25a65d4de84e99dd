//! Particle generators: the initial conditions of the test problems.
//!
//! | function | what it makes |
//! |---|---|
//! | [`lattice()`] / [`lattice_cells`] | simple cubic, bcc, fcc or hcp lattice filling a box, ρ = 1 |
//! | [`uniform_random`] / [`uniform_random_density_one`] | Poisson (uniform random) points in a box |
//! | [`plummer`] / [`clumps`] | strongly clustered sets (Plummer sphere; clumps, sheet, coincident pairs) |
//! | [`vortex::gresho_vortex`] | the Gresho–Chan vortex in a thin periodic slab |
//! | [`implosion::noh_implosion`] | the spherical Noh implosion: a cold sphere falling in at speed v₀ |
//! | [`collision::two_stars`] | two stars on a Keplerian orbit (parabolic, hyperbolic, elliptic, circular) |
//! | [`binary::corotating_binary`] | two stars relaxed in corotation, then turning with their circular orbit |
//! | [`disruption::star_and_hole`] | a star on a parabolic orbit about a point mass (a tidal disruption) |
//! | [`collapse::evrard_sphere`] | the Evrard collapse: a cold sphere at rest with ρ ∝ 1/r |
//! | [`lattice::lattice_sphere`] | the sites of a lattice inside a sphere about the origin |
//! | [`spherical::uniform_sphere`] / [`spherical::polytrope_n1`] | random spheres with analytic potentials (uniform; n = 1 polytrope) |
//! | [`star`] | stars: Lane–Emden polytropes, text and MESA profiles, hcp placement (stretch or equal spacing), the pre-run check |
//!
//! Every generator returns a [`Particles`] store with positions and equal masses
//! set and every other field zeroed; smoothing lengths are left for [`smoothing`](crate::smoothing).
//! Results are deterministic: a lattice depends only on its arguments, a random set on its seed
//! (xoshiro256++, [`random::Xoshiro256PlusPlus`]).
//!
//! References: Blackman & Vigna (2018, arXiv:1805.01407) for the generator; lattice geometry as in
//! any solid-state text (e.g. Kittel, *Introduction to Solid State Physics*, ch. 1). The lattice
//! densities are tabulated in `docs/VALIDATION.md`.
//!
//! The `[initial]` table of a run ([`InitialConditions`]) holds one typed set-up per `kind`, each
//! in its generator's file with its keys, their check and its builder ([`SetUp`]):
//!
//! | kind | set-up |
//! |---|---|
//! | `file` | [`FileSetup`] |
//! | `lattice` | [`lattice::LatticeSetup`] |
//! | `shock-tube` | [`tube::ShockTubeSetup`] |
//! | `sedov` | [`blast::SedovSetup`] |
//! | `gresho` | [`vortex::GreshoSetup`] |
//! | `star` | [`star::StarSpec`] |
//! | `collision` | [`collision::CollisionSetup`] |
//! | `binary` | [`binary::BinarySetup`] |
//! | `disruption` | [`disruption::DisruptionSetup`] |
//! | `evrard` | [`collapse::EvrardSetup`] |
//! | `noh` | [`implosion::NohSetup`] |
//!
//! Before any set-up allocates, [`check_budget`] compares the particles its keys ask for
//! ([`SetUp::demand`]) with a [`MemoryBudget`] ([`crate::budget`]); the generators also check
//! their counts against the process-wide budget.
//!
//! Adding a set-up: its struct and `impl SetUp` in its file, a variant of [`InitialConditions`]
//! and its arm in [`InitialConditions::set_up`].
//!
//! Set-ups with point masses (a star with a softened core, a disruption) give them with
//! [`SetUp::build_with_point_masses`] ([`initial_state`]); their [`SetUp::build`], which has
//! no place for them, refuses with an error naming the key that asks for them.
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`particles`](crate::particles);
//! the set-ups read the other sections of [`RunParameters`] (the box, the EOS, G), and the
//! relaxation of a collision's and a binary's stars runs a [`Simulation`](crate::simulation::Simulation).

pub mod binary;
pub mod blast;
pub mod clustered;
pub mod collapse;
pub mod collision;
pub mod disruption;
pub mod implosion;
pub mod lattice;
pub mod random;
pub mod records;
pub mod spherical;
pub mod star;
pub mod tube;
pub mod vortex;

pub use clustered::{clumps, plummer};
pub use lattice::{lattice, lattice_cell_counts, lattice_cells, LatticeKind};
pub use random::{uniform_random, uniform_random_density_one, Xoshiro256PlusPlus};

use crate::budget::MemoryBudget;
use crate::error::{Error, Result};
use crate::math::{Aabb, Vec3};
use crate::params::RunParameters;
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One kind of `[initial]`: its keys (the struct that serde reads, unknown keys rejected), their
/// check and its particles.
pub trait SetUp {
    /// Checks the set-up's keys and what it needs of the other sections (an ideal gas, the box,
    /// `[gravity]`, …); the error names the key (`initial.resolution`, `eos.kind`, `boundary`, …).
    /// [`RunParameters::validate`] calls it after checking the other sections.
    fn validate(&self, run: &RunParameters) -> Result<()>;

    /// The number of particles the set-up makes, estimated from its keys without allocating or
    /// searching (from above where the count is not exact), with the key that sets it; `None`
    /// where only reading a file tells (`kind = "file"`). [`check_budget`] compares it with a
    /// memory budget. Assumes [`validate`](Self::validate) passed.
    fn demand(&self, run: &RunParameters) -> Option<Demand>;

    /// The initial particles; `base` is the folder of the parameter file (relative paths start
    /// there). Assumes [`validate`](Self::validate) passed.
    fn build(&self, run: &RunParameters, base: &Path) -> Result<Particles>;

    /// The initial particles and point masses. The default is [`build`](Self::build) and no
    /// point masses; the set-ups that make point masses override it.
    fn build_with_point_masses(
        &self,
        run: &RunParameters,
        base: &Path,
    ) -> Result<(Particles, PointMasses)> {
        Ok((self.build(run, base)?, PointMasses::new()))
    }
}

/// `[initial]`: the set-up named by `kind`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum InitialConditions {
    /// Particles from a file.
    File(FileSetup),
    /// A lattice filling the boundary box.
    Lattice(lattice::LatticeSetup),
    /// A shock tube (default: Sod 1978).
    ShockTube(tube::ShockTubeSetup),
    /// A Sedov–Taylor point explosion.
    Sedov(blast::SedovSetup),
    /// A Gresho–Chan vortex.
    Gresho(vortex::GreshoSetup),
    /// One star from a profile, centred at the origin and at rest (see [`star::StarSpec`] for the
    /// keys); with `[relaxation]` the run is StarSmasher's relaxation.
    Star(star::StarSpec),
    /// Two stars on a Keplerian orbit, each relaxed first.
    Collision(collision::CollisionSetup),
    /// Two stars relaxed in corotation on a circular orbit.
    Binary(binary::BinarySetup),
    /// A star on a parabolic orbit about a point mass.
    Disruption(disruption::DisruptionSetup),
    /// The Evrard (1988) collapse.
    Evrard(collapse::EvrardSetup),
    /// The spherical Noh (1987) implosion.
    Noh(implosion::NohSetup),
}

impl InitialConditions {
    /// The set-up of this kind.
    pub fn set_up(&self) -> &dyn SetUp {
        match self {
            InitialConditions::File(s) => s,
            InitialConditions::Lattice(s) => s,
            InitialConditions::ShockTube(s) => s,
            InitialConditions::Sedov(s) => s,
            InitialConditions::Gresho(s) => s,
            InitialConditions::Star(s) => s,
            InitialConditions::Collision(s) => s,
            InitialConditions::Binary(s) => s,
            InitialConditions::Disruption(s) => s,
            InitialConditions::Evrard(s) => s,
            InitialConditions::Noh(s) => s,
        }
    }
}

/// The initial particles that `run` asks for in `[initial]`; `base` is the folder of the
/// parameter file (relative paths start there). With `[eos] kind = "gas-radiation"` and a fixed μ
/// (`mu`, or `X`, `Y`, `Z`) every particle gets that μ.
///
/// # Errors
/// Those of the set-up's [`SetUp::validate`] and [`SetUp::build`];
/// [`Error::Budget`] when the particles do not fit the process-wide [`MemoryBudget`].
pub fn initial_particles(run: &RunParameters, base: &Path) -> Result<Particles> {
    let set_up = run.initial.set_up();
    set_up.validate(run)?;
    check_budget(run, &MemoryBudget::process()?)?;
    let mut particles = set_up.build(run, base)?;
    // A run of one composition ([eos] mu or X, Y, Z) records its μ on every particle, so that the
    // snapshots carry it.
    if let Some(mu) = run.eos.fixed_mean_molecular_weight()? {
        particles.mean_molecular_weight.fill(mu);
    }
    Ok(particles)
}

/// The initial particles and point masses that `run` asks for in `[initial]`
/// ([`SetUp::build_with_point_masses`]; [`initial_particles`] with the point masses).
///
/// # Errors
/// Those of [`initial_particles`].
pub fn initial_state(run: &RunParameters, base: &Path) -> Result<(Particles, PointMasses)> {
    let set_up = run.initial.set_up();
    set_up.validate(run)?;
    check_budget(run, &MemoryBudget::process()?)?;
    set_up.build_with_point_masses(run, base)
}

/// The particle count of a set-up and the key that sets it (see [`SetUp::demand`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Demand {
    /// The key as the user spells it (`initial.particles`, `initial.resolution`, …).
    pub name: String,
    /// Its value as given.
    pub value: String,
    /// The particles it makes (a float: a count from a resolution may exceed every integer type).
    pub particles: f64,
}

impl Demand {
    /// `particles` particles set by `name = value`.
    pub fn new(name: &str, value: impl std::fmt::Display, particles: f64) -> Self {
        Demand {
            name: name.into(),
            value: value.to_string(),
            particles,
        }
    }
}

/// Checks that the particles of `run`'s set-up ([`SetUp::demand`]) fit `budget`. It only
/// computes: nothing is allocated and no lattice is searched.
///
/// # Errors
/// [`Error::Budget`] naming the key that sets the count.
pub fn check_budget(run: &RunParameters, budget: &MemoryBudget) -> Result<()> {
    match run.initial.set_up().demand(run) {
        Some(d) => budget.check_particles(&d.name, &d.value, d.particles),
        None => Ok(()),
    }
}

/// The sites of a `kind` lattice of `resolution` cells per unit length in a box of edges
/// `extent`, as the resolution-based set-ups tile it: basis × Π max(round(L_k · resolution), 1).
pub(crate) fn box_lattice_sites(kind: LatticeKind, resolution: usize, extent: Vec3) -> f64 {
    extent
        .iter()
        .map(|&e| (e * resolution as f64).round().max(1.0))
        .product::<f64>()
        * kind.basis_size() as f64
}

/// `kind = "file"`: particles from a file (`.sph`, `.hdf5`/`.h5` with the feature `hdf5`, or a
/// text table, as `starsph density` reads them).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FileSetup {
    /// The file; a path relative to the parameter file's folder.
    pub path: PathBuf,
}

impl FileSetup {
    /// The file, a relative path taken from `base` (the parameter file's folder).
    pub fn full_path(&self, base: &Path) -> PathBuf {
        base.join(&self.path)
    }
}

impl SetUp for FileSetup {
    fn validate(&self, _run: &RunParameters) -> Result<()> {
        Ok(())
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
        None
    }

    fn build(&self, _run: &RunParameters, base: &Path) -> Result<Particles> {
        let full = self.full_path(base);
        // The checks of the run's start, made here so that an error names the file and the
        // line or record of the particle.
        let input = crate::io::read_input(&full)?;
        input
            .particles
            .validate_for_run()
            .map_err(|e| input.in_file(&full, e))?;
        Ok(input.particles)
    }
}

/// Checks that `bounds` is a usable box (finite corners, every edge > 0, finite volume) and
/// returns its edge lengths. The error names the parameter `box`.
pub(crate) fn validate_box(bounds: &Aabb) -> Result<Vec3> {
    let bad = |message: String| Error::InvalidParameter {
        name: "box".into(),
        message,
    };
    for k in 0..3 {
        if !(bounds.lo[k].is_finite() && bounds.hi[k].is_finite()) {
            return Err(bad(format!(
                "corners must be finite, got lo = {:?}, hi = {:?}",
                bounds.lo, bounds.hi
            )));
        }
    }
    let extent = bounds.extent();
    for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
        if extent[k].is_nan() || extent[k] <= 0.0 {
            return Err(bad(format!(
                "edge along {axis} must be > 0, got {} (lo = {:?}, hi = {:?})",
                extent[k], bounds.lo, bounds.hi
            )));
        }
    }
    let volume = extent[0] * extent[1] * extent[2];
    if !(volume.is_finite() && volume > 0.0) {
        return Err(bad(format!("volume must be finite and > 0, got {volume}")));
    }
    Ok(extent)
}

/// Checks that `n` particles fit in memory-addressable arrays (n · 24 bytes ≤ isize::MAX), so that
/// allocating them cannot overflow, and in the process-wide [`MemoryBudget`]; the error names
/// `name`. The generators call it before they allocate.
pub(crate) fn check_particle_count(n: usize, name: &str) -> Result<()> {
    check_addressable(n, name)?;
    MemoryBudget::process()?.check_particles(name, &n, n as f64)
}

/// The first half of [`check_particle_count`]: n · 24 bytes ≤ isize::MAX.
pub(crate) fn check_addressable(n: usize, name: &str) -> Result<()> {
    let fits = n
        .checked_mul(std::mem::size_of::<Vec3>())
        .is_some_and(|bytes| bytes <= isize::MAX as usize);
    if fits {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: name.into(),
            message: format!("{n} particles are more than can be stored"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every example parameter file parses into its typed set-up and validates.
    #[test]
    fn example_parameter_files_parse() {
        let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
        let mut kinds = Vec::new();
        for dir in std::fs::read_dir(&examples).unwrap() {
            let dir = dir.unwrap().path();
            if !dir.is_dir() {
                continue;
            }
            for f in std::fs::read_dir(&dir).unwrap() {
                let f = f.unwrap().path();
                if f.extension().is_some_and(|e| e == "toml") {
                    let p = RunParameters::read(&f).unwrap_or_else(|e| panic!("{e}"));
                    kinds.push(std::mem::discriminant(&p.initial));
                }
            }
        }
        assert!(kinds.len() >= 7, "{} example files", kinds.len());
    }

    /// The set-ups with point masses: `build` (and so `initial_particles`) refuses them naming
    /// the key, `initial_state` gives the gas and the point masses.
    #[test]
    fn point_masses_come_from_initial_state() {
        let head = "[run]\nend_time = 1.0\noutput_interval = 0.5\n\n[eos]\nkind = \"ideal\"\ngamma = 1.6666666666666667\n\n[gravity]\nsolver = \"direct\"\n\n";
        let star = "[initial]\nkind = \"star\"\nparticles = 300\ncore_mass = 0.2\nprofile = { kind = \"polytrope\", n = 3.0 }\n";
        let tde = "[initial]\nkind = \"disruption\"\nbeta = 2.0\npoint_mass = { mass = 1000.0, accretion_radius = 0.05 }\nstar = { particles = 300, profile = { kind = \"polytrope\", n = 1.5 } }\n";
        let parse = |t: &str| RunParameters::from_toml(t, Path::new("p.toml"));
        for (text, key, points) in [
            (star, "initial.core_mass", 1),
            (tde, "initial.point_mass", 1),
        ] {
            let run = parse(&format!("{head}{text}")).unwrap();
            assert!(
                matches!(initial_particles(&run, Path::new(".")), Err(Error::InvalidParameter { name, .. }) if name == key),
                "{key}"
            );
            let (gas, pm) = initial_state(&run, Path::new(".")).unwrap();
            assert_eq!(pm.len(), points);
            assert!(gas.len() > 250);
        }
        // A disruption's point mass: r_t = 10 R for M_h/M = 1000, r_p = 5, start 5 r_t = 50.
        let run = parse(&format!("{head}{tde}")).unwrap();
        let (_, pm) = initial_state(&run, Path::new(".")).unwrap();
        assert_eq!((pm.mass[0], pm.accretion_radius[0]), (1000.0, 0.05));
        // Without gravity, a core or a disruption is refused naming `gravity`.
        let no_gravity = head.replace("[gravity]\nsolver = \"direct\"\n", "");
        for text in [star, tde] {
            assert!(
                matches!(parse(&format!("{no_gravity}{text}")), Err(Error::InvalidParameter { name, .. }) if name == "gravity")
            );
        }
        // Keys of a disruption.
        for (from, to, key) in [
            ("beta = 2.0", "beta = -1.0", "initial.beta"),
            ("beta = 2.0", "beta = 2.0\nstart = 0.5", "initial.start"),
            ("mass = 1000.0", "mass = 0.0", "initial.point_mass.mass"),
        ] {
            match parse(&format!("{head}{}", tde.replace(from, to))) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, key),
                other => panic!("{key}: {other:?}"),
            }
        }
    }

    /// A bad choice in a set-up or a section is an error naming `table.key`, however the table is
    /// read (through a `kind` tag or not).
    #[test]
    fn bad_choices_name_table_and_key() {
        let text = "[run]\nend_time = 1.0\noutput_interval = 0.5\n\n[sph]\nkernel = \"m4\"\n\n[eos]\nkind = \"ideal\"\n\n[initial]\nkind = \"noh\"\nresolution = 4\nlattice = \"fcc\"\n";
        let parse = |t: &str| RunParameters::from_toml(t, Path::new("p.toml"));
        let p = parse(text).unwrap();
        assert!(
            matches!(&p.initial, InitialConditions::Noh(n) if n.lattice == LatticeKind::Fcc && n.resolution == 4)
        );
        for (from, to, key) in [
            ("\"fcc\"", "\"diamond\"", "initial.lattice"),
            ("\"m4\"", "\"gauss\"", "sph.kernel"),
        ] {
            match parse(&text.replace(from, to)) {
                Err(Error::InvalidParameter { name, message }) => {
                    assert_eq!(name, key);
                    assert!(message.contains(&to[1..to.len() - 1]), "{message}");
                }
                other => panic!("{to}: {other:?}"),
            }
        }
        // An unknown key of a set-up is a parse error naming it.
        match parse(&text.replace("resolution = 4", "resolution = 4\nresolutoin = 4")) {
            Err(Error::Parse { message, .. }) => assert!(message.contains("resolutoin")),
            other => panic!("{other:?}"),
        }
    }
}
