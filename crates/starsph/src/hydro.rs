//! Hydrodynamic accelerations and internal-energy rates: the symmetric SPH equations of
//! Rasio & Shapiro (1992) as StarSmasher evaluates them, with the artificial viscosity of
//! Monaghan (1992) and the switch of Balsara (1995).
//!
//! # Equations
//! With the symmetrised kernel of the density, W̄_ij = ½ [W(r_ij, h_i) + W(r_ij, h_j)], whose gradient
//! is
//!
//! (H1) ∇_i W̄_ij = ½ [W'(r_ij, h_i) + W'(r_ij, h_j)] x_ij / r_ij,   W'(r, h) = w'(r/h) / h⁴,
//!
//! the momentum and energy equations are (Rasio & Shapiro 1992; Monaghan 1992, the symmetric form):
//!
//! (H2) dv_i/dt = − Σ_j m_j (P_i/ρ_i² + P_j/ρ_j² + Π_ij) ∇_i W̄_ij,
//!
//! (H3) du_i/dt = ½ Σ_j m_j (P_i/ρ_i² + P_j/ρ_j² + Π_ij) v_ij · ∇_i W̄_ij.
//!
//! The artificial viscosity is that of Monaghan (1992), eqs. (4.1)–(4.2), times the Balsara (1995)
//! switch:
//!
//! (H4) μ_ij = h̄_ij v_ij·x_ij / (r_ij² + η² h̄_ij²) if v_ij·x_ij < 0, else 0,
//!      Π_ij = ½ (f_i + f_j) (−α c̄_ij μ_ij + β μ_ij²) / ρ̄_ij,
//!
//! (H5) f_i = |∇·v|_i / (|∇·v|_i + |∇×v|_i + 10⁻⁴ c_i/h_i)   (Balsara 1995),
//!
//! with the velocity derivatives estimated as (Monaghan 1992; Balsara 1995)
//!
//! (H6) (∇·v)_i = −(1/ρ_i) Σ_j m_j v_ij · ∇_i W̄_ij,   (∇×v)_i = (1/ρ_i) Σ_j m_j v_ij × ∇_i W̄_ij.
//!
//! The time-step signal speed is that of Monaghan (1997) in the form of Springel (2005, GADGET-2),
//! maximised over the pairs of each particle (i itself included, so that v_sig,i ≥ 2 c_i):
//!
//! (H7) v_sig,ij = c_i + c_j − 3 w_ij,   w_ij = min(0, v_ij·x_ij / r_ij),
//!
//! for a Courant step dt_i = C h_i / v_sig,i. It is computed whether or not the viscosity is on.
//!
//! # Conservation
//! Every factor of the pair term in (H2)–(H3) is symmetric in i and j and is computed with the same
//! operand order from either side (a + b and a · b commute exactly in IEEE arithmetic; x_ij and v_ij
//! change sign exactly, so their products do not), while x_ij is antisymmetric. So the (i, j) and
//! (j, i) terms of (H2) are exact negatives before the masses multiply them: Σ m_i a_i = 0, and,
//! because they act along x_ij, Σ m_i x_i × a_i = 0, both to round-off. The work terms of (H3) make
//! Σ m_i (v_i · a_i + du_i/dt) = 0 to round-off, with or without viscosity (the viscosity moves
//! kinetic energy into heat, never creating or destroying energy).
//!
//! # Implementations
//! - [`force_pair`] and [`velocity_gradient_pair`]: the pure pair terms (as SWIFT's
//!   `runner_iact_force`), used by every loop below;
//! - [`hydro_forces`] and [`velocity_gradients`]: the production loops. Each particle's sum is a
//!   gather over every j with r_ij < 2 max(h_i, h_j), with the pair terms evaluated as above; tree
//!   leaves run in parallel, each writing only its own particles, and every sum runs over the
//!   candidates in tree order with a fixed split into lanes, so the result is bit-identical for any
//!   number of threads (as [`density`](crate::density::density)). Each leaf drops the candidates
//!   beyond every support of its particles and keeps the others in their lanes, which leaves every
//!   sum's bits unchanged with about half the pairs to evaluate;
//! - [`density_and_velocity_gradients`]: the density of [`density`](crate::density::density) and
//!   (H6) in one walk over the pairs ((H6) divides by ρ_i only, so its sums are taken beside ρ_i
//!   and divided by it at the end), bit-identical to the two separate passes;
//! - [`hydro_forces_brute_force`] and [`velocity_gradients_brute_force`]: serial O(N²) references.
//!
//! # Symbols
//! | symbol | meaning |
//! |---|---|
//! | x_ij = x_i − x_j, r_ij = \|x_ij\| | separation (`dx` in code, `r2` = r_ij²) |
//! | v_ij = v_i − v_j | relative velocity (`dv`) |
//! | m, h, ρ, P, c, u | mass, smoothing length, density, pressure, sound speed, specific internal energy |
//! | h̄_ij, c̄_ij, ρ̄_ij | pair means ½ (h_i + h_j), ½ (c_i + c_j), ½ (ρ_i + ρ_j) |
//! | α, β, η² | viscosity coefficients (1, 2 by default as in StarSmasher) and η² = 0.01 ([`ETA2`]) |
//! | f_i | Balsara factor; 1 where the switch is not used |
//! | F_ij | the pair factor (P_i/ρ_i² + P_j/ρ_j² + Π_ij) · ½ [W'(r, h_i) + W'(r, h_j)] / r |
//!
//! References: Rasio & Shapiro (1992, ApJ 401, 226); Monaghan (1992, ARA&A 30, 543);
//! Balsara (1995, J. Comput. Phys. 121, 357); Monaghan (1997, J. Comput. Phys. 136, 298);
//! Springel (2005, MNRAS 364, 1105); Price (2012, J. Comput. Phys. 231, 759);
//! Schaller et al. (2016, Proc. PASC '16, SWIFT) for the pair-function structure.
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`kernel`](crate::kernel),
//! [`tree`](crate::tree).

use crate::density::density_pair;
use crate::error::{check_lengths, Error, Result};
use crate::kernel::Kernel;
use crate::math::{distance2, Vec3};
use crate::tree::{ranges_len, NeighbourCache, PairRule, Tree, TreeRange, LEAF_LIST_LIMIT};

/// η² of the viscosity denominator r² + η² h̄² (Monaghan 1992, eq. 4.2): keeps μ finite as r → 0.
pub const ETA2: f64 = 0.01;

/// The 10⁻⁴ of the Balsara (1995) denominator, in units of c_i / h_i: keeps f_i finite where the
/// flow has neither divergence nor curl.
pub const BALSARA_EPSILON: f64 = 1e-4;

/// The artificial viscosity of (H4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Viscosity {
    /// No artificial viscosity: Π_ij = 0.
    Off,
    /// Monaghan (1992, eqs. 4.1–4.2) with coefficients α (linear) and β (quadratic); the Balsara
    /// factors of the input are ignored (f_i = 1).
    Monaghan {
        /// Linear coefficient α.
        alpha: f64,
        /// Quadratic (von Neumann–Richtmyer) coefficient β.
        beta: f64,
    },
    /// Monaghan (1992) times the Balsara (1995) factor ½ (f_i + f_j) of the input.
    MonaghanBalsara {
        /// Linear coefficient α.
        alpha: f64,
        /// Quadratic coefficient β.
        beta: f64,
    },
}

impl Default for Viscosity {
    /// StarSmasher's default: Monaghan with Balsara switch, α = 1, β = 2.
    fn default() -> Self {
        Viscosity::MonaghanBalsara {
            alpha: 1.0,
            beta: 2.0,
        }
    }
}

impl Viscosity {
    /// The coefficients (α, β); (0, 0) when off.
    pub fn coefficients(&self) -> (f64, f64) {
        match *self {
            Viscosity::Off => (0.0, 0.0),
            Viscosity::Monaghan { alpha, beta } | Viscosity::MonaghanBalsara { alpha, beta } => {
                (alpha, beta)
            }
        }
    }

    /// Whether the Balsara factors of the input enter Π_ij.
    pub fn uses_balsara(&self) -> bool {
        matches!(self, Viscosity::MonaghanBalsara { .. })
    }

    /// Checks that α and β are finite and ≥ 0.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `alpha` or `beta`.
    pub fn validate(&self) -> Result<()> {
        let (alpha, beta) = self.coefficients();
        for (name, value) in [("alpha", alpha), ("beta", beta)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(Error::InvalidParameter {
                    name: name.to_string(),
                    message: format!(
                        "{value} given; viscosity coefficients must be finite and ≥ 0"
                    ),
                });
            }
        }
        Ok(())
    }
}

/// One particle's side of a force pair: the per-particle quantities [`force_pair`] reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceSide {
    /// Smoothing length h.
    pub h: f64,
    /// 1/h.
    pub h_inv: f64,
    /// P/ρ².
    pub pressure_term: f64,
    /// Sound speed c.
    pub sound_speed: f64,
    /// Density ρ.
    pub density: f64,
    /// Balsara factor f (1 without the switch).
    pub balsara: f64,
}

impl ForceSide {
    /// The side of a particle with smoothing length `h`, density `density`, pressure `pressure`,
    /// sound speed `sound_speed` and Balsara factor `balsara`.
    #[inline]
    pub fn new(h: f64, density: f64, pressure: f64, sound_speed: f64, balsara: f64) -> Self {
        ForceSide {
            h,
            h_inv: 1.0 / h,
            pressure_term: pressure / (density * density),
            sound_speed,
            density,
            balsara,
        }
    }
}

/// The terms of one pair (i, j) in (H2), (H3) and (H7), from [`force_pair`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForcePair {
    /// F_ij = (P_i/ρ_i² + P_j/ρ_j² + Π_ij) · ½ [W'(r, h_i) + W'(r, h_j)] / r: the pair adds
    /// −m_j F_ij x_ij to a_i. Symmetric in i and j, bit for bit.
    pub factor: f64,
    /// F_ij v_ij·x_ij: the pair adds ½ m_j times this to du_i/dt. Symmetric, bit for bit.
    pub work: f64,
    /// v_sig,ij of (H7).
    pub signal_speed: f64,
}

/// W'(r, h) = w'(r/h) / h⁴ at `h_inv` = 1/h.
#[inline(always)]
fn dw_dr<K: Kernel>(kernel: &K, r: f64, h_inv: f64) -> f64 {
    let h_inv2 = h_inv * h_inv;
    kernel.dw_q(r * h_inv) * h_inv2 * h_inv2
}

/// ½ [W'(r, h_i) + W'(r, h_j)] / r, the scalar of (H1) (∇_i W̄_ij = this · x_ij), and 1/r; both 0
/// at r = 0 (a particle with itself, or two on one spot), where the pair exerts no force.
#[inline(always)]
fn gradient_scalar<K: Kernel>(kernel: &K, r2: f64, h_inv_i: f64, h_inv_j: f64) -> (f64, f64) {
    let r = r2.sqrt();
    let r_inv = if r2 > 0.0 { 1.0 / r } else { 0.0 };
    (
        0.5 * (dw_dr(kernel, r, h_inv_i) + dw_dr(kernel, r, h_inv_j)) * r_inv,
        r_inv,
    )
}

/// The force pair term of (H1)–(H4) and the signal speed (H7), as SWIFT's `runner_iact_force`:
/// for particles i and j at separation `dx` = x_i − x_j (`r2` = |dx|²) with relative velocity
/// `dv` = v_i − v_j, viscosity coefficients `alpha`, `beta` (0, 0 for none).
///
/// The pair contributes −m_j F_ij x_ij to a_i and ½ m_j F_ij v_ij·x_ij to du_i/dt; swapping i and j
/// (and so negating `dx` and `dv`) returns the same bits.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn force_pair<K: Kernel>(
    kernel: &K,
    dx: Vec3,
    dv: Vec3,
    r2: f64,
    side_i: &ForceSide,
    side_j: &ForceSide,
    alpha: f64,
    beta: f64,
) -> ForcePair {
    let (grad, r_inv) = gradient_scalar(kernel, r2, side_i.h_inv, side_j.h_inv);
    let v_dot_x = dv[0] * dx[0] + dv[1] * dx[1] + dv[2] * dx[2];
    // (H4), Monaghan (1992) eq. (4.2): μ_ij, zero unless approaching.
    let approach = v_dot_x.min(0.0);
    let h_mean = 0.5 * (side_i.h + side_j.h);
    let mu = h_mean * approach / (r2 + ETA2 * h_mean * h_mean);
    // (H4), Monaghan (1992) eq. (4.1), with the Balsara (1995) factor ½ (f_i + f_j).
    let c_mean = 0.5 * (side_i.sound_speed + side_j.sound_speed);
    let rho_mean = 0.5 * (side_i.density + side_j.density);
    let balsara = 0.5 * (side_i.balsara + side_j.balsara);
    let viscosity = balsara * (beta * mu * mu - alpha * c_mean * mu) / rho_mean;
    // (H2)–(H3): F_ij.
    let factor = (side_i.pressure_term + side_j.pressure_term + viscosity) * grad;
    // (H7), Monaghan (1997) as in Springel (2005): v_sig = c_i + c_j − 3 w_ij.
    let signal_speed = side_i.sound_speed + side_j.sound_speed - 3.0 * approach * r_inv;
    ForcePair {
        factor,
        work: factor * v_dot_x,
        signal_speed,
    }
}

/// The velocity-derivative pair term of (H6): for separation `dx` = x_i − x_j (`r2` = |dx|²) and
/// relative velocity `dv` = v_i − v_j, returns (v_ij · ∇_i W̄_ij, v_ij × ∇_i W̄_ij). The pair adds
/// −m_j/ρ_i times the first to (∇·v)_i and m_j/ρ_i times the second to (∇×v)_i. Symmetric in i and
/// j, bit for bit.
#[inline(always)]
pub fn velocity_gradient_pair<K: Kernel>(
    kernel: &K,
    dx: Vec3,
    dv: Vec3,
    r2: f64,
    h_inv_i: f64,
    h_inv_j: f64,
) -> (f64, Vec3) {
    let (grad, _) = gradient_scalar(kernel, r2, h_inv_i, h_inv_j);
    let div = grad * (dv[0] * dx[0] + dv[1] * dx[1] + dv[2] * dx[2]);
    let curl = [
        grad * (dv[1] * dx[2] - dv[2] * dx[1]),
        grad * (dv[2] * dx[0] - dv[0] * dx[2]),
        grad * (dv[0] * dx[1] - dv[1] * dx[0]),
    ];
    (div, curl)
}

/// The Balsara (1995) factor (H5): f = |∇·v| / (|∇·v| + |∇×v| + 10⁻⁴ c/h); ≈ 0 in shear, ≈ 1 in
/// compression. Returns 1 (the viscosity left unswitched) where the denominator is 0 (no flow and
/// c = 0).
#[inline]
pub fn balsara_switch(divergence: f64, curl: f64, sound_speed: f64, smoothing_length: f64) -> f64 {
    let d = divergence.abs();
    let denominator = d + curl.abs() + BALSARA_EPSILON * sound_speed / smoothing_length;
    if denominator > 0.0 {
        d / denominator
    } else {
        1.0
    }
}

/// [`balsara_switch`] for every particle: `balsara[i]` from `divergence[i]`, `curl[i]`,
/// `sound_speed[i]`, `smoothing_length[i]`.
///
/// # Errors
/// [`Error::LengthMismatch`] if the slices differ in length.
pub fn balsara_factors(
    divergence: &[f64],
    curl: &[f64],
    sound_speed: &[f64],
    smoothing_length: &[f64],
    balsara: &mut [f64],
) -> Result<()> {
    let n = divergence.len();
    check_lengths(
        n,
        &[
            ("curl", curl.len()),
            ("sound_speed", sound_speed.len()),
            ("smoothing_length", smoothing_length.len()),
            ("balsara", balsara.len()),
        ],
    )?;
    for i in 0..n {
        balsara[i] = balsara_switch(divergence[i], curl[i], sound_speed[i], smoothing_length[i]);
    }
    Ok(())
}

/// Per-particle inputs of [`hydro_forces`], every slice in original particle order.
#[derive(Clone, Copy, Debug)]
pub struct HydroInput<'a> {
    /// Masses m.
    pub masses: &'a [f64],
    /// Smoothing lengths h (support 2h).
    pub smoothing_length: &'a [f64],
    /// Densities ρ.
    pub density: &'a [f64],
    /// Velocities v.
    pub velocity: &'a [Vec3],
    /// Pressures P.
    pub pressure: &'a [f64],
    /// Sound speeds c.
    pub sound_speed: &'a [f64],
    /// Balsara factors f ([`balsara_factors`]); read only with [`Viscosity::MonaghanBalsara`]
    /// (pass ones otherwise).
    pub balsara: &'a [f64],
}

/// Per-particle outputs of [`hydro_forces`], every slice in original particle order.
#[derive(Debug)]
pub struct HydroOutput<'a> {
    /// Hydrodynamic acceleration dv/dt of (H2).
    pub acceleration: &'a mut [Vec3],
    /// du/dt of (H3).
    pub internal_energy_rate: &'a mut [f64],
    /// max_j v_sig,ij of (H7) over the pairs of each particle (i included): the Courant step is
    /// C h_i / this.
    pub max_signal_speed: &'a mut [f64],
}

/// Checks that every value of `values` satisfies `ok`, naming the first that does not.
fn check_values(
    values: &[f64],
    field: &'static str,
    reason: &'static str,
    ok: impl Fn(f64) -> bool,
) -> Result<()> {
    match values.iter().position(|&v| !ok(v)) {
        Some(index) => Err(Error::InvalidParticle {
            index,
            field,
            value: values[index],
            reason,
        }),
        None => Ok(()),
    }
}

fn check_h_rho(smoothing_length: &[f64], density: &[f64]) -> Result<()> {
    check_values(
        smoothing_length,
        "h",
        "smoothing length must be finite and > 0",
        |h| h.is_finite() && h > 0.0,
    )?;
    check_values(density, "rho", "density must be finite and > 0", |rho| {
        rho.is_finite() && rho > 0.0
    })
}

fn check_hydro(
    n: usize,
    input: &HydroInput,
    viscosity: &Viscosity,
    out: &HydroOutput,
) -> Result<()> {
    check_lengths(
        n,
        &[
            ("masses", input.masses.len()),
            ("smoothing_length", input.smoothing_length.len()),
            ("density", input.density.len()),
            ("velocity", input.velocity.len()),
            ("pressure", input.pressure.len()),
            ("sound_speed", input.sound_speed.len()),
            ("balsara", input.balsara.len()),
            ("acceleration", out.acceleration.len()),
            ("internal_energy_rate", out.internal_energy_rate.len()),
            ("max_signal_speed", out.max_signal_speed.len()),
        ],
    )?;
    viscosity.validate()?;
    check_h_rho(input.smoothing_length, input.density)?;
    check_values(
        input.pressure,
        "P",
        "pressure must be finite",
        f64::is_finite,
    )?;
    check_values(
        input.sound_speed,
        "c",
        "sound speed must be finite and ≥ 0",
        |c| c.is_finite() && c >= 0.0,
    )?;
    if viscosity.uses_balsara() {
        check_values(
            input.balsara,
            "balsara",
            "Balsara factor must be finite and ≥ 0",
            |f| f.is_finite() && f >= 0.0,
        )?;
    }
    Ok(())
}

fn check_gradients(
    n: usize,
    masses: &[f64],
    smoothing_length: &[f64],
    density: &[f64],
    velocity: &[Vec3],
    divergence: &[f64],
    curl: &[f64],
) -> Result<()> {
    check_lengths(
        n,
        &[
            ("masses", masses.len()),
            ("smoothing_length", smoothing_length.len()),
            ("density", density.len()),
            ("velocity", velocity.len()),
            ("divergence", divergence.len()),
            ("curl", curl.len()),
        ],
    )?;
    check_h_rho(smoothing_length, density)
}

/// The side of original particle `i` in [`force_pair`].
fn side(input: &HydroInput, balsara: bool, i: usize) -> ForceSide {
    let f = if balsara { input.balsara[i] } else { 1.0 };
    ForceSide::new(
        input.smoothing_length[i],
        input.density[i],
        input.pressure[i],
        input.sound_speed[i],
        f,
    )
}

#[inline(always)]
fn sub(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The O(N²) serial reference of [`hydro_forces`]: every pair (i, j) with r_ij < 2 max(h_i, h_j),
/// summed over j in original order, with the same [`force_pair`]. `positions` in original order.
///
/// # Errors
/// As [`hydro_forces`].
pub fn hydro_forces_brute_force<K: Kernel>(
    kernel: &K,
    positions: &[Vec3],
    input: &HydroInput,
    viscosity: Viscosity,
    out: &mut HydroOutput,
) -> Result<()> {
    let n = positions.len();
    check_hydro(n, input, &viscosity, out)?;
    let (alpha, beta) = viscosity.coefficients();
    let balsara = viscosity.uses_balsara();
    let support = kernel.support();
    for i in 0..n {
        let side_i = side(input, balsara, i);
        let support_i = support * input.smoothing_length[i];
        let (mut acc, mut du, mut v_sig) = ([0.0; 3], 0.0, 0.0f64);
        for j in 0..n {
            let dx = sub(&positions[i], &positions[j]);
            let r2 = distance2(&positions[i], &positions[j]);
            let support_j = support * input.smoothing_length[j];
            if !(r2 < support_i * support_i || r2 < support_j * support_j) {
                continue;
            }
            let dv = sub(&input.velocity[i], &input.velocity[j]);
            let pair = force_pair(
                kernel,
                dx,
                dv,
                r2,
                &side_i,
                &side(input, balsara, j),
                alpha,
                beta,
            );
            let s = input.masses[j] * pair.factor;
            for k in 0..3 {
                acc[k] -= s * dx[k];
            }
            du += input.masses[j] * pair.work;
            v_sig = v_sig.max(pair.signal_speed);
        }
        out.acceleration[i] = acc;
        out.internal_energy_rate[i] = 0.5 * du;
        out.max_signal_speed[i] = v_sig;
    }
    Ok(())
}

/// The O(N²) serial reference of [`velocity_gradients`]: (H6) over every pair, j in original order.
///
/// # Errors
/// As [`velocity_gradients`].
#[allow(clippy::too_many_arguments)]
pub fn velocity_gradients_brute_force<K: Kernel>(
    kernel: &K,
    positions: &[Vec3],
    masses: &[f64],
    smoothing_length: &[f64],
    density: &[f64],
    velocity: &[Vec3],
    divergence: &mut [f64],
    curl: &mut [f64],
) -> Result<()> {
    let n = positions.len();
    check_gradients(
        n,
        masses,
        smoothing_length,
        density,
        velocity,
        divergence,
        curl,
    )?;
    for i in 0..n {
        let h_inv_i = 1.0 / smoothing_length[i];
        let (mut div, mut rot) = (0.0, [0.0; 3]);
        for j in 0..n {
            let dx = sub(&positions[i], &positions[j]);
            let r2 = distance2(&positions[i], &positions[j]);
            let dv = sub(&velocity[i], &velocity[j]);
            let (d, c) =
                velocity_gradient_pair(kernel, dx, dv, r2, h_inv_i, 1.0 / smoothing_length[j]);
            div += masses[j] * d;
            for k in 0..3 {
                rot[k] += masses[j] * c[k];
            }
        }
        divergence[i] = -div / density[i];
        curl[i] = (rot[0] * rot[0] + rot[1] * rot[1] + rot[2] * rot[2]).sqrt() / density[i];
    }
    Ok(())
}

/// Lanes of the multi-accumulator sums (each lane sums its own subsequence of the candidates in
/// order; the lanes are combined in a fixed order, so the result depends only on the candidates).
const LANES: usize = 8;

/// Per-particle columns: in tree order for the whole set, or one leaf's candidates copied
/// contiguously.
struct Columns<const C: usize> {
    col: [Vec<f64>; C],
}

impl<const C: usize> Default for Columns<C> {
    fn default() -> Self {
        Columns {
            col: std::array::from_fn(|_| Vec::new()),
        }
    }
}

impl<const C: usize> Columns<C> {
    /// Copies the particles of `ranges` of `source` into these columns.
    fn load(&mut self, source: &Columns<C>, ranges: &[TreeRange]) {
        for (dst, src) in self.col.iter_mut().zip(&source.col) {
            dst.clear();
            for &(b, e) in ranges {
                dst.extend_from_slice(&src[b as usize..e as usize]);
            }
        }
    }

    fn len(&self) -> usize {
        self.col[0].len()
    }

    /// Copies the particles of `ranges` of `source` (tree order) that may interact with some
    /// particle of `leaf` into these columns, each in its lane.
    ///
    /// A leaf's candidate list (the leaves whose boxes may hold a neighbour of one of its
    /// particles) holds about 450 particles at N_N = 48, of which about 60 interact with any one
    /// particle. The candidates j beyond both supports for every particle of the leaf (distance to
    /// the leaf's box ≥ max(reach, s_j), reach the leaf's largest support radius) have pair terms
    /// that are all exactly zero, and are dropped; every other one keeps its lane: the candidate at
    /// position o of the full list goes to row k·[`LANES`] + o mod [`LANES`], k its rank among the
    /// kept candidates of its lane. Shorter lanes are padded with dropped candidates, whose terms
    /// are exactly zero. Each lane then adds the same non-zero terms in the same order as over the
    /// full list, so every sum keeps its bits, with about half the pairs to evaluate. Where no
    /// candidate can be dropped the full list is loaded.
    fn load_near(
        &mut self,
        source: &Columns<C>,
        ranges: &[TreeRange],
        tree: &Tree,
        leaf: usize,
        picks: &mut Picks,
    ) {
        let bounds = tree.leaf_bounds(leaf);
        let reach = tree.leaf_reach(leaf);
        let support = tree.support_radii();
        let (x, y, z) = (&source.col[X], &source.col[Y], &source.col[Z]);
        picks.candidates.clear();
        picks.keep.clear();
        for &(b, e) in ranges {
            let r = b as usize..e as usize;
            picks.candidates.extend(b..e);
            let near = x[r.clone()]
                .iter()
                .zip(&y[r.clone()])
                .zip(&z[r.clone()])
                .zip(&support[r])
                .map(|(((&xj, &yj), &zj), &s_j)| {
                    let d = |lo: f64, p: f64, hi: f64| (lo - p).max(0.0).max(p - hi);
                    let (dx, dy, dz) = (
                        d(bounds.lo[0], xj, bounds.hi[0]),
                        d(bounds.lo[1], yj, bounds.hi[1]),
                        d(bounds.lo[2], zj, bounds.hi[2]),
                    );
                    let s = reach.max(s_j);
                    (dx * dx + dy * dy + dz * dz < KEEP_MARGIN * (s * s)) as u8
                });
            picks.keep.extend(near);
        }
        // Any dropped candidate pads the short lanes: its terms are zero for every particle here.
        let Some(pad) = picks.keep.iter().position(|&k| k == 0) else {
            self.load(source, ranges);
            return;
        };
        let pad = picks.candidates[pad];
        let n = picks.candidates.len();
        let per_lane = n.div_ceil(LANES);
        picks.rows.clear();
        picks.rows.resize(per_lane * LANES, pad);
        let mut rows = 0;
        for l in 0..LANES {
            let mut k = 0;
            for o in (l..n).step_by(LANES) {
                if let Some(slot) = picks.rows.get_mut(k * LANES + l) {
                    *slot = picks.candidates[o];
                }
                k += picks.keep[o] as usize;
            }
            rows = rows.max(k);
        }
        // Past a lane's last kept candidate, its rows hold a dropped candidate or `pad`.
        let picks = &picks.rows[..rows * LANES];
        for (dst, src) in self.col.iter_mut().zip(&source.col) {
            dst.clear();
            dst.extend(picks.iter().map(|&t| src[t as usize]));
        }
    }
}

/// Scratch space of [`Columns::load_near`].
#[derive(Default)]
struct Picks {
    /// Tree indices of the full candidate list.
    candidates: Vec<u32>,
    /// Whether each candidate is kept.
    keep: Vec<u8>,
    /// Tree index of each row of the kept list.
    rows: Vec<u32>,
}

/// A candidate j is kept for a leaf if its distance² to the leaf's box is below this ·
/// max(reach, s_j)², reach the largest support radius in the leaf: a margin over rounding, so
/// that every pair with a non-zero kernel term is kept.
const KEEP_MARGIN: f64 = 1.0 + 1e-9;

// Column indices.
const X: usize = 0;
const Y: usize = 1;
const Z: usize = 2;
const VX: usize = 3;
const VY: usize = 4;
const VZ: usize = 5;
const M: usize = 6;
const H_INV: usize = 7;
const H: usize = 8;
const PT: usize = 9;
const CS: usize = 10;
const RHO: usize = 11;
const F: usize = 12;
const S2: usize = 13;

/// Columns of the velocity-gradient loop: x, y, z, vx, vy, vz, m, 1/h.
const GRADIENT_COLUMNS: usize = 8;
/// Columns of the force loop: those of the gradients and h, P/ρ², c, ρ, f, (support · h)².
const FORCE_COLUMNS: usize = 14;

/// One leaf's neighbour search state and candidate copies.
struct Scratch<const C: usize> {
    cache: NeighbourCache,
    ranges: Vec<TreeRange>,
    candidates: Columns<C>,
    picks: Picks,
}

impl<const C: usize> Default for Scratch<C> {
    fn default() -> Self {
        Scratch {
            cache: NeighbourCache::default(),
            ranges: Vec::new(),
            candidates: Columns::default(),
            picks: Picks::default(),
        }
    }
}

/// Columns x, y, z, vx, vy, vz, m, 1/h in tree order.
fn base_columns<const C: usize>(
    tree: &Tree,
    masses: &[f64],
    smoothing_length: &[f64],
    velocity: &[Vec3],
) -> Columns<C> {
    let mut a = Columns::<C>::default();
    let (x, y, z) = tree.coordinates();
    a.col[X] = x.to_vec();
    a.col[Y] = y.to_vec();
    a.col[Z] = z.to_vec();
    let v = tree.to_tree_order(velocity);
    for k in 0..3 {
        a.col[VX + k] = v.iter().map(|v| v[k]).collect();
    }
    a.col[M] = tree.to_tree_order(masses);
    a.col[H_INV] = tree
        .to_tree_order(smoothing_length)
        .iter()
        .map(|h| 1.0 / h)
        .collect();
    a
}

/// Runs `row(candidates, t, out_index)` for every particle t of every leaf, on the symmetric
/// candidates of its leaf (or its own, where the leaf needs per-particle lists), in parallel.
fn for_each_row<const C: usize, O, R>(tree: &Tree, a: &Columns<C>, out: O, row: &R)
where
    O: crate::tree::LeafOutput,
    R: Fn(&Columns<C>, usize, usize, &mut O) + Sync,
{
    tree.par_for_each_leaf(out, &|s: &mut Scratch<C>, leaf, mut o: O| {
        let (start, end) = tree.leaf_range(leaf);
        let per_particle = tree.leaf_needs_particle_lists(leaf) || {
            tree.leaf_neighbours_cached(leaf, PairRule::Symmetric, &mut s.cache, &mut s.ranges);
            ranges_len(&s.ranges) > LEAF_LIST_LIMIT
        };
        if !per_particle {
            s.candidates
                .load_near(a, &s.ranges, tree, leaf, &mut s.picks);
        }
        for t in start as usize..end as usize {
            if per_particle {
                tree.particle_neighbours(t, PairRule::Symmetric, &mut s.ranges);
                s.candidates.load(a, &s.ranges);
            }
            row(&s.candidates, t, t - start as usize, &mut o);
        }
    });
}

/// The columns of candidates `o..o + LANES` as arrays (so that the lane loops need no bounds
/// checks); `None` past the last whole chunk.
#[inline(always)]
fn lanes<const C: usize>(c: &Columns<C>, o: usize) -> Option<[&[f64; LANES]; C]> {
    let mut out = [&[0.0; LANES]; C];
    for (dst, col) in out.iter_mut().zip(&c.col) {
        *dst = col.get(o..)?.first_chunk::<LANES>()?;
    }
    Some(out)
}

/// (H6) for particle t (tree order) over the candidates `c`: (Σ_j m_j v_ij·∇W̄, Σ_j m_j v_ij×∇W̄).
#[inline(always)]
fn gradient_row<K: Kernel>(
    kernel: &K,
    c: &Columns<GRADIENT_COLUMNS>,
    a: &Columns<GRADIENT_COLUMNS>,
    t: usize,
) -> (f64, Vec3) {
    let xi = [a.col[X][t], a.col[Y][t], a.col[Z][t]];
    let vi = [a.col[VX][t], a.col[VY][t], a.col[VZ][t]];
    let h_inv_i = a.col[H_INV][t];
    let mut div = [0.0f64; LANES];
    let mut rot = [[0.0f64; LANES]; 3];
    // `get(q)` reads column q of the candidate.
    let term = |get: &dyn Fn(usize) -> f64| {
        let dx = [xi[0] - get(X), xi[1] - get(Y), xi[2] - get(Z)];
        let dv = [vi[0] - get(VX), vi[1] - get(VY), vi[2] - get(VZ)];
        let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
        let (d, r) = velocity_gradient_pair(kernel, dx, dv, r2, h_inv_i, get(H_INV));
        let m = get(M);
        (m * d, [m * r[0], m * r[1], m * r[2]])
    };
    let n = c.len();
    let chunks = n / LANES;
    for k in 0..chunks {
        let Some(j) = lanes(c, k * LANES) else { break };
        for l in 0..LANES {
            let (d, r) = term(&|q| j[q][l]);
            div[l] += d;
            for (lane, d) in rot.iter_mut().zip(r) {
                lane[l] += d;
            }
        }
    }
    for (l, o) in (chunks * LANES..n).enumerate() {
        let (d, r) = term(&|q| c.col[q][o]);
        div[l] += d;
        for (lane, d) in rot.iter_mut().zip(r) {
            lane[l] += d;
        }
    }
    let mut d_sum = 0.0;
    let mut r_sum = [0.0; 3];
    for l in 0..LANES {
        d_sum += div[l];
        for (sum, lane) in r_sum.iter_mut().zip(&rot) {
            *sum += lane[l];
        }
    }
    (d_sum, r_sum)
}

/// The velocity divergence and curl magnitude of (H6), in original order, for the particles the
/// `tree` was built on: (∇·v)_i = −(1/ρ_i) Σ_j m_j v_ij·∇_i W̄_ij and |∇×v|_i =
/// |(1/ρ_i) Σ_j m_j v_ij × ∇_i W̄_ij| over the pairs with r_ij < 2 max(h_i, h_j). Parallel on the
/// current rayon pool and bit-identical for any number of threads. Sets the tree's smoothing
/// lengths to `smoothing_length`.
///
/// # Errors
/// [`Error::LengthMismatch`] for a slice not of the tree's length; [`Error::InvalidParticle`]
/// naming `h` or `rho` for a smoothing length or density that is not finite and > 0.
#[allow(clippy::too_many_arguments)]
pub fn velocity_gradients<K: Kernel>(
    kernel: &K,
    tree: &mut Tree,
    masses: &[f64],
    smoothing_length: &[f64],
    density: &[f64],
    velocity: &[Vec3],
    divergence: &mut [f64],
    curl: &mut [f64],
) -> Result<()> {
    let n = tree.len();
    check_gradients(
        n,
        masses,
        smoothing_length,
        density,
        velocity,
        divergence,
        curl,
    )?;
    tree.set_smoothing_lengths(smoothing_length, kernel.support())?;
    let tree = &*tree;
    let a = base_columns::<GRADIENT_COLUMNS>(tree, masses, smoothing_length, velocity);
    let rho_t = tree.to_tree_order(density);
    let (mut div_t, mut curl_t) = (vec![0.0f64; n], vec![0.0f64; n]);
    for_each_row(
        tree,
        &a,
        (&mut div_t[..], &mut curl_t[..]),
        &|c, t, o, (div, rot): &mut (&mut [f64], &mut [f64])| {
            let (d, r) = gradient_row(kernel, c, &a, t);
            div[o] = -d / rho_t[t];
            rot[o] = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() / rho_t[t];
        },
    );
    tree.scatter_to_original(&div_t, divergence);
    tree.scatter_to_original(&curl_t, curl);
    Ok(())
}

/// Sums of one particle's row of [`density_and_velocity_gradients`].
struct DensityGradientSums {
    /// Σ_j m_j [W(r_ij, h_i) + W(r_ij, h_j)] (twice ρ_i).
    density: f64,
    /// Gather count N_i.
    count: u32,
    /// Σ_j m_j v_ij·∇_i W̄_ij.
    divergence: f64,
    /// Σ_j m_j v_ij×∇_i W̄_ij.
    curl: Vec3,
}

/// The density (Faber 2003, eq. 4), the gather count and (H6) for particle t (tree order) over
/// the candidates `c`, in one walk over the pairs. Every term is the one of
/// [`density`](crate::density::density) and [`gradient_row`], split over the same lanes in the
/// same order, so each sum has the bits of the separate pass.
#[inline(always)]
fn density_gradient_row<K: Kernel>(
    kernel: &K,
    c: &Columns<GRADIENT_COLUMNS>,
    a: &Columns<GRADIENT_COLUMNS>,
    t: usize,
    support2_i: f64,
) -> DensityGradientSums {
    let xi = [a.col[X][t], a.col[Y][t], a.col[Z][t]];
    let vi = [a.col[VX][t], a.col[VY][t], a.col[VZ][t]];
    let h_inv_i = a.col[H_INV][t];
    let mut rho = [0.0f64; LANES];
    let mut cnt = [0u32; LANES];
    let mut div = [0.0f64; LANES];
    let mut rot = [[0.0f64; LANES]; 3];
    // `get(q)` reads column q of the candidate.
    let term = |get: &dyn Fn(usize) -> f64| {
        let dx = [xi[0] - get(X), xi[1] - get(Y), xi[2] - get(Z)];
        let dv = [vi[0] - get(VX), vi[1] - get(VY), vi[2] - get(VZ)];
        let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
        let h_inv_j = get(H_INV);
        let r = r2.sqrt();
        let w = density_pair(kernel, r, h_inv_i) + density_pair(kernel, r, h_inv_j);
        let (d, rt) = velocity_gradient_pair(kernel, dx, dv, r2, h_inv_i, h_inv_j);
        let m = get(M);
        (
            m * w,
            (r2 < support2_i) as u32,
            m * d,
            [m * rt[0], m * rt[1], m * rt[2]],
        )
    };
    let n = c.len();
    let chunks = n / LANES;
    for k in 0..chunks {
        let Some(j) = lanes(c, k * LANES) else { break };
        for l in 0..LANES {
            let (w, inside, d, r) = term(&|q| j[q][l]);
            rho[l] += w;
            cnt[l] += inside;
            div[l] += d;
            for (lane, d) in rot.iter_mut().zip(r) {
                lane[l] += d;
            }
        }
    }
    for (l, o) in (chunks * LANES..n).enumerate() {
        let (w, inside, d, r) = term(&|q| c.col[q][o]);
        rho[l] += w;
        cnt[l] += inside;
        div[l] += d;
        for (lane, d) in rot.iter_mut().zip(r) {
            lane[l] += d;
        }
    }
    let mut sums = DensityGradientSums {
        density: 0.0,
        count: 0,
        divergence: 0.0,
        curl: [0.0; 3],
    };
    for l in 0..LANES {
        sums.density += rho[l];
        sums.count += cnt[l];
        sums.divergence += div[l];
        for (sum, lane) in sums.curl.iter_mut().zip(&rot) {
            *sum += lane[l];
        }
    }
    sums
}

/// The density and gather counts of [`density`](crate::density::density) and the velocity
/// divergence and curl magnitude of [`velocity_gradients`], in one walk over the pairs: (H6)
/// divides by ρ_i only, so its sums need no density of the neighbours and are taken beside
/// ρ_i = ½ Σ_j m_j [W(r_ij, h_i) + W(r_ij, h_j)], then divided by it. Each output has the bits of
/// the separate passes (same candidates, terms and lanes), so it is bit-identical for any number
/// of threads. Outputs in original order; sets the tree's smoothing lengths to
/// `smoothing_length`.
///
/// # Errors
/// [`Error::LengthMismatch`] for a slice not of the tree's length; [`Error::InvalidParticle`]
/// naming `h` for a smoothing length that is not finite and > 0.
#[allow(clippy::too_many_arguments)]
pub fn density_and_velocity_gradients<K: Kernel>(
    kernel: &K,
    tree: &mut Tree,
    masses: &[f64],
    smoothing_length: &[f64],
    velocity: &[Vec3],
    density: &mut [f64],
    neighbour_count: &mut [u32],
    divergence: &mut [f64],
    curl: &mut [f64],
) -> Result<()> {
    let n = tree.len();
    check_lengths(
        n,
        &[
            ("masses", masses.len()),
            ("smoothing_length", smoothing_length.len()),
            ("velocity", velocity.len()),
            ("density", density.len()),
            ("neighbour_count", neighbour_count.len()),
            ("divergence", divergence.len()),
            ("curl", curl.len()),
        ],
    )?;
    check_values(
        smoothing_length,
        "h",
        "smoothing length must be finite and > 0",
        |h| h.is_finite() && h > 0.0,
    )?;
    let support = kernel.support();
    tree.set_smoothing_lengths(smoothing_length, support)?;
    let tree = &*tree;
    let a = base_columns::<GRADIENT_COLUMNS>(tree, masses, smoothing_length, velocity);
    let support2: Vec<f64> = tree.support_radii().iter().map(|s| s * s).collect();
    let (mut rho_t, mut count_t) = (vec![0.0f64; n], vec![0u32; n]);
    let (mut div_t, mut curl_t) = (vec![0.0f64; n], vec![0.0f64; n]);
    type Out<'s> = (
        (&'s mut [f64], &'s mut [u32]),
        (&'s mut [f64], &'s mut [f64]),
    );
    let out = (
        (&mut rho_t[..], &mut count_t[..]),
        (&mut div_t[..], &mut curl_t[..]),
    );
    for_each_row(
        tree,
        &a,
        out,
        &|c, t, o, ((rho, cnt), (div, rot)): &mut Out| {
            let sums = density_gradient_row(kernel, c, &a, t, support2[t]);
            let rho_i = 0.5 * sums.density;
            let r = sums.curl;
            rho[o] = rho_i;
            cnt[o] = sums.count;
            div[o] = -sums.divergence / rho_i;
            rot[o] = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() / rho_i;
        },
    );
    tree.scatter_to_original(&rho_t, density);
    tree.scatter_to_original(&count_t, neighbour_count);
    tree.scatter_to_original(&div_t, divergence);
    tree.scatter_to_original(&curl_t, curl);
    Ok(())
}

/// Sums of one particle's force row.
struct ForceSums {
    acceleration: Vec3,
    work: f64,
    signal_speed: f64,
}

/// (H2), (H3), (H7) for particle t (tree order) over the candidates `c`: −Σ m_j F_ij x_ij,
/// Σ m_j F_ij v_ij·x_ij and max v_sig,ij over the pairs with r_ij² < max(s_i², s_j²).
#[inline(always)]
fn force_row<K: Kernel>(
    kernel: &K,
    c: &Columns<FORCE_COLUMNS>,
    a: &Columns<FORCE_COLUMNS>,
    t: usize,
    alpha: f64,
    beta: f64,
) -> ForceSums {
    let xi = [a.col[X][t], a.col[Y][t], a.col[Z][t]];
    let vi = [a.col[VX][t], a.col[VY][t], a.col[VZ][t]];
    let side_i = ForceSide {
        h: a.col[H][t],
        h_inv: a.col[H_INV][t],
        pressure_term: a.col[PT][t],
        sound_speed: a.col[CS][t],
        density: a.col[RHO][t],
        balsara: a.col[F][t],
    };
    let s2_i = a.col[S2][t];
    let mut acc = [[0.0f64; LANES]; 3];
    let mut work = [0.0f64; LANES];
    let mut v_sig = [0.0f64; LANES];
    // `get(q)` reads column q of the candidate.
    let term = |get: &dyn Fn(usize) -> f64| {
        let dx = [xi[0] - get(X), xi[1] - get(Y), xi[2] - get(Z)];
        let dv = [vi[0] - get(VX), vi[1] - get(VY), vi[2] - get(VZ)];
        let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
        let side_j = ForceSide {
            h: get(H),
            h_inv: get(H_INV),
            pressure_term: get(PT),
            sound_speed: get(CS),
            density: get(RHO),
            balsara: get(F),
        };
        let pair = force_pair(kernel, dx, dv, r2, &side_i, &side_j, alpha, beta);
        let m = get(M);
        let s = m * pair.factor;
        let inside = r2 < s2_i || r2 < get(S2);
        let signal = if inside { pair.signal_speed } else { 0.0 };
        (
            [-(s * dx[0]), -(s * dx[1]), -(s * dx[2])],
            m * pair.work,
            signal,
        )
    };
    let n = c.len();
    let chunks = n / LANES;
    for k in 0..chunks {
        let Some(j) = lanes(c, k * LANES) else { break };
        for l in 0..LANES {
            let (da, dw, vs) = term(&|q| j[q][l]);
            for (lane, d) in acc.iter_mut().zip(da) {
                lane[l] += d;
            }
            work[l] += dw;
            v_sig[l] = v_sig[l].max(vs);
        }
    }
    for (l, o) in (chunks * LANES..n).enumerate() {
        let (da, dw, vs) = term(&|q| c.col[q][o]);
        for (lane, d) in acc.iter_mut().zip(da) {
            lane[l] += d;
        }
        work[l] += dw;
        v_sig[l] = v_sig[l].max(vs);
    }
    let mut sums = ForceSums {
        acceleration: [0.0; 3],
        work: 0.0,
        signal_speed: 0.0,
    };
    for l in 0..LANES {
        for (sum, lane) in sums.acceleration.iter_mut().zip(&acc) {
            *sum += lane[l];
        }
        sums.work += work[l];
        sums.signal_speed = sums.signal_speed.max(v_sig[l]);
    }
    sums
}

/// The columns of the force loop in tree order.
fn force_columns(
    tree: &Tree,
    input: &HydroInput,
    viscosity: Viscosity,
    support: f64,
) -> Columns<FORCE_COLUMNS> {
    let mut a =
        base_columns::<FORCE_COLUMNS>(tree, input.masses, input.smoothing_length, input.velocity);
    a.col[H] = tree.to_tree_order(input.smoothing_length);
    let rho = tree.to_tree_order(input.density);
    a.col[PT] = tree
        .to_tree_order(input.pressure)
        .iter()
        .zip(&rho)
        .map(|(p, r)| p / (r * r))
        .collect();
    a.col[CS] = tree.to_tree_order(input.sound_speed);
    a.col[F] = if viscosity.uses_balsara() {
        tree.to_tree_order(input.balsara)
    } else {
        vec![1.0; tree.len()]
    };
    a.col[S2] = a.col[H]
        .iter()
        .map(|h| (support * h) * (support * h))
        .collect();
    a.col[RHO] = rho;
    a
}

/// The hydrodynamic accelerations (H2), internal-energy rates (H3) and maximum signal speeds (H7),
/// in original order, for the particles the `tree` was built on, with viscosity `viscosity`.
///
/// Each particle's sums run over the pairs with r_ij < 2 max(h_i, h_j), gathered from the tree in
/// tree order; leaves run in parallel on the current rayon pool and the result is bit-identical
/// for any number of threads. Sets the tree's smoothing lengths to `input.smoothing_length`.
///
/// # Errors
/// [`Error::LengthMismatch`] for a slice not of the tree's length; [`Error::InvalidParameter`]
/// naming `alpha` or `beta` if one is negative or not finite; [`Error::InvalidParticle`] naming
/// `h` or `rho` (not finite and > 0), `P` (not finite), `c` (not finite and ≥ 0) or, with
/// [`Viscosity::MonaghanBalsara`], `balsara` (not finite and ≥ 0).
pub fn hydro_forces<K: Kernel>(
    kernel: &K,
    tree: &mut Tree,
    input: &HydroInput,
    viscosity: Viscosity,
    out: &mut HydroOutput,
) -> Result<()> {
    let n = tree.len();
    check_hydro(n, input, &viscosity, out)?;
    let support = kernel.support();
    tree.set_smoothing_lengths(input.smoothing_length, support)?;
    let tree = &*tree;
    let (alpha, beta) = viscosity.coefficients();
    let a = force_columns(tree, input, viscosity, support);
    let mut acc_t = vec![[0.0f64; 3]; n];
    let mut du_t = vec![0.0f64; n];
    let mut v_sig_t = vec![0.0f64; n];
    type Out<'s> = ((&'s mut [Vec3], &'s mut [f64]), &'s mut [f64]);
    for_each_row(
        tree,
        &a,
        ((&mut acc_t[..], &mut du_t[..]), &mut v_sig_t[..]),
        &|c, t, o, ((acc, du), v_sig): &mut Out| {
            let sums = force_row(kernel, c, &a, t, alpha, beta);
            acc[o] = sums.acceleration;
            du[o] = 0.5 * sums.work;
            v_sig[o] = sums.signal_speed;
        },
    );
    tree.scatter_to_original(&acc_t, out.acceleration);
    tree.scatter_to_original(&du_t, out.internal_energy_rate);
    tree.scatter_to_original(&v_sig_t, out.max_signal_speed);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Tabulated, WendlandC4, M4};
    use crate::setup::Xoshiro256PlusPlus;

    fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * rng.uniform_f64()
    }

    fn random_vec(rng: &mut Xoshiro256PlusPlus, scale: f64) -> Vec3 {
        std::array::from_fn(|_| uniform(rng, -scale, scale))
    }

    fn random_side(rng: &mut Xoshiro256PlusPlus) -> ForceSide {
        ForceSide::new(
            uniform(rng, 0.3, 1.0),
            uniform(rng, 0.5, 3.0),
            uniform(rng, 0.0, 2.0),
            uniform(rng, 0.1, 1.5),
            uniform(rng, 0.0, 1.0),
        )
    }

    fn neg(v: Vec3) -> Vec3 {
        [-v[0], -v[1], -v[2]]
    }

    #[test]
    fn pair_terms_are_symmetric_bit_for_bit() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        for _ in 0..20_000 {
            let (a, b) = (random_side(&mut rng), random_side(&mut rng));
            let dx = random_vec(&mut rng, 1.2);
            let dv = random_vec(&mut rng, 2.0);
            let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
            let r2_swapped = {
                let d = neg(dx);
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            };
            assert_eq!(r2.to_bits(), r2_swapped.to_bits());
            let ij = force_pair(&M4, dx, dv, r2, &a, &b, 1.0, 2.0);
            let ji = force_pair(&M4, neg(dx), neg(dv), r2, &b, &a, 1.0, 2.0);
            assert_eq!(ij.factor.to_bits(), ji.factor.to_bits());
            assert_eq!(ij.work.to_bits(), ji.work.to_bits());
            assert_eq!(ij.signal_speed.to_bits(), ji.signal_speed.to_bits());
            let (d_ij, c_ij) = velocity_gradient_pair(&M4, dx, dv, r2, a.h_inv, b.h_inv);
            let (d_ji, c_ji) = velocity_gradient_pair(&M4, neg(dx), neg(dv), r2, b.h_inv, a.h_inv);
            assert_eq!(d_ij.to_bits(), d_ji.to_bits());
            assert_eq!(c_ij.map(f64::to_bits), c_ji.map(f64::to_bits));
        }
    }

    #[test]
    fn gradient_matches_finite_differences_of_the_symmetrised_kernel() {
        // With P_i/ρ_i² = 1, P_j = 0 and no viscosity, F_ij x_ij = ∇_i W̄_ij (H1). Central
        // differences with step 1e-6 h: truncation ~1e-12 and rounding ~1e-10 of max|W'|.
        let kernels: Vec<Box<dyn Fn(f64, f64) -> f64>> = vec![
            Box::new(|r, h| M4.w(r, h)),
            Box::new(|r, h| WendlandC4.w(r, h)),
        ];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        for (k, w) in kernels.iter().enumerate() {
            for _ in 0..2000 {
                let (h_i, h_j) = (uniform(&mut rng, 0.3, 1.0), uniform(&mut rng, 0.3, 1.0));
                let side_i = ForceSide {
                    h: h_i,
                    h_inv: 1.0 / h_i,
                    pressure_term: 1.0,
                    sound_speed: 1.0,
                    density: 1.0,
                    balsara: 1.0,
                };
                let side_j = ForceSide {
                    h: h_j,
                    h_inv: 1.0 / h_j,
                    pressure_term: 0.0,
                    ..side_i
                };
                let dx = random_vec(&mut rng, 1.2);
                let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
                let factor = if k == 0 {
                    force_pair(&M4, dx, [0.0; 3], r2, &side_i, &side_j, 0.0, 0.0).factor
                } else {
                    force_pair(&WendlandC4, dx, [0.0; 3], r2, &side_i, &side_j, 0.0, 0.0).factor
                };
                let w_bar = |x: Vec3| {
                    let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
                    0.5 * (w(r, h_i) + w(r, h_j))
                };
                let step = 1e-6 * h_i.min(h_j);
                let scale = 1.0 / h_i.min(h_j).powi(4);
                for q in 0..3 {
                    let (mut plus, mut minus) = (dx, dx);
                    plus[q] += step;
                    minus[q] -= step;
                    let fd = (w_bar(plus) - w_bar(minus)) / (2.0 * step);
                    assert!(
                        (factor * dx[q] - fd).abs() <= 1e-8 * scale,
                        "kernel {k}, axis {q}: {} vs {fd}",
                        factor * dx[q]
                    );
                }
            }
        }
    }

    #[test]
    fn viscosity_follows_monaghan_1992() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let kernel = Tabulated::default_for(M4);
        for _ in 0..5000 {
            let (a, b) = (random_side(&mut rng), random_side(&mut rng));
            let dx = random_vec(&mut rng, 1.0);
            let dv = random_vec(&mut rng, 2.0);
            let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
            let (alpha, beta) = (0.7, 1.6);
            let with = force_pair(&kernel, dx, dv, r2, &a, &b, alpha, beta);
            let without = force_pair(&kernel, dx, dv, r2, &a, &b, 0.0, 0.0);
            let grad =
                0.5 * (kernel.dw_dr(r2.sqrt(), a.h) + kernel.dw_dr(r2.sqrt(), b.h)) / r2.sqrt();
            let v_dot_x: f64 = (0..3).map(|k| dv[k] * dx[k]).sum();
            let h = 0.5 * (a.h + b.h);
            let expected_pi = if v_dot_x < 0.0 {
                let mu = h * v_dot_x / (r2 + 0.01 * h * h);
                0.5 * (a.balsara + b.balsara)
                    * (-alpha * 0.5 * (a.sound_speed + b.sound_speed) * mu + beta * mu * mu)
                    / (0.5 * (a.density + b.density))
            } else {
                0.0
            };
            if v_dot_x >= 0.0 {
                assert_eq!(with, without, "a receding pair has no viscosity");
            }
            if grad == 0.0 {
                continue;
            }
            let pi = (with.factor - without.factor) / grad;
            let scale = (a.pressure_term + b.pressure_term + expected_pi).abs();
            assert!(
                (pi - expected_pi).abs() <= 1e-10 * scale.max(1e-300),
                "Π = {pi}, expected {expected_pi}"
            );
            assert!(expected_pi >= 0.0);
            // (H7): c_i + c_j − 3 min(0, v_ij·x_ij / r).
            let expected_sig = a.sound_speed + b.sound_speed - 3.0 * v_dot_x.min(0.0) / r2.sqrt();
            assert!((with.signal_speed - expected_sig).abs() <= 1e-14 * expected_sig);
            // The AV work is ≥ 0: Π ∇W̄·v_ij ≥ 0 for approaching pairs (W' ≤ 0).
            assert!(with.work - without.work >= -1e-15 * without.work.abs());
        }
    }

    #[test]
    fn coincident_and_self_pairs_exert_no_force() {
        let s = ForceSide::new(0.5, 1.0, 1.0, 1.0, 1.0);
        let pair = force_pair(&M4, [0.0; 3], [1.0, -2.0, 0.5], 0.0, &s, &s, 1.0, 2.0);
        assert_eq!((pair.factor, pair.work, pair.signal_speed), (0.0, 0.0, 2.0));
        assert_eq!(
            velocity_gradient_pair(&M4, [0.0; 3], [1.0, 0.0, 0.0], 0.0, 2.0, 2.0),
            (0.0, [0.0; 3])
        );
        // Beyond both supports.
        let far = force_pair(
            &M4,
            [1.1, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            1.21,
            &s,
            &s,
            1.0,
            2.0,
        );
        assert_eq!((far.factor, far.work), (0.0, 0.0));
    }

    #[test]
    fn balsara_limits() {
        assert_eq!(balsara_switch(0.0, 3.0, 1.0, 1.0), 0.0);
        assert!((balsara_switch(-3.0, 0.0, 1.0, 0.1) - 3.0 / (3.0 + 1e-3)).abs() < 1e-15);
        assert_eq!(balsara_switch(0.0, 0.0, 0.0, 1.0), 1.0);
        assert!((balsara_switch(1.0, 1.0, 0.0, 1.0) - 0.5).abs() < 1e-15);
        let mut f = [0.0; 2];
        balsara_factors(&[1.0, 0.0], &[0.0, 1.0], &[0.0, 0.0], &[1.0, 1.0], &mut f).unwrap();
        assert_eq!(f, [1.0, 0.0]);
        let err =
            balsara_factors(&[1.0, 0.0], &[0.0], &[0.0, 0.0], &[1.0, 1.0], &mut f).unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "curl",
                found: 1,
                expected: 2
            }
        ));
    }

    #[test]
    fn viscosity_choices() {
        assert_eq!(
            Viscosity::default(),
            Viscosity::MonaghanBalsara {
                alpha: 1.0,
                beta: 2.0
            }
        );
        assert_eq!(Viscosity::Off.coefficients(), (0.0, 0.0));
        assert!(!Viscosity::Monaghan {
            alpha: 1.0,
            beta: 2.0
        }
        .uses_balsara());
        assert!(Viscosity::default().uses_balsara());
        assert!(Viscosity::default().validate().is_ok());
        let err = Viscosity::Monaghan {
            alpha: -1.0,
            beta: 2.0,
        }
        .validate()
        .unwrap_err();
        assert!(matches!(&err, Error::InvalidParameter { name, .. } if name == "alpha"));
        let err = Viscosity::MonaghanBalsara {
            alpha: 1.0,
            beta: f64::NAN,
        }
        .validate()
        .unwrap_err();
        assert!(matches!(&err, Error::InvalidParameter { name, .. } if name == "beta"));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let p = vec![[0.0; 3], [0.5, 0.0, 0.0], [0.0, 0.7, 0.0]];
        let mut tree = Tree::build(&p).unwrap();
        let ones = [1.0; 3];
        let mut bad_h = ones;
        bad_h[2] = 0.0;
        let v = [[0.0; 3]; 3];
        let input = HydroInput {
            masses: &ones,
            smoothing_length: &ones,
            density: &ones,
            velocity: &v,
            pressure: &ones,
            sound_speed: &ones,
            balsara: &ones,
        };
        let (mut a, mut du, mut vs) = ([[0.0; 3]; 3], [0.0; 3], [0.0; 3]);
        let mut out = HydroOutput {
            acceleration: &mut a,
            internal_energy_rate: &mut du,
            max_signal_speed: &mut vs,
        };
        assert!(hydro_forces(&M4, &mut tree, &input, Viscosity::default(), &mut out).is_ok());
        let err = hydro_forces(
            &M4,
            &mut tree,
            &HydroInput {
                smoothing_length: &bad_h,
                ..input
            },
            Viscosity::Off,
            &mut out,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 2,
                field: "h",
                ..
            }
        ));
        let err = hydro_forces(
            &M4,
            &mut tree,
            &HydroInput {
                density: &[1.0, -1.0, 1.0],
                ..input
            },
            Viscosity::Off,
            &mut out,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 1,
                field: "rho",
                ..
            }
        ));
        let err = hydro_forces(
            &M4,
            &mut tree,
            &HydroInput {
                pressure: &[f64::NAN, 1.0, 1.0],
                ..input
            },
            Viscosity::Off,
            &mut out,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 0,
                field: "P",
                ..
            }
        ));
        let err = hydro_forces(
            &M4,
            &mut tree,
            &HydroInput {
                sound_speed: &[1.0, 1.0, -1.0],
                ..input
            },
            Viscosity::Off,
            &mut out,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 2,
                field: "c",
                ..
            }
        ));
        let err = hydro_forces(
            &M4,
            &mut tree,
            &HydroInput {
                balsara: &[1.0, f64::NAN, 1.0],
                ..input
            },
            Viscosity::default(),
            &mut out,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 1,
                field: "balsara",
                ..
            }
        ));
        let err = hydro_forces(
            &M4,
            &mut tree,
            &HydroInput {
                masses: &[1.0; 2],
                ..input
            },
            Viscosity::Off,
            &mut out,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "masses",
                found: 2,
                expected: 3
            }
        ));
        let err = hydro_forces(
            &M4,
            &mut tree,
            &input,
            Viscosity::Monaghan {
                alpha: 1.0,
                beta: -2.0,
            },
            &mut out,
        )
        .unwrap_err();
        assert!(matches!(&err, Error::InvalidParameter { name, .. } if name == "beta"));
        let err =
            hydro_forces_brute_force(&M4, &p[..2], &input, Viscosity::Off, &mut out).unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "masses",
                found: 3,
                expected: 2
            }
        ));
        let (mut div, mut curl) = ([0.0; 3], [0.0; 2]);
        let err = velocity_gradients(&M4, &mut tree, &ones, &ones, &ones, &v, &mut div, &mut curl)
            .unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "curl",
                found: 2,
                expected: 3
            }
        ));
        let mut curl = [0.0; 3];
        let err = velocity_gradients(
            &M4, &mut tree, &ones, &bad_h, &ones, &v, &mut div, &mut curl,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 2,
                field: "h",
                ..
            }
        ));
    }

    #[test]
    fn small_set_matches_brute_force() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        let n = 400;
        let p: Vec<Vec3> = (0..n)
            .map(|_| std::array::from_fn(|_| rng.uniform_f64()))
            .collect();
        let m: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.5, 1.5)).collect();
        let h: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.05, 0.2)).collect();
        let rho: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.5, 2.0)).collect();
        let pr: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.1, 1.0)).collect();
        let c: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.3, 1.0)).collect();
        let f: Vec<f64> = (0..n).map(|_| rng.uniform_f64()).collect();
        let v: Vec<Vec3> = (0..n).map(|_| random_vec(&mut rng, 1.0)).collect();
        let input = HydroInput {
            masses: &m,
            smoothing_length: &h,
            density: &rho,
            velocity: &v,
            pressure: &pr,
            sound_speed: &c,
            balsara: &f,
        };
        let run = |brute: bool| {
            let (mut a, mut du, mut vs) = (vec![[0.0; 3]; n], vec![0.0; n], vec![0.0; n]);
            let mut out = HydroOutput {
                acceleration: &mut a,
                internal_energy_rate: &mut du,
                max_signal_speed: &mut vs,
            };
            if brute {
                hydro_forces_brute_force(&M4, &p, &input, Viscosity::default(), &mut out).unwrap();
            } else {
                let mut tree = Tree::build(&p).unwrap();
                hydro_forces(&M4, &mut tree, &input, Viscosity::default(), &mut out).unwrap();
            }
            (a, du, vs)
        };
        let (fast, brute) = (run(false), run(true));
        let a_scale = brute
            .0
            .iter()
            .map(|a| a.iter().map(|x| x.abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        let du_scale = brute.1.iter().fold(0.0f64, |s, x| s.max(x.abs()));
        for i in 0..n {
            for k in 0..3 {
                assert!(
                    (fast.0[i][k] - brute.0[i][k]).abs() <= 1e-12 * a_scale,
                    "{i}"
                );
            }
            assert!((fast.1[i] - brute.1[i]).abs() <= 1e-12 * du_scale, "{i}");
            assert_eq!(fast.2[i], brute.2[i], "{i}");
        }
        let (mut d_fast, mut c_fast, mut d_brute, mut c_brute) =
            (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut tree = Tree::build(&p).unwrap();
        velocity_gradients(&M4, &mut tree, &m, &h, &rho, &v, &mut d_fast, &mut c_fast).unwrap();
        velocity_gradients_brute_force(&M4, &p, &m, &h, &rho, &v, &mut d_brute, &mut c_brute)
            .unwrap();
        let scale = d_brute
            .iter()
            .chain(&c_brute)
            .fold(0.0f64, |s, x| s.max(x.abs()));
        for i in 0..n {
            assert!((d_fast[i] - d_brute[i]).abs() <= 1e-12 * scale);
            assert!((c_fast[i] - c_brute[i]).abs() <= 1e-12 * scale);
        }
    }

    /// Clustered positions (background, a tight clump, a thin sheet), masses, velocities and
    /// smoothing lengths from N_N = 40 perturbed by up to ×2 either way, so that neighbourhoods
    /// are far from reflexive and the per-particle list fallbacks run.
    fn clustered_set(n: usize, seed: u64) -> (Vec<Vec3>, Vec<f64>, Vec<Vec3>, Vec<f64>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let p: Vec<Vec3> = (0..n)
            .map(|i| match i % 3 {
                0 => std::array::from_fn(|_| rng.uniform_f64()),
                1 => std::array::from_fn(|_| 0.3 + 1e-3 * rng.uniform_f64()),
                _ => [
                    rng.uniform_f64(),
                    0.5 + 1e-4 * rng.uniform_f64(),
                    rng.uniform_f64(),
                ],
            })
            .collect();
        let m: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.5, 1.5)).collect();
        let v: Vec<Vec3> = (0..n).map(|_| random_vec(&mut rng, 1.0)).collect();
        let tree = Tree::build(&p).unwrap();
        let mut h = crate::smoothing::exact_smoothing_lengths(&tree, 40, 2.0).unwrap();
        for h in h.iter_mut() {
            *h *= uniform(&mut rng, 0.5, 2.0);
        }
        (p, m, v, h)
    }

    /// ρ, N_i, ∇·v, |∇×v| of the fused pass on a fresh tree, on a pool of `threads` threads.
    fn fused(
        threads: usize,
        p: &[Vec3],
        m: &[f64],
        v: &[Vec3],
        h: &[f64],
    ) -> (Vec<f64>, Vec<u32>, Vec<f64>, Vec<f64>) {
        let n = p.len();
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut tree = Tree::build(p).unwrap();
                let (mut rho, mut cnt, mut div, mut curl) =
                    (vec![0.0; n], vec![0; n], vec![0.0; n], vec![0.0; n]);
                density_and_velocity_gradients(
                    &M4, &mut tree, m, h, v, &mut rho, &mut cnt, &mut div, &mut curl,
                )
                .unwrap();
                (rho, cnt, div, curl)
            })
    }

    fn bits(x: &[f64]) -> Vec<u64> {
        x.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn fused_density_and_gradients_equal_the_separate_passes_bit_for_bit() {
        let (p, m, v, h) = clustered_set(6000, 7);
        let n = p.len();
        let (rho, cnt, div, curl) = fused(1, &p, &m, &v, &h);
        let mut tree = Tree::build(&p).unwrap();
        let (mut rho_ref, mut cnt_ref) = (vec![0.0; n], vec![0; n]);
        crate::density::density(&M4, &mut tree, &m, &h, &mut rho_ref, &mut cnt_ref).unwrap();
        let (mut div_ref, mut curl_ref) = (vec![0.0; n], vec![0.0; n]);
        velocity_gradients(
            &M4,
            &mut tree,
            &m,
            &h,
            &rho_ref,
            &v,
            &mut div_ref,
            &mut curl_ref,
        )
        .unwrap();
        assert_eq!(bits(&rho), bits(&rho_ref));
        assert_eq!(cnt, cnt_ref);
        assert_eq!(bits(&div), bits(&div_ref));
        assert_eq!(bits(&curl), bits(&curl_ref));
        let mixed = (0..tree.leaf_count())
            .filter(|&l| tree.leaf_needs_particle_lists(l))
            .count();
        assert!(mixed > 0, "the per-particle lists were not exercised");
    }

    #[test]
    fn fused_density_and_gradients_match_brute_force() {
        let (p, m, v, h) = clustered_set(1500, 8);
        let n = p.len();
        let (rho, cnt, div, curl) = fused(2, &p, &m, &v, &h);
        let (mut rho_bf, mut cnt_bf) = (vec![0.0; n], vec![0; n]);
        crate::density::density_brute_force(&M4, &p, &m, &h, &mut rho_bf, &mut cnt_bf).unwrap();
        let (mut div_bf, mut curl_bf) = (vec![0.0; n], vec![0.0; n]);
        velocity_gradients_brute_force(&M4, &p, &m, &h, &rho_bf, &v, &mut div_bf, &mut curl_bf)
            .unwrap();
        assert_eq!(cnt, cnt_bf);
        let scale = div_bf
            .iter()
            .chain(&curl_bf)
            .fold(0.0f64, |s, x| s.max(x.abs()));
        for i in 0..n {
            assert!(
                (rho[i] - rho_bf[i]).abs() <= 1e-13 * rho_bf[i],
                "ρ of {i}: {} vs {}",
                rho[i],
                rho_bf[i]
            );
            assert!(
                (div[i] - div_bf[i]).abs() <= 1e-12 * scale,
                "∇·v of {i}: {} vs {}",
                div[i],
                div_bf[i]
            );
            assert!(
                (curl[i] - curl_bf[i]).abs() <= 1e-12 * scale,
                "|∇×v| of {i}: {} vs {}",
                curl[i],
                curl_bf[i]
            );
        }
    }

    #[test]
    fn fused_density_and_gradients_are_bit_identical_for_one_two_and_three_threads() {
        let (p, m, v, h) = clustered_set(60_000, 9);
        let one = fused(1, &p, &m, &v, &h);
        for threads in [2, 3] {
            let other = fused(threads, &p, &m, &v, &h);
            assert_eq!(bits(&one.0), bits(&other.0), "ρ, {threads} threads");
            assert_eq!(one.1, other.1, "N_i, {threads} threads");
            assert_eq!(bits(&one.2), bits(&other.2), "∇·v, {threads} threads");
            assert_eq!(bits(&one.3), bits(&other.3), "|∇×v|, {threads} threads");
        }
    }

    #[test]
    fn fused_pass_rejects_bad_inputs() {
        let p = vec![[0.0; 3], [0.5, 0.0, 0.0], [0.0, 0.7, 0.0]];
        let mut tree = Tree::build(&p).unwrap();
        let v = [[0.0; 3]; 3];
        let (mut rho, mut cnt, mut div, mut curl) = ([0.0; 3], [0; 3], [0.0; 3], [0.0; 2]);
        let err = density_and_velocity_gradients(
            &M4, &mut tree, &[1.0; 3], &[1.0; 3], &v, &mut rho, &mut cnt, &mut div, &mut curl,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::LengthMismatch {
                what: "curl",
                found: 2,
                expected: 3
            }
        ));
        let mut curl = [0.0; 3];
        let err = density_and_velocity_gradients(
            &M4,
            &mut tree,
            &[1.0; 3],
            &[1.0, f64::NAN, 1.0],
            &v,
            &mut rho,
            &mut cnt,
            &mut div,
            &mut curl,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 1,
                field: "h",
                ..
            }
        ));
    }

    #[test]
    fn dropping_the_far_candidates_keeps_every_row_bit_for_bit() {
        // Every force and fused row over the kept candidates of load_near equals, bit for bit, the
        // row over the leaf's full candidate list.
        let (p, m, v, h) = clustered_set(6000, 10);
        let n = p.len();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        let rho: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.5, 2.0)).collect();
        let pr: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.1, 1.0)).collect();
        let c: Vec<f64> = (0..n).map(|_| uniform(&mut rng, 0.3, 1.0)).collect();
        let f: Vec<f64> = (0..n).map(|_| rng.uniform_f64()).collect();
        let input = HydroInput {
            masses: &m,
            smoothing_length: &h,
            density: &rho,
            velocity: &v,
            pressure: &pr,
            sound_speed: &c,
            balsara: &f,
        };
        let mut tree = Tree::build(&p).unwrap();
        tree.set_smoothing_lengths(&h, 2.0).unwrap();
        let a = force_columns(&tree, &input, Viscosity::default(), 2.0);
        let g = base_columns::<GRADIENT_COLUMNS>(&tree, &m, &h, &v);
        let s2: Vec<f64> = tree.support_radii().iter().map(|s| s * s).collect();
        let (mut ranges, mut picks) = (Vec::new(), Picks::default());
        let (mut full, mut near) = (
            Columns::<FORCE_COLUMNS>::default(),
            Columns::<FORCE_COLUMNS>::default(),
        );
        let (mut g_full, mut g_near) = (
            Columns::<GRADIENT_COLUMNS>::default(),
            Columns::<GRADIENT_COLUMNS>::default(),
        );
        let (mut all, mut kept) = (0, 0);
        for leaf in 0..tree.leaf_count() {
            tree.leaf_neighbours(leaf, PairRule::Symmetric, &mut ranges);
            full.load(&a, &ranges);
            near.load_near(&a, &ranges, &tree, leaf, &mut picks);
            g_full.load(&g, &ranges);
            g_near.load_near(&g, &ranges, &tree, leaf, &mut picks);
            all += full.len();
            kept += near.len();
            let (start, end) = tree.leaf_range(leaf);
            for t in start as usize..end as usize {
                let (x, y) = (
                    force_row(&M4, &full, &a, t, 1.0, 2.0),
                    force_row(&M4, &near, &a, t, 1.0, 2.0),
                );
                assert_eq!(
                    x.acceleration.map(f64::to_bits),
                    y.acceleration.map(f64::to_bits),
                    "a of {t}"
                );
                assert_eq!(x.work.to_bits(), y.work.to_bits(), "du/dt of {t}");
                assert_eq!(
                    x.signal_speed.to_bits(),
                    y.signal_speed.to_bits(),
                    "v_sig of {t}"
                );
                let (x, y) = (
                    density_gradient_row(&M4, &g_full, &g, t, s2[t]),
                    density_gradient_row(&M4, &g_near, &g, t, s2[t]),
                );
                assert_eq!(
                    (x.density.to_bits(), x.count, x.divergence.to_bits()),
                    (y.density.to_bits(), y.count, y.divergence.to_bits()),
                    "ρ, N, ∇·v of {t}"
                );
                assert_eq!(
                    x.curl.map(f64::to_bits),
                    y.curl.map(f64::to_bits),
                    "∇×v of {t}"
                );
            }
        }
        assert!(kept < all, "{kept} of {all} candidates kept: none dropped");
    }
}
