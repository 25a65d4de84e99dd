//! The serial O(N²) references of the production passes: every pair, j in original order, with
//! the same pair functions ([`force_pair`], [`velocity_gradient_pair`]); test oracles for small N.

use super::pair::{force_pair, force_pair_grad_h, velocity_gradient_pair, ForceSide};
use super::{check_gradients, check_hydro, EnergyEquation, HydroInput, HydroOutput, Viscosity};
use crate::error::Result;
use crate::kernel::Kernel;
use crate::math::{distance2, Vec3};
use crate::math::{norm, sub};

/// The side of original particle `i` in [`force_pair`].
fn side(input: &HydroInput, balsara: bool, i: usize) -> ForceSide {
    let f = if balsara { input.balsara[i] } else { 1.0 };
    let mut side = ForceSide::new(
        input.smoothing_length[i],
        input.density[i],
        input.pressure[i],
        input.sound_speed[i],
        f,
    );
    if let Some(g) = &input.grad_h {
        // (G1)–(G2): A_i = (P_i/ρ_i² + G ζ_i/2)/Ω_i, the work term P_i/(Ω_i ρ_i²).
        let rho = input.density[i];
        let p_term = input.pressure[i] / (rho * rho);
        let zeta = g.gravity.get(i).copied().unwrap_or(0.0);
        side.pressure_term = (p_term + zeta) / g.omega[i];
        side.work_term = p_term / g.omega[i];
    }
    side
}

/// The O(N²) serial reference of [`hydro_forces`](super::hydro_forces): every pair (i, j) with r_ij < 2 max(h_i, h_j),
/// summed over j in original order, with the same [`force_pair`]. `positions` in original order.
///
/// # Errors
/// As [`hydro_forces`](super::hydro_forces).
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
            let side_j = side(input, balsara, j);
            let pair = if input.grad_h.is_some() {
                force_pair_grad_h(kernel, dx, dv, r2, &side_i, &side_j, alpha, beta)
            } else {
                force_pair(kernel, dx, dv, r2, &side_i, &side_j, alpha, beta)
            };
            let s = input.masses[j] * pair.factor;
            for k in 0..3 {
                acc[k] -= s * dx[k];
            }
            du += input.masses[j]
                * match input.energy_equation {
                    EnergyEquation::Symmetric => 0.5 * pair.work,
                    EnergyEquation::OwnPressure => pair.own_work,
                };
            v_sig = v_sig.max(pair.signal_speed);
        }
        out.acceleration[i] = acc;
        out.internal_energy_rate[i] = du;
        out.max_signal_speed[i] = v_sig;
    }
    Ok(())
}

/// The O(N²) serial reference of [`velocity_gradients`](super::velocity_gradients): (H6) over every pair, j in original order.
///
/// # Errors
/// As [`velocity_gradients`](super::velocity_gradients).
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
        curl[i] = norm(&rot) / density[i];
    }
    Ok(())
}
