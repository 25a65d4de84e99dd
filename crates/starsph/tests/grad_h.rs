//! The grad-h equations of motion are the derivatives of one energy: with each particle's
//! entropy A_i held, u_i = A_i ρ_i^{γ−1}/(γ − 1), and self-gravity softened by the kernel with
//! the same h, the forces (G1) with the ζ terms (Price & Monaghan 2007, eqs. 24–26) must equal
//! −∂E/∂x_k of E = Σ m_i u_i + ½ Σ m_i φ_i, where h_i and ρ_i are re-solved for every position
//! (Springel & Hernquist 2002, §2). Checked against central finite differences of E, with and
//! without gravity; the ζ terms left out, the check fails by orders of magnitude (so the test
//! can tell).

use starsph::gradh::{eta_for_neighbours, solve, GradHOutput, GradHWorkspace};
use starsph::gravity::{DirectSum, GravitySolver};
use starsph::hydro::{
    hydro_forces, EnergyEquation, GradHTerms, HydroInput, HydroOutput, Viscosity,
};
use starsph::kernel::M4;
use starsph::math::Vec3;
use starsph::setup::Xoshiro256PlusPlus;
use starsph::tree::Tree;

const GAMMA: f64 = 5.0 / 3.0;
const G: f64 = 1.0;

struct Cloud {
    x: Vec<Vec3>,
    m: Vec<f64>,
    entropy: Vec<f64>,
    eta: f64,
}

/// h, ρ, Ω and G ζ/2 of the cloud, solved from `h0`.
fn solved(c: &Cloud, h0: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = c.x.len();
    let tree = Tree::build(&c.x).unwrap();
    let (mut h, mut rho, mut omega, mut zeta, mut count) = (
        h0.to_vec(),
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0u32; n],
    );
    solve(
        &mut GradHWorkspace::default(),
        &M4,
        &tree,
        &c.m,
        c.eta,
        n,
        Some(G),
        GradHOutput {
            h: &mut h,
            density: &mut rho,
            omega: &mut omega,
            gravity: &mut zeta,
            count: &mut count,
        },
    )
    .unwrap();
    (h, rho, omega, zeta)
}

/// E = Σ m u(ρ) (+ ½ Σ m φ with gravity) at the cloud's positions.
fn energy(c: &Cloud, h0: &[f64], gravity: bool) -> f64 {
    let (h, rho, _, _) = solved(c, h0);
    let thermal: f64 = (0..c.x.len())
        .map(|i| c.m[i] * c.entropy[i] * rho[i].powf(GAMMA - 1.0) / (GAMMA - 1.0))
        .sum();
    if !gravity {
        return thermal;
    }
    let n = c.x.len();
    let (mut a, mut phi) = (vec![[0.0; 3]; n], vec![0.0; n]);
    DirectSum::new(M4, G)
        .accelerations(&c.x, &c.m, &h, &mut a, &mut phi)
        .unwrap();
    thermal + 0.5 * (0..n).map(|i| c.m[i] * phi[i]).sum::<f64>()
}

/// m_k a_k from (G1) (+ gravity with its ζ terms when `gravity`; `zeta` false leaves them out).
fn forces(c: &Cloud, h0: &[f64], gravity: bool, zeta_terms: bool) -> Vec<Vec3> {
    let n = c.x.len();
    let (h, rho, omega, zeta) = solved(c, h0);
    let pressure: Vec<f64> = (0..n).map(|i| c.entropy[i] * rho[i].powf(GAMMA)).collect();
    let sound: Vec<f64> = (0..n)
        .map(|i| (GAMMA * pressure[i] / rho[i]).sqrt())
        .collect();
    let (v, ones) = (vec![[0.0; 3]; n], vec![1.0; n]);
    let zero = vec![0.0; n];
    let input = HydroInput::new(&c.m, &h, &rho, &v, &pressure, &sound, &ones)
        .with_grad_h(Some(GradHTerms {
            omega: &omega,
            gravity: if gravity && zeta_terms { &zeta } else { &zero },
        }))
        .with_energy_equation(EnergyEquation::OwnPressure);
    let (mut a, mut du, mut vs) = (vec![[0.0; 3]; n], vec![0.0; n], vec![0.0; n]);
    let mut tree = Tree::build(&c.x).unwrap();
    hydro_forces(
        &M4,
        &mut tree,
        &input,
        Viscosity::Off,
        &mut HydroOutput {
            acceleration: &mut a,
            internal_energy_rate: &mut du,
            max_signal_speed: &mut vs,
        },
    )
    .unwrap();
    if gravity {
        let (mut ag, mut phi) = (vec![[0.0; 3]; n], vec![0.0; n]);
        DirectSum::new(M4, G)
            .accelerations(&c.x, &c.m, &h, &mut ag, &mut phi)
            .unwrap();
        for i in 0..n {
            for k in 0..3 {
                a[i][k] += ag[i][k];
            }
        }
    }
    (0..n).map(|i| a[i].map(|ak| c.m[i] * ak)).collect()
}

fn cloud(n: usize, seed: u64) -> Cloud {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut u = || rng.uniform_f64();
    // A lumpy cloud: a Gaussian-ish core in a uniform box, so h varies by a factor of a few.
    let x: Vec<Vec3> = (0..n)
        .map(|i| {
            let s = if i % 2 == 0 { 0.3 } else { 1.0 };
            [s * (u() - 0.5), s * (u() - 0.5), s * (u() - 0.5)]
        })
        .collect();
    let m = (0..n).map(|_| (0.5 + u()) / n as f64).collect();
    let entropy = (0..n).map(|_| 0.5 + u()).collect();
    Cloud {
        x,
        m,
        entropy,
        eta: eta_for_neighbours(30, 2.0),
    }
}

/// The largest |m a + ∂E/∂x| over the particles tested, relative to the largest |m a|.
fn worst_mismatch(c: &mut Cloud, gravity: bool, zeta_terms: bool) -> f64 {
    let n = c.x.len();
    let (h, ..) = solved(c, &vec![0.1; n]);
    let f = forces(c, &h, gravity, zeta_terms);
    let scale = f.iter().map(starsph::math::norm).fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for k in (0..n).step_by(7) {
        for d in 0..3 {
            let step = 1e-5 * h[k];
            let x0 = c.x[k][d];
            c.x[k][d] = x0 + step;
            let plus = energy(c, &h, gravity);
            c.x[k][d] = x0 - step;
            let minus = energy(c, &h, gravity);
            c.x[k][d] = x0;
            let derivative = (plus - minus) / (2.0 * step);
            worst = worst.max((f[k][d] + derivative).abs() / scale);
        }
    }
    worst
}

#[test]
fn hydro_forces_are_the_gradient_of_the_thermal_energy() {
    let mut c = cloud(160, 1);
    let worst = worst_mismatch(&mut c, false, true);
    assert!(
        worst < 1e-6,
        "largest mismatch {worst:e} of the largest force"
    );
}

#[test]
fn with_gravity_the_zeta_terms_make_forces_the_gradient_of_the_total_energy() {
    let mut c = cloud(160, 2);
    // Gravity strong against pressure, so that the ζ terms matter.
    for a in &mut c.entropy {
        *a *= 0.02;
    }
    let with = worst_mismatch(&mut c, true, true);
    assert!(
        with < 1e-6,
        "largest mismatch {with:e} of the largest force"
    );
    let without = worst_mismatch(&mut c, true, false);
    assert!(
        without > 100.0 * with,
        "without the ζ terms the mismatch is {without:e}, with them {with:e}"
    );
}
