//! The production passes: (H6) ([`velocity_gradients`]), the density with (H6) in one walk
//! ([`density_and_velocity_gradients`]) and (H2), (H3), (H7) ([`hydro_forces`]), each a row of
//! the symmetric pair loop of [`pairs`](crate::pairs) (per-leaf candidates in contiguous columns,
//! far ones dropped with lanes kept, 8-lane sums combined in lane order), so bit-identical for any
//! number of threads. The `_in` forms keep their tree-order columns and outputs in a reusable
//! [`Workspace`].

use super::pair::{force_pair, force_pair_grad_h, velocity_gradient_pair, ForceSide};
use super::{
    check_gradients, check_hydro, check_values, EnergyEquation, HydroInput, HydroOutput, Viscosity,
};
use crate::density::density_term;
use crate::error::{check_lengths, Result};
use crate::kernel::Kernel;
use crate::math::Vec3;
use crate::math::{norm, norm2};
use crate::pairs::{
    for_each_row, gather_tree_order, sum_row, zeroed, Candidate, Columns, Workspace, MAX_COLUMNS,
    X, Y, Z,
};
use crate::tree::Tree;

// Column indices after x, y, z (see `pairs`).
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
const WT: usize = 14;

/// Columns of the velocity-gradient loop: x, y, z, vx, vy, vz, m, 1/h.
const GRADIENT_COLUMNS: usize = 8;
/// Columns of the force loop: those of the gradients and h, P/ρ² (or A of (G1)), c, ρ, f,
/// (support · h)².
const FORCE_COLUMNS: usize = 14;
/// Columns of the grad-h force loop: those of the force loop and the work term P/(Ω ρ²).
const GRAD_H_FORCE_COLUMNS: usize = 15;
const _: () = assert!(GRAD_H_FORCE_COLUMNS <= MAX_COLUMNS);

/// Sets the columns x, y, z, vx, vy, vz, m, 1/h in tree order (of `width` columns in all).
fn base_columns(
    a: &mut Columns,
    tree: &Tree,
    width: usize,
    masses: &[f64],
    smoothing_length: &[f64],
    velocity: &[Vec3],
) {
    a.reset(tree, width);
    for k in 0..3 {
        a.set(VX + k, tree, |i| velocity[i][k]);
    }
    a.set(M, tree, |i| masses[i]);
    a.set(H_INV, tree, |i| 1.0 / smoothing_length[i]);
}

/// Position and velocity of particle t (tree order) of the columns `a`.
#[inline(always)]
fn own_position_velocity(a: &Columns, t: usize) -> (Vec3, Vec3) {
    (
        [a.column(X)[t], a.column(Y)[t], a.column(Z)[t]],
        [a.column(VX)[t], a.column(VY)[t], a.column(VZ)[t]],
    )
}

/// x_i − x_j, v_i − v_j and r_ij² for candidate `j` (its columns).
#[inline(always)]
fn separation(xi: &Vec3, vi: &Vec3, j: Candidate) -> (Vec3, Vec3, f64) {
    let dx = [xi[0] - j(X), xi[1] - j(Y), xi[2] - j(Z)];
    let dv = [vi[0] - j(VX), vi[1] - j(VY), vi[2] - j(VZ)];
    let r2 = norm2(&dx);
    (dx, dv, r2)
}

/// (H6) for particle t (tree order) over the candidates `c`: (Σ_j m_j v_ij·∇W̄, Σ_j m_j v_ij×∇W̄).
#[inline(always)]
fn gradient_row<K: Kernel>(kernel: &K, c: &Columns, a: &Columns, t: usize) -> (f64, Vec3) {
    let (xi, vi) = own_position_velocity(a, t);
    let h_inv_i = a.column(H_INV)[t];
    let ([d, r0, r1, r2], [], []) = sum_row::<GRADIENT_COLUMNS, 4, 0, 0>(c, |j| {
        let (dx, dv, r2) = separation(&xi, &vi, j);
        let (d, r) = velocity_gradient_pair(kernel, dx, dv, r2, h_inv_i, j(H_INV));
        let m = j(M);
        ([m * d, m * r[0], m * r[1], m * r[2]], [], [])
    });
    (d, [r0, r1, r2])
}

/// The velocity divergence and curl magnitude of (H6), in original order, for the particles the
/// `tree` was built on: (∇·v)_i = −(1/ρ_i) Σ_j m_j v_ij·∇_i W̄_ij and |∇×v|_i =
/// |(1/ρ_i) Σ_j m_j v_ij × ∇_i W̄_ij| over the pairs with r_ij < 2 max(h_i, h_j). Parallel on the
/// current rayon pool and bit-identical for any number of threads. Sets the tree's smoothing
/// lengths to `smoothing_length`.
///
/// # Errors
/// [`Error::LengthMismatch`](crate::Error::LengthMismatch) for a slice not of the tree's length;
/// [`Error::InvalidParticle`](crate::Error::InvalidParticle) naming `h` or `rho` for a smoothing
/// length or density that is not finite and > 0.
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
    velocity_gradients_in(
        &mut Workspace::new(),
        kernel,
        tree,
        masses,
        smoothing_length,
        density,
        velocity,
        divergence,
        curl,
    )
}

/// [`velocity_gradients`] with its tree-order columns and outputs in `ws`: no N-sized allocation
/// when `ws` is reused (the same bits).
///
/// # Errors
/// As [`velocity_gradients`].
#[allow(clippy::too_many_arguments)]
pub fn velocity_gradients_in<K: Kernel>(
    ws: &mut Workspace,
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
    let Workspace {
        columns: a,
        own: rho_t,
        sums,
        ..
    } = ws;
    base_columns(
        a,
        tree,
        GRADIENT_COLUMNS,
        masses,
        smoothing_length,
        velocity,
    );
    gather_tree_order(rho_t, tree, |i| density[i]);
    let (a, rho_t) = (&*a, &rho_t[..]);
    let [div_t, curl_t, ..] = sums;
    let (div_t, curl_t) = (zeroed(div_t, n), zeroed(curl_t, n));
    for_each_row(
        tree,
        a,
        (&mut div_t[..], &mut curl_t[..]),
        &|c, t, o, (div, rot): &mut (&mut [f64], &mut [f64])| {
            let (d, r) = gradient_row(kernel, c, a, t);
            div[o] = -d / rho_t[t];
            rot[o] = norm(&r) / rho_t[t];
        },
    );
    tree.scatter_to_original(div_t, divergence);
    tree.scatter_to_original(curl_t, curl);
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
/// [`density`](crate::density::density) (`density_term`) and [`gradient_row`], split over the
/// same lanes in the same order, so each sum has the bits of the separate pass.
#[inline(always)]
fn density_gradient_row<K: Kernel>(
    kernel: &K,
    c: &Columns,
    a: &Columns,
    t: usize,
    support2_i: f64,
) -> DensityGradientSums {
    let (xi, vi) = own_position_velocity(a, t);
    let h_inv_i = a.column(H_INV)[t];
    let ([density, count], [divergence, r0, r1, r2], []) =
        sum_row::<GRADIENT_COLUMNS, 2, 4, 0>(c, |j| {
            let (dx, dv, r2) = separation(&xi, &vi, j);
            let (h_inv_j, m) = (j(H_INV), j(M));
            let [w, inside] = density_term(kernel, r2, h_inv_i, h_inv_j, m, support2_i);
            let (d, rt) = velocity_gradient_pair(kernel, dx, dv, r2, h_inv_i, h_inv_j);
            ([w, inside], [m * d, m * rt[0], m * rt[1], m * rt[2]], [])
        });
    DensityGradientSums {
        density,
        count: count as u32,
        divergence,
        curl: [r0, r1, r2],
    }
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
/// [`Error::LengthMismatch`](crate::Error::LengthMismatch) for a slice not of the tree's length;
/// [`Error::InvalidParticle`](crate::Error::InvalidParticle) naming `h` for a smoothing length
/// that is not finite and > 0.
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
    density_and_velocity_gradients_in(
        &mut Workspace::new(),
        kernel,
        tree,
        masses,
        smoothing_length,
        velocity,
        density,
        neighbour_count,
        divergence,
        curl,
    )
}

/// [`density_and_velocity_gradients`] with its tree-order columns and outputs in `ws`: no N-sized
/// allocation when `ws` is reused (the same bits).
///
/// # Errors
/// As [`density_and_velocity_gradients`].
#[allow(clippy::too_many_arguments)]
pub fn density_and_velocity_gradients_in<K: Kernel>(
    ws: &mut Workspace,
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
    let Workspace {
        columns: a,
        sums,
        counts,
        ..
    } = ws;
    base_columns(
        a,
        tree,
        GRADIENT_COLUMNS,
        masses,
        smoothing_length,
        velocity,
    );
    let a = &*a;
    let s = tree.support_radii();
    let [rho_t, div_t, curl_t, _] = sums;
    let (rho_t, count_t) = (zeroed(rho_t, n), zeroed(counts, n));
    let (div_t, curl_t) = (zeroed(div_t, n), zeroed(curl_t, n));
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
        a,
        out,
        &|c, t, o, ((rho, cnt), (div, rot)): &mut Out| {
            let sums = density_gradient_row(kernel, c, a, t, s[t] * s[t]);
            let rho_i = 0.5 * sums.density;
            let r = sums.curl;
            rho[o] = rho_i;
            cnt[o] = sums.count;
            div[o] = -sums.divergence / rho_i;
            rot[o] = norm(&r) / rho_i;
        },
    );
    tree.scatter_to_original(rho_t, density);
    tree.scatter_to_original(count_t, neighbour_count);
    tree.scatter_to_original(div_t, divergence);
    tree.scatter_to_original(curl_t, curl);
    Ok(())
}

/// Sums of one particle's force row.
struct ForceSums {
    acceleration: Vec3,
    work: f64,
    signal_speed: f64,
}

/// (H2), (H3), (H7) for particle t (tree order) over the candidates `c`: −Σ m_j F_ij x_ij,
/// the energy sum and max v_sig,ij over the pairs with r_ij² < max(s_i², s_j²); `W` columns.
/// With `GRAD_H` the pair is [`force_pair_grad_h`] ((G1)–(G2)); with `OWN` the energy sum is
/// Σ m_j (own work) of (H3') / (G2), else Σ m_j F_ij v_ij·x_ij of (H3) (halved by the caller).
#[inline(always)]
fn force_row<K: Kernel, const W: usize, const GRAD_H: bool, const OWN: bool>(
    kernel: &K,
    c: &Columns,
    a: &Columns,
    t: usize,
    alpha: f64,
    beta: f64,
) -> ForceSums {
    let (xi, vi) = own_position_velocity(a, t);
    let pt_i = a.column(PT)[t];
    let side_i = ForceSide {
        h: a.column(H)[t],
        h_inv: a.column(H_INV)[t],
        pressure_term: pt_i,
        work_term: if GRAD_H { a.column(WT)[t] } else { pt_i },
        sound_speed: a.column(CS)[t],
        density: a.column(RHO)[t],
        balsara: a.column(F)[t],
    };
    let s2_i = a.column(S2)[t];
    let ([a0, a1, a2, work], [], [signal_speed]) = sum_row::<W, 4, 0, 1>(c, |j| {
        let (dx, dv, r2) = separation(&xi, &vi, j);
        let pt_j = j(PT);
        let side_j = ForceSide {
            h: j(H),
            h_inv: j(H_INV),
            pressure_term: pt_j,
            work_term: if GRAD_H { j(WT) } else { pt_j },
            sound_speed: j(CS),
            density: j(RHO),
            balsara: j(F),
        };
        let pair = if GRAD_H {
            force_pair_grad_h(kernel, dx, dv, r2, &side_i, &side_j, alpha, beta)
        } else {
            force_pair(kernel, dx, dv, r2, &side_i, &side_j, alpha, beta)
        };
        let m = j(M);
        let s = m * pair.factor;
        let inside = r2 < s2_i || r2 < j(S2);
        let signal = if inside { pair.signal_speed } else { 0.0 };
        let w = if OWN { pair.own_work } else { pair.work };
        (
            [-(s * dx[0]), -(s * dx[1]), -(s * dx[2]), m * w],
            [],
            [signal],
        )
    });
    ForceSums {
        acceleration: [a0, a1, a2],
        work,
        signal_speed,
    }
}

/// Sets the columns of the force loop in tree order (with the work column of the grad-h loop
/// when `input.grad_h` is given).
fn force_columns(
    a: &mut Columns,
    tree: &Tree,
    input: &HydroInput,
    viscosity: Viscosity,
    support: f64,
) {
    let width = if input.grad_h.is_some() {
        GRAD_H_FORCE_COLUMNS
    } else {
        FORCE_COLUMNS
    };
    base_columns(
        a,
        tree,
        width,
        input.masses,
        input.smoothing_length,
        input.velocity,
    );
    let (h, rho, p) = (input.smoothing_length, input.density, input.pressure);
    a.set(H, tree, |i| h[i]);
    match &input.grad_h {
        None => a.set(PT, tree, |i| p[i] / (rho[i] * rho[i])),
        Some(g) => {
            // (G1)–(G2): A_i = (P_i/ρ_i² + G ζ_i/2)/Ω_i and the work term P_i/(Ω_i ρ_i²).
            let zeta = |i: usize| g.gravity.get(i).copied().unwrap_or(0.0);
            a.set(PT, tree, |i| {
                (p[i] / (rho[i] * rho[i]) + zeta(i)) / g.omega[i]
            });
            a.set(WT, tree, |i| p[i] / (rho[i] * rho[i]) / g.omega[i]);
        }
    }
    a.set(CS, tree, |i| input.sound_speed[i]);
    if viscosity.uses_balsara() {
        a.set(F, tree, |i| input.balsara[i]);
    } else {
        a.set(F, tree, |_| 1.0);
    }
    a.set(S2, tree, |i| (support * h[i]) * (support * h[i]));
    a.set(RHO, tree, |i| rho[i]);
}

/// The hydrodynamic accelerations (H2), internal-energy rates (H3) and maximum signal speeds (H7),
/// in original order, for the particles the `tree` was built on, with viscosity `viscosity`.
///
/// Each particle's sums run over the pairs with r_ij < 2 max(h_i, h_j), gathered from the tree in
/// tree order; leaves run in parallel on the current rayon pool and the result is bit-identical
/// for any number of threads. Sets the tree's smoothing lengths to `input.smoothing_length`.
///
/// # Errors
/// [`Error::LengthMismatch`](crate::Error::LengthMismatch) for a slice not of the tree's length;
/// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming `alpha` or `beta` if one is
/// negative or not finite; [`Error::InvalidParticle`](crate::Error::InvalidParticle) naming `h` or
/// `rho` (not finite and > 0), `P` (not finite), `c` (not finite and ≥ 0) or, with
/// [`Viscosity::MonaghanBalsara`], `balsara` (not finite and ≥ 0).
pub fn hydro_forces<K: Kernel>(
    kernel: &K,
    tree: &mut Tree,
    input: &HydroInput,
    viscosity: Viscosity,
    out: &mut HydroOutput,
) -> Result<()> {
    hydro_forces_in(&mut Workspace::new(), kernel, tree, input, viscosity, out)
}

/// [`hydro_forces`] with its tree-order columns and outputs in `ws`: no N-sized allocation when
/// `ws` is reused (the same bits).
///
/// # Errors
/// As [`hydro_forces`].
pub fn hydro_forces_in<K: Kernel>(
    ws: &mut Workspace,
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
    let Workspace {
        columns: a,
        sums,
        vectors,
        ..
    } = ws;
    force_columns(a, tree, input, viscosity, support);
    let a = &*a;
    let [du_t, v_sig_t, ..] = sums;
    let acc_t = zeroed(vectors, n);
    let (du_t, v_sig_t) = (zeroed(du_t, n), zeroed(v_sig_t, n));
    type Out<'s> = ((&'s mut [Vec3], &'s mut [f64]), &'s mut [f64]);
    let out_t = ((&mut acc_t[..], &mut du_t[..]), &mut v_sig_t[..]);
    // One monomorphised row per formulation and energy equation (the choice is per pass).
    macro_rules! rows {
        ($w:expr, $grad_h:expr, $own:expr) => {
            for_each_row(tree, a, out_t, &|c, t, o, ((acc, du), v_sig): &mut Out| {
                let sums = force_row::<K, { $w }, $grad_h, $own>(kernel, c, a, t, alpha, beta);
                acc[o] = sums.acceleration;
                du[o] = if $own { sums.work } else { 0.5 * sums.work };
                v_sig[o] = sums.signal_speed;
            })
        };
    }
    match (input.grad_h.is_some(), input.energy_equation) {
        (false, EnergyEquation::Symmetric) => rows!(FORCE_COLUMNS, false, false),
        (false, EnergyEquation::OwnPressure) => rows!(FORCE_COLUMNS, false, true),
        (true, EnergyEquation::Symmetric) => rows!(GRAD_H_FORCE_COLUMNS, true, false),
        (true, EnergyEquation::OwnPressure) => rows!(GRAD_H_FORCE_COLUMNS, true, true),
    }
    tree.scatter_to_original(acc_t, out.acceleration);
    tree.scatter_to_original(du_t, out.internal_energy_rate);
    tree.scatter_to_original(v_sig_t, out.max_signal_speed);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;
    use crate::hydro::reference::{hydro_forces_brute_force, velocity_gradients_brute_force};
    use crate::hydro::test_support::{random_vec, uniform};
    use crate::kernel::M4;
    use crate::pairs::Picks;
    use crate::setup::Xoshiro256PlusPlus;
    use crate::tree::PairRule;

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
            grad_h: None,
            energy_equation: EnergyEquation::Symmetric,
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
            grad_h: None,
            energy_equation: EnergyEquation::Symmetric,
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
            grad_h: None,
            energy_equation: EnergyEquation::Symmetric,
        };
        let mut tree = Tree::build(&p).unwrap();
        tree.set_smoothing_lengths(&h, 2.0).unwrap();
        let (mut a, mut g) = (Columns::default(), Columns::default());
        force_columns(&mut a, &tree, &input, Viscosity::default(), 2.0);
        base_columns(&mut g, &tree, GRADIENT_COLUMNS, &m, &h, &v);
        let s2: Vec<f64> = tree.support_radii().iter().map(|s| s * s).collect();
        let (mut ranges, mut picks) = (Vec::new(), Picks::default());
        let (mut full, mut near) = (Columns::default(), Columns::default());
        let (mut g_full, mut g_near) = (Columns::default(), Columns::default());
        let (mut all, mut kept) = (0, 0);
        for leaf in 0..tree.leaf_count() {
            tree.leaf_neighbours(leaf, PairRule::Symmetric, &mut ranges);
            full.load_all(&a, &ranges, &tree, leaf, &mut picks);
            near.load_near_leaf(&a, &ranges, &tree, leaf, &mut picks);
            g_full.load_all(&g, &ranges, &tree, leaf, &mut picks);
            g_near.load_near_leaf(&g, &ranges, &tree, leaf, &mut picks);
            all += full.len();
            kept += near.len();
            let (start, end) = tree.leaf_range(leaf);
            for t in start as usize..end as usize {
                let (x, y) = (
                    force_row::<_, FORCE_COLUMNS, false, false>(&M4, &full, &a, t, 1.0, 2.0),
                    force_row::<_, FORCE_COLUMNS, false, false>(&M4, &near, &a, t, 1.0, 2.0),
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

    /// Addresses of every buffer of `ws`.
    fn buffers(ws: &Workspace) -> Vec<usize> {
        let mut b: Vec<usize> = (0..MAX_COLUMNS)
            .map(|q| ws.columns.column(q).as_ptr() as usize)
            .collect();
        b.extend(ws.sums.iter().map(|v| v.as_ptr() as usize));
        b.push(ws.own.as_ptr() as usize);
        b.push(ws.counts.as_ptr() as usize);
        b.push(ws.vectors.as_ptr() as usize);
        b
    }

    #[test]
    fn one_workspace_for_every_pass_gives_the_fresh_bits_without_reallocating() {
        let (p, m, v, h) = clustered_set(4000, 12);
        let n = p.len();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(13);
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
            grad_h: None,
            energy_equation: EnergyEquation::Symmetric,
        };
        let mut tree = Tree::build(&p).unwrap();
        // Every output of the four passes (density, fused, gradients, forces), as bits.
        let mut go = |ws: Option<&mut Workspace>| {
            let mut fresh = Workspace::new();
            let ws = ws.unwrap_or(&mut fresh);
            let (mut rho1, mut cnt1) = (vec![0.0; n], vec![0; n]);
            crate::density::density_in(ws, &M4, &mut tree, &m, &h, &mut rho1, &mut cnt1).unwrap();
            let (mut rho2, mut cnt2, mut div2, mut curl2) =
                (vec![0.0; n], vec![0; n], vec![0.0; n], vec![0.0; n]);
            density_and_velocity_gradients_in(
                ws, &M4, &mut tree, &m, &h, &v, &mut rho2, &mut cnt2, &mut div2, &mut curl2,
            )
            .unwrap();
            let (mut div3, mut curl3) = (vec![0.0; n], vec![0.0; n]);
            velocity_gradients_in(ws, &M4, &mut tree, &m, &h, &rho, &v, &mut div3, &mut curl3)
                .unwrap();
            let (mut a, mut du, mut vs) = (vec![[0.0; 3]; n], vec![0.0; n], vec![0.0; n]);
            let mut out = HydroOutput {
                acceleration: &mut a,
                internal_energy_rate: &mut du,
                max_signal_speed: &mut vs,
            };
            hydro_forces_in(ws, &M4, &mut tree, &input, Viscosity::default(), &mut out).unwrap();
            let a: Vec<f64> = a.concat();
            let counts: Vec<u64> = cnt1.iter().chain(&cnt2).map(|&c| c as u64).collect();
            [rho1, rho2, div2, curl2, div3, curl3, a, du, vs]
                .iter()
                .map(|x| bits(x))
                .chain([counts])
                .collect::<Vec<_>>()
        };
        let fresh = go(None);
        let mut ws = Workspace::new();
        assert_eq!(go(Some(&mut ws)), fresh);
        let before = buffers(&ws);
        assert_eq!(go(Some(&mut ws)), fresh);
        assert_eq!(
            buffers(&ws),
            before,
            "a buffer of the workspace was reallocated"
        );
        // The forms without a workspace give the same bits.
        let (mut a, mut du, mut vs) = (vec![[0.0; 3]; n], vec![0.0; n], vec![0.0; n]);
        let mut out = HydroOutput {
            acceleration: &mut a,
            internal_energy_rate: &mut du,
            max_signal_speed: &mut vs,
        };
        hydro_forces(&M4, &mut tree, &input, Viscosity::default(), &mut out).unwrap();
        assert_eq!(bits(&a.concat()), fresh[6]);
        assert_eq!(bits(&vs), fresh[8]);
    }
}
