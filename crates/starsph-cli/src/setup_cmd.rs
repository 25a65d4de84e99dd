//! `starsph setup …`: initial conditions that need a physical model, written as a snapshot.
//!
//! `starsph setup star` builds a star ([`starsph::setup::star`]): a profile (polytrope, text
//! table or MESA file), particles on an hcp lattice (stretched or equal-spacing), the pre-run
//! check, then smoothing lengths and SPH densities for N_N neighbours, and writes a StarSmasher
//! `.sph` snapshot or a text table (`# x y z m h rho u`) by the output's extension. With
//! `--core-mass` or `--core-radius` the star's centre is a softened core: a point mass, written
//! after the gas as StarSmasher does (u = 0, ρ = 0, h = ε; the header's `hco` = ε).
//!
//! `starsph setup giant` writes the profile table of a composite polytrope
//! ([`starsph::setup::star::CompositePolytrope`]); `starsph setup disruption` puts a star on a
//! parabolic orbit about a point mass ([`starsph::setup::disruption`]).
//! `starsph setup collision` puts two stars on a Keplerian orbit; `starsph setup binary` relaxes
//! two stars in corotation and sets them turning ([`starsph::setup::binary`]).

use anyhow::{Context, Result};
use clap::{ArgGroup, Args, Subcommand};
use starsph::io::{sph, text, Format, SphHeader, SphSnapshot};
use starsph::pipeline::{compute_density, DensityOptions};
use starsph::point_mass::PointMasses;
use starsph::setup::records::{split_point_mass_records, with_point_mass_records};
use starsph::setup::star::{
    CompositePolytrope, CoreSize, PlacementMode, ProfileSource, StarSpec, DEFAULT_GAMMA,
};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::Reporter;

/// The `setup` subcommands.
#[derive(Subcommand)]
pub(crate) enum SetupCommand {
    /// A star in hydrostatic equilibrium: a profile (give one of --polytrope, --table, --mesa)
    /// sampled by SPH particles on an hcp lattice, u = P/((γ − 1)ρ), at rest, centred on the
    /// origin, with h and ρ for N_N neighbours. Units: G = 1 (M☉ and R☉ for MESA models).
    Star(StarArgs),
    /// Two stars (snapshots or text tables, e.g. relaxed stars) on a Keplerian orbit in their
    /// centre-of-mass frame: parabolic by default, hyperbolic with --vinf, any conic with
    /// --eccentricity, or a circular binary with --circular; the orbit lies in the x–y plane.
    Collision(CollisionArgs),
    /// Two stars (snapshots or text tables, e.g. relaxed stars) placed --separation apart on the
    /// x axis about their centre of mass, relaxed in the corotating frame (drag and the
    /// centrifugal term, Ω from the forces on the stars' centres of mass, the centres held),
    /// then set turning in the inertial frame with v = Ω × r: a circular, synchronised binary.
    Binary(BinaryArgs),
    /// A tidal disruption: a star (a snapshot or text table, e.g. a relaxed star; records with
    /// u = 0 and ρ = 0 are its point masses) on a parabolic orbit about a point mass of mass
    /// --mass, with periastron r_p = r_t/β, r_t = R (M_h/M)^{1/3}, starting --start tidal radii
    /// away, in the centre-of-mass frame (x–y plane). The point mass is written after the gas
    /// (u = 0, ρ = 0, h = its softening), then the star's own point masses.
    Disruption(DisruptionArgs),
    /// The profile table (`# r rho P m`, code units) of a giant-like composite polytrope: a core
    /// of index --core-index, a density jump --density-jump at θ = --interface-theta, an envelope
    /// of index --envelope-index, scaled to --mass and --radius.
    Giant(GiantArgs),
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub(crate) struct BinaryArgs {
    /// The first star.
    star1: PathBuf,
    /// The second star.
    star2: PathBuf,
    /// Separation a of the stars' centres of mass.
    #[arg(long, value_name = "A")]
    separation: f64,
    /// Time of the corotating relaxation, in orbital periods P = 2π √(a³/(G M)) (0: none; Ω is
    /// then that of the forces at the placement).
    #[arg(long, value_name = "P", default_value_t = 0.2)]
    orbits: f64,
    /// Drag time of the relaxation, in dynamical times √(R³/GM) of the star with the longer one.
    #[arg(long, value_name = "T", default_value_t = 1.0)]
    damping_time: f64,
    /// Ratio of specific heats γ (the stars' entropy is held at it).
    #[arg(long, default_value_t = DEFAULT_GAMMA)]
    gamma: f64,
    /// Neighbour number N_N.
    #[arg(long, default_value_t = 48)]
    nn: usize,
    /// Opening angle θ of the gravity tree.
    #[arg(long, default_value_t = 0.35)]
    theta: f64,
    /// The gravitational constant.
    #[arg(short = 'G', long, default_value_t = 1.0)]
    gravitational_constant: f64,
    /// The most steps the relaxation may take.
    #[arg(long, default_value_t = 100_000)]
    max_steps: u64,
    /// Output: `.sph` (StarSmasher snapshot) or a text table `# x y z m h rho u vx vy vz`.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub(crate) struct DisruptionArgs {
    /// The star.
    star: PathBuf,
    /// The point mass M_h.
    #[arg(long, value_name = "M_H")]
    mass: f64,
    /// The penetration factor β = r_t/r_p.
    #[arg(long, value_name = "B")]
    beta: f64,
    /// The start distance in tidal radii.
    #[arg(long, value_name = "S", default_value_t = starsph::setup::disruption::DEFAULT_START)]
    start: f64,
    /// The point mass's softening length ε (default r_p/100).
    #[arg(long, value_name = "EPS")]
    softening: Option<f64>,
    /// The point mass's accretion radius (default 0: none).
    #[arg(long, value_name = "R")]
    accretion_radius: Option<f64>,
    /// The gravitational constant.
    #[arg(short = 'G', long, default_value_t = 1.0)]
    gravitational_constant: f64,
    /// Output: `.sph` (StarSmasher snapshot) or a text table `# x y z m h rho u vx vy vz`.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args)]
#[command(allow_negative_numbers = true)]
pub(crate) struct GiantArgs {
    /// Total mass.
    #[arg(long, value_name = "M", default_value_t = starsph::setup::star::composite::GIANT_MASS)]
    mass: f64,
    /// Outer radius.
    #[arg(long, value_name = "R", default_value_t = starsph::setup::star::composite::GIANT_RADIUS)]
    radius: f64,
    /// Polytropic index of the core.
    #[arg(long, value_name = "N", default_value_t = 3.0)]
    core_index: f64,
    /// Polytropic index of the envelope.
    #[arg(long, value_name = "N", default_value_t = 1.5)]
    envelope_index: f64,
    /// The core's Lane–Emden θ at the interface (0 < θ < 1).
    #[arg(long, value_name = "THETA", default_value_t = 0.2)]
    interface_theta: f64,
    /// ρ_core/ρ_envelope at the interface (≥ 1).
    #[arg(long, value_name = "LAMBDA", default_value_t = 5.0)]
    density_jump: f64,
    /// Output: the profile table (reads back with `setup star --table`).
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args)]
#[command(group(ArgGroup::new("orbit").args(["vinf", "eccentricity", "circular"])))]
pub(crate) struct CollisionArgs {
    /// The first star.
    star1: PathBuf,
    /// The second star.
    star2: PathBuf,
    /// Periastron separation r_p (required unless --circular).
    #[arg(long, value_name = "RP", required_unless_present = "circular")]
    periastron: Option<f64>,
    /// Relative speed at infinity (a hyperbolic orbit, e = 1 + r_p v∞²/(GM)).
    #[arg(long, value_name = "V")]
    vinf: Option<f64>,
    /// Eccentricity of the orbit (1: parabolic).
    #[arg(long, value_name = "E")]
    eccentricity: Option<f64>,
    /// A circular binary of radius --separation.
    #[arg(long, requires = "separation")]
    circular: bool,
    /// Separation D at the start (default 1.5 (R₁ + R₂), the stars' outermost particles).
    #[arg(long, value_name = "D")]
    separation: Option<f64>,
    /// The gravitational constant.
    #[arg(short = 'G', long, default_value_t = 1.0)]
    gravitational_constant: f64,
    /// Output: `.sph` (StarSmasher snapshot) or a text table `# x y z m h rho u vx vy vz`.
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args)]
#[command(group(ArgGroup::new("profile").required(true).args(["polytrope", "table", "mesa"])), allow_negative_numbers = true)]
pub(crate) struct StarArgs {
    /// A polytrope of index N (0 < N < 5), e.g. 1.5 (convective star) or 3 (Eddington standard model).
    #[arg(long, value_name = "N")]
    polytrope: Option<f64>,
    /// A text profile table: first comment line names the columns, `r rho P` or `r rho u`
    /// (optional `m`), code units, centre first.
    #[arg(long, value_name = "FILE")]
    table: Option<PathBuf>,
    /// A MESA `profile*.data` file (columns radius or logR, rho or logRho, pressure or logP, optional mass).
    #[arg(long, value_name = "FILE")]
    mesa: Option<PathBuf>,
    /// Total mass (default: 1 for a polytrope, the file's own mass otherwise; a file is scaled homologously).
    #[arg(long, value_name = "M")]
    mass: Option<f64>,
    /// Outer radius (default: 1 for a polytrope, the file's own radius otherwise).
    #[arg(long, value_name = "R")]
    radius: Option<f64>,
    /// Requested particle count (the lattice gives the nearest count it can; the actual one is printed).
    #[arg(short = 'N', long, default_value_t = 10_000)]
    particles: usize,
    /// Placement: `stretch` (equal masses, stretched uniform lattice) or `equal-spacing`
    /// (uniform lattice, masses ∝ ρ).
    #[arg(long, default_value = "stretch", value_parser = parse_mode)]
    mode: PlacementMode,
    /// Ratio of specific heats γ of u = P/((γ − 1)ρ).
    #[arg(long, default_value_t = DEFAULT_GAMMA)]
    gamma: f64,
    /// Target neighbour number N_N for the smoothing lengths.
    #[arg(long, default_value_t = 48)]
    nn: usize,
    /// The particles' `star` id.
    #[arg(long, default_value_t = 1)]
    star_id: i32,
    /// A softened core: a point mass M_c in place of the profile's centre, with the smallest core
    /// radius r_c (= 2ε) that keeps the gas density monotonic, the gas inside r_c in hydrostatic
    /// equilibrium with it.
    #[arg(long, value_name = "M_C", conflicts_with = "core_radius")]
    core_mass: Option<f64>,
    /// A softened core of radius r_c (= 2ε) with the largest point mass that keeps the gas
    /// density monotonic.
    #[arg(long, value_name = "R_C")]
    core_radius: Option<f64>,
    /// Output: `.sph` (StarSmasher snapshot) or a text table `# x y z m h rho u`; a core's point
    /// mass is the last record (u = 0, ρ = 0, h = ε).
    #[arg(short, long)]
    output: PathBuf,
}

fn parse_mode(s: &str) -> Result<PlacementMode, String> {
    s.parse::<PlacementMode>().map_err(|e| e.to_string())
}

/// Runs a `setup` subcommand.
pub(crate) fn run(command: SetupCommand, rep: &Reporter) -> Result<()> {
    match command {
        SetupCommand::Star(a) => cmd_star(a, rep),
        SetupCommand::Collision(a) => cmd_collision(a, rep),
        SetupCommand::Binary(a) => cmd_binary(a, rep),
        SetupCommand::Disruption(a) => cmd_disruption(a, rep),
        SetupCommand::Giant(a) => cmd_giant(a, rep),
    }
}

/// Writes gas and point masses (after the gas, u = 0, ρ = 0, h = ε) to `path` by its extension;
/// a `.sph` header's `hco` is the last point mass's softening.
fn write_with_point_masses(
    path: &Path,
    gas: &starsph::Particles,
    points: &PointMasses,
    mut header: SphHeader,
    columns: &[text::Column],
) -> Result<()> {
    let particles = with_point_mass_records(gas, points)?;
    if let Some(&eps) = points.softening.last() {
        header.hco = eps;
    }
    match Format::from_path(path) {
        Format::Sph => sph::write(
            path,
            &SphSnapshot {
                header,
                particles,
                cooling: None,
            },
        )?,
        Format::Text => text::write_columns(path, &particles, columns)?,
    }
    Ok(())
}

fn cmd_giant(a: GiantArgs, rep: &Reporter) -> Result<()> {
    let spec = CompositePolytrope {
        core_index: a.core_index,
        envelope_index: a.envelope_index,
        interface_theta: a.interface_theta,
        density_jump: a.density_jump,
        mass: a.mass,
        radius: a.radius,
    };
    let profile = spec.profile().map_err(|e| match e {
        starsph::Error::InvalidParameter { name, message } => {
            anyhow::anyhow!("--{}: {message}", name.replace('_', "-"))
        }
        e => anyhow::Error::new(e),
    })?;
    profile.write_table(&a.output)?;
    let rho = profile.densities();
    // The interface: the two rows JUMP_WIDTH apart that hold the jump.
    let r = profile.radii();
    let interface = (1..r.len())
        .find(|&i| r[i] - r[i - 1] <= 2.0 * starsph::setup::star::composite::JUMP_WIDTH * r[i])
        .map(|i| (r[i], profile.masses()[i]));
    rep.info(format!(
        "giant: M = {}, R = {}, ρ_c = {:.6e}, {} rows{}; wrote {}",
        profile.total_mass(),
        profile.radius(),
        rho[0],
        rho.len(),
        interface.map_or(String::new(), |(r, m)| format!(
            ", core–envelope interface at r = {r:.6} (m = {m:.6})"
        )),
        a.output.display()
    ));
    Ok(())
}

fn cmd_disruption(a: DisruptionArgs, rep: &Reporter) -> Result<()> {
    use starsph::setup::disruption::{star_and_hole, HoleSpec};
    starsph::io::check_not_input(&a.output, &[&a.star])?;
    let input = starsph::io::read_input(&a.star)
        .with_context(|| format!("cannot read the star {}", a.star.display()))?;
    input
        .particles
        .validate(false)
        .with_context(|| format!("star {}", a.star.display()))?;
    let (gas, cores) = split_point_mass_records(&input.particles)
        .with_context(|| format!("star {}", a.star.display()))?;
    let hole = HoleSpec {
        mass: a.mass,
        softening: a.softening,
        accretion_radius: a.accretion_radius,
    };
    let (gas, points, enc) = star_and_hole(
        &gas,
        &cores,
        &hole,
        a.beta,
        a.start,
        a.gravitational_constant,
    )
    .map_err(|e| match e {
        starsph::Error::InvalidParameter { name, message } => {
            let flag = name.trim_start_matches("point_mass.").replace('_', "-");
            anyhow::anyhow!("--{flag}: {message}")
        }
        e => anyhow::Error::new(e),
    })?;
    rep.info(format!(
        "disruption: M = {}, R = {:.6}, M_h = {}, r_t = {:.6}, β = {}, r_p = {:.6}, start {:.6} ({} r_t), ε = {:.6e}; {} gas particles, {} point masses",
        enc.star_mass,
        enc.star_radius,
        a.mass,
        enc.tidal_radius,
        a.beta,
        enc.periastron,
        enc.separation,
        a.start,
        enc.softening,
        gas.len(),
        points.len()
    ));
    use text::Column::{Rho, Vx, Vy, Vz, H, M, U, X, Y, Z};
    write_with_point_masses(
        &a.output,
        &gas,
        &points,
        SphHeader {
            nnopt: input
                .sph
                .as_ref()
                .map_or(SphHeader::default().nnopt, |(h, _)| h.nnopt),
            ..SphHeader::default()
        },
        &[X, Y, Z, M, H, Rho, U, Vx, Vy, Vz],
    )?;
    rep.info(format!("wrote {}", a.output.display()));
    Ok(())
}

/// A star read from `path` as the `setup` commands read them.
fn read_star(path: &Path) -> Result<starsph::Particles> {
    let input = starsph::io::read_input(path)
        .with_context(|| format!("cannot read the star {}", path.display()))?;
    input
        .particles
        .validate(false)
        .with_context(|| format!("star {}", path.display()))?;
    Ok(input.particles)
}

/// The particles written to `output` by its extension, with velocities in a text table.
fn write_stars(output: &Path, particles: starsph::Particles) -> Result<()> {
    match Format::from_path(output) {
        Format::Sph => sph::write(
            output,
            &SphSnapshot {
                header: SphHeader::default(),
                particles,
                cooling: None,
            },
        )?,
        Format::Text => {
            use text::Column::{Rho, Vx, Vy, Vz, H, M, U, X, Y, Z};
            text::write_columns(output, &particles, &[X, Y, Z, M, H, Rho, U, Vx, Vy, Vz])?;
        }
    }
    Ok(())
}

fn cmd_binary(a: BinaryArgs, rep: &Reporter) -> Result<()> {
    use starsph::eos::IdealGas;
    use starsph::gravity::GravityOptions;
    use starsph::kernel::KernelChoice;
    use starsph::setup::binary::{corotating_binary, CorotatingOptions};
    use starsph::setup::collision::{centre_of_mass, extent, two_stars, Orbit};
    use starsph::simulation::Physics;
    let positive = |name: &str, v: f64| -> Result<()> {
        anyhow::ensure!(
            v.is_finite() && v > 0.0,
            "--{name}: must be a finite number > 0, got {v}"
        );
        Ok(())
    };
    positive("separation", a.separation)?;
    positive("damping-time", a.damping_time)?;
    positive("gravitational-constant", a.gravitational_constant)?;
    positive("theta", a.theta)?;
    anyhow::ensure!(
        a.orbits.is_finite() && a.orbits >= 0.0,
        "--orbits: must be a finite number ≥ 0, got {}",
        a.orbits
    );
    anyhow::ensure!(
        a.gamma.is_finite() && a.gamma > 1.0,
        "--gamma: must be a finite number > 1, got {}",
        a.gamma
    );
    anyhow::ensure!(a.nn >= 1, "--nn: must be at least 1");
    starsph::io::check_not_input(&a.output, &[&a.star1, &a.star2])?;
    let (s1, s2) = (read_star(&a.star1)?, read_star(&a.star2)?);
    let g = a.gravitational_constant;
    let mass_radius = |p: &starsph::Particles| {
        let c = centre_of_mass(p);
        (c.mass, extent(p, &c.position))
    };
    let ((m1, r1), (m2, r2)) = (mass_radius(&s1), mass_radius(&s2));
    let placed = two_stars(&s1, &s2, &Orbit::circular(a.separation, g)).map_err(|e| match e {
        starsph::Error::InvalidParameter { name, message } => {
            anyhow::anyhow!("--{name}: {message}")
        }
        e => anyhow::Error::new(e),
    })?;
    let t_dyn = |m: f64, r: f64| (r.powi(3) / (g * m)).sqrt();
    let period = std::f64::consts::TAU * (a.separation.powi(3) / (g * (m1 + m2))).sqrt();
    let options = CorotatingOptions {
        damping_time: a.damping_time * t_dyn(m1, r1).max(t_dyn(m2, r2)),
        gamma: a.gamma,
        time: a.orbits * period,
        max_steps: a.max_steps,
    };
    let gravity = GravityOptions {
        opening_angle: a.theta,
        gravitational_constant: g,
        ..GravityOptions::default()
    };
    let physics = Physics::new(KernelChoice::M4, Box::new(IdealGas::new(a.gamma)?), a.nn)
        .with_gravity(Some(gravity))
        .with_formulation(starsph::params::default_formulation(true));
    let t0 = Instant::now();
    let b = corotating_binary(physics, placed, &options).map_err(|e| match e {
        starsph::Error::InvalidParameter { name, message } if name == "run.max_steps" => {
            anyhow::anyhow!("--max-steps: {message}")
        }
        starsph::Error::InvalidParameter { name, message } if !name.contains('.') => {
            anyhow::anyhow!("--{name}: {message}")
        }
        e => anyhow::Error::new(e),
    })?;
    let kepler = (g * (m1 + m2) / a.separation.powi(3)).sqrt();
    rep.info(format!(
        "binary: M₁ = {m1}, R₁ = {r1:.4}, M₂ = {m2}, R₂ = {r2:.4}; a = {}, P = {period:.6}; {} steps of corotating relaxation ({:.2} s); Ω = {:.9} (Kepler {kepler:.9}); {} particles",
        a.separation,
        b.history.len() - 1,
        t0.elapsed().as_secs_f64(),
        b.omega,
        b.particles.len()
    ));
    write_stars(&a.output, b.particles)?;
    rep.info(format!("wrote {}", a.output.display()));
    Ok(())
}

fn cmd_collision(a: CollisionArgs, rep: &Reporter) -> Result<()> {
    use starsph::setup::collision::{centre_of_mass, extent, two_stars, OrbitChoice};
    let read = |path: &Path| -> Result<starsph::Particles> {
        let input = starsph::io::read_input(path)
            .with_context(|| format!("cannot read the star {}", path.display()))?;
        input
            .particles
            .validate(false)
            .with_context(|| format!("star {}", path.display()))?;
        Ok(input.particles)
    };
    starsph::io::check_not_input(&a.output, &[&a.star1, &a.star2])?;
    let (s1, s2) = (read(&a.star1)?, read(&a.star2)?);
    let mass_and_radius = |p: &starsph::Particles| {
        let c = centre_of_mass(p);
        (c.mass, extent(p, &c.position))
    };
    let ((m1, r1), (m2, r2)) = (mass_and_radius(&s1), mass_and_radius(&s2));
    let g = a.gravitational_constant;
    let separation = a.separation.unwrap_or(1.5 * (r1 + r2));
    let choice = OrbitChoice::from_keys(a.circular, a.eccentricity, a.vinf);
    let rp = match choice {
        OrbitChoice::Circular => separation,
        _ => a
            .periastron
            .context("--periastron is needed unless --circular")?,
    };
    let orbit = choice.orbit(rp, separation, m1 + m2, g);
    let particles = two_stars(&s1, &s2, &orbit).map_err(|e| match e {
        starsph::Error::InvalidParameter { name, message } => {
            anyhow::anyhow!("--{name}: {message}")
        }
        e => anyhow::Error::new(e),
    })?;
    rep.info(format!(
        "collision: M₁ = {m1}, R₁ = {r1:.4}, M₂ = {m2}, R₂ = {r2:.4}; r_p = {}, e = {}, start separation {separation} ({} particles)",
        orbit.periastron,
        orbit.eccentricity,
        particles.len()
    ));
    match Format::from_path(&a.output) {
        Format::Sph => sph::write(
            &a.output,
            &SphSnapshot {
                header: SphHeader::default(),
                particles,
                cooling: None,
            },
        )?,
        Format::Text => {
            use text::Column::{Rho, Vx, Vy, Vz, H, M, U, X, Y, Z};
            text::write_columns(&a.output, &particles, &[X, Y, Z, M, H, Rho, U, Vx, Vy, Vz])?;
        }
    }
    rep.info(format!("wrote {}", a.output.display()));
    Ok(())
}

fn cmd_star(a: StarArgs, rep: &Reporter) -> Result<()> {
    crate::check_particles_flag("--particles", a.particles)?;
    if let Some(profile) = a.table.as_deref().or(a.mesa.as_deref()) {
        starsph::io::check_not_input(&a.output, &[profile])?;
    }
    let t0 = Instant::now();
    let (profile, described) = match (a.polytrope, &a.table, &a.mesa) {
        (Some(n), _, _) => (ProfileSource::Polytrope { n }, format!("polytrope n = {n}")),
        (_, Some(path), _) => (
            ProfileSource::Table { path: path.clone() },
            format!("table {}", path.display()),
        ),
        (_, _, Some(path)) => (
            ProfileSource::Mesa { path: path.clone() },
            format!("MESA profile {}", path.display()),
        ),
        (None, None, None) => anyhow::bail!("give one of --polytrope, --table, --mesa"),
    };
    let spec = StarSpec::new(profile, a.particles)
        .with_mass(a.mass)
        .with_radius(a.radius)
        .with_mode(a.mode)
        .with_gamma(a.gamma)
        .with_star_id(a.star_id)
        .with_core(match (a.core_mass, a.core_radius) {
            (Some(m), _) => Some(CoreSize::Mass(m)),
            (None, Some(r)) => Some(CoreSize::Radius(r)),
            (None, None) => None,
        });
    let star = spec
        .build(Path::new("."), "")
        .map_err(|e| match e {
            starsph::Error::InvalidParameter { name, message }
                if name == "core_mass" || name == "core_radius" =>
            {
                anyhow::anyhow!("--{}: {message}", name.replace('_', "-"))
            }
            e => anyhow::Error::new(e),
        })
        .with_context(|| format!("cannot set up the star ({described})"))?;
    let points = star.point_masses(a.star_id);
    let mut particles = star.placed.particles;
    let options = DensityOptions {
        neighbours: a.nn,
        ..Default::default()
    };
    compute_density(&mut particles, &options)
        .context("smoothing lengths and density of the star")?;
    // The star's mass: the gas and a softened core's point mass.
    let m = star.profile.total_mass() + star.core.map_or(0.0, |c| c.mass);
    let r = star.profile.radius();
    rep.info(format!(
        "star: {described}, M = {m}, R = {r}: {} particles (asked {}), {}, hcp spacing {:.6e}, N_N = {}",
        particles.len(),
        a.particles,
        a.mode,
        star.placed.spacing,
        a.nn
    ));
    if let Some(p) = star.profile.polytrope_constants() {
        rep.detail(format!(
            "polytrope: K = {:.9e}, ρ_c = {:.9e}, α = R/ξ₁ = {:.9e}",
            p.k, p.central_density, p.alpha
        ));
    }
    let (hmin, hmax) = particles
        .smoothing_length
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(x, y), &h| (x.min(h), y.max(h)));
    let rho_max = particles.density.iter().fold(0.0f64, |x, &d| x.max(d));
    rep.detail(format!(
        "profile ρ_c = {:.6e}, particles' largest ρ = {rho_max:.6e}; h {hmin:.6e} .. {hmax:.6e}",
        star.profile.density(0.0)
    ));
    if let Some(c) = star.core {
        rep.info(format!(
            "softened core: M_c = {}, r_c = {}, ε = {}; gas mass {}",
            c.mass,
            c.radius,
            c.softening,
            star.profile.total_mass()
        ));
    }
    let header = SphHeader {
        nnopt: i32::try_from(a.nn).context("N_N does not fit the header's i32")?,
        ..SphHeader::default()
    };
    use text::Column::{Rho, H, M, U, X, Y, Z};
    write_with_point_masses(
        &a.output,
        &particles,
        &points,
        header,
        &[X, Y, Z, M, H, Rho, U],
    )?;
    rep.info(format!(
        "wrote {} ({:.2} s)",
        a.output.display(),
        t0.elapsed().as_secs_f64()
    ));
    Ok(())
}
