//! Hydrodynamic forces: the production loop against the O(N²) reference, the conservation laws the
//! symmetric pair form guarantees (momentum, energy, angular momentum, to round-off), thread-count
//! independence, and the lattice checks of the velocity derivatives and the Balsara switch.
//!
//! Figures quoted in the assertions' comments were measured on this suite (run with
//! `--nocapture` to print them).

use starsph::density::density;
use starsph::eos::{pressure_and_sound_speed, IdealGas};
use starsph::hydro::{
    balsara_factors, force_pair, hydro_forces, hydro_forces_brute_force, velocity_gradients,
    velocity_gradients_brute_force, ForceSide, HydroInput, HydroOutput, Viscosity,
};
use starsph::kernel::{Kernel, M4};
use starsph::math::{cross, dot, norm, norm2};
use starsph::math::{Aabb, Vec3};
use starsph::setup::{clumps, lattice_cells, plummer, LatticeKind, Xoshiro256PlusPlus};
use starsph::smoothing::exact_smoothing_lengths;
use starsph::tree::Tree;

/// A particle set with every hydro input filled.
struct Set {
    position: Vec<Vec3>,
    mass: Vec<f64>,
    h: Vec<f64>,
    rho: Vec<f64>,
    velocity: Vec<Vec3>,
    pressure: Vec<f64>,
    sound_speed: Vec<f64>,
    balsara: Vec<f64>,
}

impl Set {
    fn input(&self) -> HydroInput<'_> {
        HydroInput {
            masses: &self.mass,
            smoothing_length: &self.h,
            density: &self.rho,
            velocity: &self.velocity,
            pressure: &self.pressure,
            sound_speed: &self.sound_speed,
            balsara: &self.balsara,
            grad_h: None,
            energy_equation: starsph::hydro::EnergyEquation::Symmetric,
        }
    }

    fn len(&self) -> usize {
        self.position.len()
    }
}

/// Outputs of one force evaluation.
struct Forces {
    acceleration: Vec<Vec3>,
    du: Vec<f64>,
    v_sig: Vec<f64>,
}

fn forces(set: &Set, viscosity: Viscosity, brute: bool) -> Forces {
    let n = set.len();
    let mut f = Forces {
        acceleration: vec![[0.0; 3]; n],
        du: vec![0.0; n],
        v_sig: vec![0.0; n],
    };
    let mut out = HydroOutput {
        acceleration: &mut f.acceleration,
        internal_energy_rate: &mut f.du,
        max_signal_speed: &mut f.v_sig,
    };
    if brute {
        hydro_forces_brute_force(&M4, &set.position, &set.input(), viscosity, &mut out).unwrap();
    } else {
        let mut tree = Tree::build(&set.position).unwrap();
        hydro_forces(&M4, &mut tree, &set.input(), viscosity, &mut out).unwrap();
    }
    f
}

/// Fills h (exact for `nn` neighbours, then scattered by `h_spread`), ρ (SPH sum), u, P, c (ideal
/// gas γ = 5/3) and the Balsara factors from the positions, masses and velocities.
fn complete(
    position: Vec<Vec3>,
    mass: Vec<f64>,
    velocity: Vec<Vec3>,
    nn: usize,
    h_spread: f64,
    seed: u64,
) -> Set {
    let n = position.len();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut tree = Tree::build(&position).unwrap();
    let mut h = exact_smoothing_lengths(&tree, nn, M4.support()).unwrap();
    for v in h.iter_mut() {
        *v *= 1.0 - h_spread + 2.0 * h_spread * rng.uniform_f64();
    }
    let (mut rho, mut count) = (vec![0.0; n], vec![0; n]);
    density(&M4, &mut tree, &mass, &h, &mut rho, &mut count).unwrap();
    let u: Vec<f64> = (0..n).map(|_| 0.2 + rng.uniform_f64()).collect();
    let (mut pressure, mut sound_speed) = (vec![0.0; n], vec![0.0; n]);
    pressure_and_sound_speed(
        &IdealGas::monatomic(),
        &rho,
        &u,
        &mut pressure,
        &mut sound_speed,
    )
    .unwrap();
    let (mut div, mut curl, mut balsara) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    velocity_gradients(
        &M4, &mut tree, &mass, &h, &rho, &velocity, &mut div, &mut curl,
    )
    .unwrap();
    balsara_factors(&div, &curl, &sound_speed, &h, &mut balsara).unwrap();
    Set {
        position,
        mass,
        h,
        rho,
        velocity,
        pressure,
        sound_speed,
        balsara,
    }
}

/// Clumps, a sheet and coincident pairs (setup::clumps) in the unit box shifted away from the
/// origin, masses 0.5–1.5, h scattered by ±40 % around the exact N_N = 40 value, and a random
/// velocity field with a converging part, so that pairs approach and recede.
fn clustered_set(n: usize, seed: u64) -> Set {
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [1.0; 3],
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed);
    let position: Vec<Vec3> = clumps(n, bounds, seed)
        .unwrap()
        .position
        .iter()
        .map(|p| [p[0] + 0.7, p[1] - 0.4, p[2] + 0.2])
        .collect();
    let mass: Vec<f64> = (0..n).map(|_| 0.5 + rng.uniform_f64()).collect();
    let velocity: Vec<Vec3> = position
        .iter()
        .map(|p| {
            std::array::from_fn(|k| {
                2.0 * rng.uniform_f64() - 1.0 - 0.8 * (p[k] - [1.2, 0.1, 0.7][k])
            })
        })
        .collect();
    complete(position, mass, velocity, 40, 0.4, seed)
}

/// Per particle, Σ_j m_j |F_ij| r_ij and ½ Σ_j m_j |F_ij v_ij·x_ij|: the scales of a_i and du_i
/// that round-off is measured against.
fn force_scales(set: &Set, viscosity: Viscosity) -> (Vec<f64>, Vec<f64>) {
    let (alpha, beta) = viscosity.coefficients();
    let side = |i: usize| {
        let f = if viscosity.uses_balsara() {
            set.balsara[i]
        } else {
            1.0
        };
        ForceSide::new(set.h[i], set.rho[i], set.pressure[i], set.sound_speed[i], f)
    };
    let n = set.len();
    let (mut a_scale, mut du_scale) = (vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        let side_i = side(i);
        for j in 0..n {
            let dx: Vec3 = std::array::from_fn(|k| set.position[i][k] - set.position[j][k]);
            let dv: Vec3 = std::array::from_fn(|k| set.velocity[i][k] - set.velocity[j][k]);
            let r2 = norm2(&dx);
            let pair = force_pair(&M4, dx, dv, r2, &side_i, &side(j), alpha, beta);
            a_scale[i] += set.mass[j] * pair.factor.abs() * r2.sqrt();
            du_scale[i] += 0.5 * set.mass[j] * pair.work.abs();
        }
    }
    (a_scale, du_scale)
}

const VISCOSITIES: [Viscosity; 3] = [
    Viscosity::Off,
    Viscosity::Monaghan {
        alpha: 1.0,
        beta: 2.0,
    },
    Viscosity::MonaghanBalsara {
        alpha: 1.0,
        beta: 2.0,
    },
];

#[test]
fn production_loop_matches_brute_force_on_clustered_data() {
    let set = clustered_set(3000, 7);
    for viscosity in VISCOSITIES {
        let fast = forces(&set, viscosity, false);
        let brute = forces(&set, viscosity, true);
        let (a_scale, du_scale) = force_scales(&set, viscosity);
        let (mut worst_a, mut worst_du) = (0.0f64, 0.0f64);
        for i in 0..set.len() {
            for k in 0..3 {
                worst_a = worst_a.max(
                    (fast.acceleration[i][k] - brute.acceleration[i][k]).abs()
                        / a_scale[i].max(f64::MIN_POSITIVE),
                );
            }
            worst_du =
                worst_du.max((fast.du[i] - brute.du[i]).abs() / du_scale[i].max(f64::MIN_POSITIVE));
            // The maximum does not depend on the order: the same bits.
            assert_eq!(fast.v_sig[i], brute.v_sig[i], "v_sig of {i}");
            assert!(fast.v_sig[i] >= 2.0 * set.sound_speed[i]);
        }
        eprintln!("{viscosity:?}: fast vs brute force, max |Δa|/scale = {worst_a:.2e}, max |Δdu|/scale = {worst_du:.2e}");
        // Measured ≤ 1.2e-15 for both: only the order of the additions differs.
        assert!(worst_a <= 1e-12 && worst_du <= 1e-12);
    }
    let n = set.len();
    let (mut d_fast, mut c_fast, mut d_brute, mut c_brute) =
        (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut tree = Tree::build(&set.position).unwrap();
    velocity_gradients(
        &M4,
        &mut tree,
        &set.mass,
        &set.h,
        &set.rho,
        &set.velocity,
        &mut d_fast,
        &mut c_fast,
    )
    .unwrap();
    velocity_gradients_brute_force(
        &M4,
        &set.position,
        &set.mass,
        &set.h,
        &set.rho,
        &set.velocity,
        &mut d_brute,
        &mut c_brute,
    )
    .unwrap();
    for i in 0..n {
        let scale = d_brute[i].abs().max(c_brute[i]).max(1e-300);
        assert!(
            (d_fast[i] - d_brute[i]).abs() <= 1e-11 * scale,
            "∇·v of {i}: {} vs {}",
            d_fast[i],
            d_brute[i]
        );
        assert!(
            (c_fast[i] - c_brute[i]).abs() <= 1e-11 * scale,
            "|∇×v| of {i}"
        );
    }
}

#[test]
fn momentum_energy_and_angular_momentum_are_conserved() {
    let set = clustered_set(6000, 11);
    for viscosity in VISCOSITIES {
        let f = forces(&set, viscosity, false);
        let (mut p, mut p_scale) = ([0.0; 3], 0.0);
        let (mut l, mut l_scale) = ([0.0; 3], 0.0);
        let (mut e, mut e_scale) = (0.0, 0.0);
        for i in 0..set.len() {
            let (m, a, x, v) = (
                set.mass[i],
                &f.acceleration[i],
                &set.position[i],
                &set.velocity[i],
            );
            let torque = cross(x, a);
            for k in 0..3 {
                p[k] += m * a[k];
                l[k] += m * torque[k];
            }
            p_scale += m * norm(a);
            l_scale += m * norm(x) * norm(a);
            let power = dot(v, a);
            e += m * (power + f.du[i]);
            e_scale += m * (power.abs() + f.du[i].abs());
        }
        let (p_rel, l_rel, e_rel) = (norm(&p) / p_scale, norm(&l) / l_scale, e.abs() / e_scale);
        eprintln!("{viscosity:?}: |Σ m a|/Σ m|a| = {p_rel:.2e}, |Σ m x×a|/Σ m|x||a| = {l_rel:.2e}, |dE/dt|/Σ m(|v·a|+|du|) = {e_rel:.2e}");
        // Measured ≤ 5.4e-17 each: round-off of the mass products and of the final sums.
        assert!(p_rel <= 1e-13, "momentum");
        assert!(l_rel <= 1e-13, "angular momentum");
        assert!(e_rel <= 1e-13, "energy");
    }
}

#[test]
fn viscosity_only_heats_and_is_silent_when_off() {
    // Pressureless gas: without viscosity nothing acts (exact zeros); with it every particle is
    // heated (each pair's Π_ij v_ij·∇W̄ ≥ 0) and the heat equals the kinetic energy lost.
    let mut set = clustered_set(3000, 13);
    set.pressure.iter_mut().for_each(|p| *p = 0.0);
    let off = forces(&set, Viscosity::Off, false);
    assert!(off.acceleration.iter().all(|a| a == &[0.0; 3]));
    assert!(off.du.iter().all(|&du| du == 0.0));
    for viscosity in &VISCOSITIES[1..] {
        let f = forces(&set, *viscosity, false);
        assert!(
            f.du.iter().all(|&du| du >= 0.0),
            "{viscosity:?}: viscous cooling"
        );
        let heat: f64 = (0..set.len()).map(|i| set.mass[i] * f.du[i]).sum();
        let kinetic: f64 = (0..set.len())
            .map(|i| {
                set.mass[i]
                    * (0..3)
                        .map(|k| set.velocity[i][k] * f.acceleration[i][k])
                        .sum::<f64>()
            })
            .sum();
        assert!(heat > 0.0);
        assert!(
            (heat + kinetic).abs() <= 1e-13 * heat,
            "{viscosity:?}: heat {heat}, kinetic {kinetic}"
        );
    }
    // With pressure as well, the viscous part of du (with − without) is ≥ 0 for every particle.
    let set = clustered_set(3000, 13);
    let off = forces(&set, Viscosity::Off, false);
    let on = forces(&set, Viscosity::default(), false);
    let (_, du_scale) = force_scales(&set, Viscosity::default());
    for (i, scale) in du_scale.iter().enumerate() {
        assert!(on.du[i] - off.du[i] >= -1e-13 * scale, "{i}");
    }
}

#[test]
fn bit_identical_for_any_thread_count() {
    // A Plummer sphere exercises the per-particle fallbacks of sparse halo leaves.
    let p = plummer(30_000, 0.1, 100.0, 1.0, 12).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(21);
    let velocity: Vec<Vec3> = (0..p.len())
        .map(|_| std::array::from_fn(|_| rng.uniform_f64() - 0.5))
        .collect();
    let mass: Vec<f64> = (0..p.len()).map(|i| 1.0 + (i % 5) as f64).collect();
    let set = complete(p.position, mass, velocity, 48, 0.0, 5);
    let go = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let n = set.len();
                let f = forces(&set, Viscosity::default(), false);
                let (mut div, mut curl) = (vec![0.0; n], vec![0.0; n]);
                let mut tree = Tree::build(&set.position).unwrap();
                velocity_gradients(
                    &M4,
                    &mut tree,
                    &set.mass,
                    &set.h,
                    &set.rho,
                    &set.velocity,
                    &mut div,
                    &mut curl,
                )
                .unwrap();
                let mut bits: Vec<u64> = f
                    .acceleration
                    .iter()
                    .flat_map(|a| a.map(f64::to_bits))
                    .collect();
                bits.extend(
                    f.du.iter()
                        .chain(&f.v_sig)
                        .chain(&div)
                        .chain(&curl)
                        .map(|x| x.to_bits()),
                );
                bits
            })
    };
    let one = go(1);
    assert!(one == go(2), "1 vs 2 threads");
    assert!(one == go(3), "1 vs 3 threads");
}

/// A simple-cubic (or fcc) lattice of `cells`³ cells in the unit box, ρ from the SPH sum with
/// uniform h = `eta` × spacing, and the indices of the particles farther than 2h + spacing from
/// every face (their whole support lies inside the lattice, so the lattice sums are symmetric).
fn lattice_set(
    kind: LatticeKind,
    cells: usize,
    eta: f64,
    velocity: impl Fn(&Vec3) -> Vec3,
) -> (Set, Vec<usize>) {
    let bounds = Aabb {
        lo: [0.0; 3],
        hi: [1.0; 3],
    };
    let lat = lattice_cells(kind, [cells; 3], bounds).unwrap();
    let n = lat.len();
    let spacing = (1.0 / n as f64).cbrt();
    let h = vec![eta * spacing; n];
    let mut tree = Tree::build(&lat.position).unwrap();
    let (mut rho, mut count) = (vec![0.0; n], vec![0; n]);
    density(&M4, &mut tree, &lat.mass, &h, &mut rho, &mut count).unwrap();
    let margin = 2.0 * h[0] + spacing;
    let interior = (0..n)
        .filter(|&i| {
            lat.position[i]
                .iter()
                .all(|&x| x > margin && x < 1.0 - margin)
        })
        .collect();
    let velocity = lat.position.iter().map(velocity).collect();
    let set = Set {
        position: lat.position,
        mass: lat.mass,
        h,
        rho,
        velocity,
        pressure: vec![1.0; n],
        sound_speed: vec![1.0; n],
        balsara: vec![1.0; n],
    };
    (set, interior)
}

fn gradients(set: &Set) -> (Vec<f64>, Vec<f64>) {
    let n = set.len();
    let (mut div, mut curl) = (vec![0.0; n], vec![0.0; n]);
    let mut tree = Tree::build(&set.position).unwrap();
    velocity_gradients(
        &M4,
        &mut tree,
        &set.mass,
        &set.h,
        &set.rho,
        &set.velocity,
        &mut div,
        &mut curl,
    )
    .unwrap();
    (div, curl)
}

#[test]
fn uniform_pressure_on_a_lattice_exerts_no_force() {
    // Every interior particle sees its neighbours in ± pairs, so Σ_j F x_ij cancels to round-off.
    for kind in [LatticeKind::Sc, LatticeKind::Fcc] {
        let (mut set, interior) = lattice_set(kind, 12, 1.5, |_| [0.0; 3]);
        set.rho.iter_mut().for_each(|r| *r = 1.0);
        let f = forces(&set, Viscosity::default(), false);
        let (a_scale, _) = force_scales(&set, Viscosity::default());
        let worst = interior
            .iter()
            .map(|&i| norm(&f.acceleration[i]) / a_scale[i])
            .fold(0.0, f64::max);
        eprintln!(
            "{kind:?}: {} interior particles, max |a|/Σ m|F|r = {worst:.2e}",
            interior.len()
        );
        assert!(!interior.is_empty());
        // Measured 2.7e-16 (sc) and 4.0e-16 (fcc).
        assert!(worst <= 1e-14);
        assert!(interior
            .iter()
            .all(|&i| f.du[i] == 0.0 && f.v_sig[i] == 2.0));
    }
}

/// The lattice-sum ratio R_i = [−⅓ Σ_j m_j r_ij W̄'(r_ij)] / ρ_i, W̄' = ½ [W'(r, h_i) + W'(r, h_j)]:
/// on a lattice with cubic symmetry Σ_j m_j W̄'_ij x_ij,a x_ij,b / r_ij = −ρ_i R_i δ_ab, so the SPH
/// estimates of (H6) give ∇·(A x) = R_i trace(A) and |∇×v| = R_i |ω| up to round-off.
/// In the continuum R = 1 (∫ r W' dV = −3 ∫ W dV); R − 1 is the kernel-smoothing (aliasing) error
/// of the discrete lattice sums, a property of the kernel and of h/spacing, not of the loop.
fn lattice_ratio(set: &Set, i: usize) -> f64 {
    let mut sum = 0.0;
    for j in 0..set.len() {
        let r = (0..3)
            .map(|k| (set.position[i][k] - set.position[j][k]).powi(2))
            .sum::<f64>()
            .sqrt();
        sum += set.mass[j] * r * 0.5 * (M4.dw_dr(r, set.h[i]) + M4.dw_dr(r, set.h[j]));
    }
    -sum / (3.0 * set.rho[i])
}

#[test]
fn divergence_of_a_linear_field_is_its_trace() {
    // v = A x on lattice interiors. The estimate must equal R_i trace(A) (see `lattice_ratio`) to
    // round-off — the off-diagonal and antisymmetric parts of A cancel by symmetry — and R_i − 1 is
    // the kernel-smoothing error of M4 on the lattice. Computed independently (a direct lattice
    // sum): at h = 1.5 spacing (N_N ≈ 93 sc, 135 fcc) R − 1 = 8.3e-3 (sc), −1.0e-2 (fcc); at h = 2
    // spacing (N_N ≈ 250) 1.3e-4 (sc), 8.0e-4 (fcc). So the tolerance on |∇·v − trace A| / trace A
    // is 1.5e-2 at η = 1.5 and 1e-3 at η = 2: the discretisation error of the standard estimator,
    // which is not first-order consistent on a finite set of neighbours.
    let a = [[0.3, -0.7, 0.2], [0.5, -1.1, 0.9], [-0.4, 0.6, 0.45]];
    let trace = a[0][0] + a[1][1] + a[2][2];
    for (kind, cells, eta, tolerance) in [
        (LatticeKind::Sc, 14, 1.5, 1.5e-2),
        (LatticeKind::Fcc, 9, 1.5, 1.5e-2),
        (LatticeKind::Sc, 16, 2.0, 1e-3),
        (LatticeKind::Fcc, 11, 2.0, 1e-3),
    ] {
        let (set, interior) = lattice_set(kind, cells, eta, |x| {
            std::array::from_fn(|r| (0..3).map(|c| a[r][c] * x[c]).sum())
        });
        assert!(!interior.is_empty());
        let (div, _) = gradients(&set);
        let (mut worst_loop, mut worst) = (0.0f64, 0.0f64);
        for &i in &interior {
            let ratio = lattice_ratio(&set, i);
            worst_loop = worst_loop.max((div[i] - ratio * trace).abs() / trace.abs());
            worst = worst.max((div[i] - trace).abs() / trace.abs());
        }
        eprintln!(
            "{kind:?}, h = {eta} spacing, {} interior: |∇·v − R tr A|/tr A ≤ {worst_loop:.1e}; |∇·v − tr A|/tr A ≤ {worst:.2e}",
            interior.len()
        );
        assert!(worst_loop <= 1e-12);
        assert!(worst <= tolerance);
    }
}

#[test]
fn balsara_switch_tells_shear_from_compression() {
    // f_i = |∇·v| / (|∇·v| + |∇×v| + 10⁻⁴ c/h). Pure shear v = (s y, 0, 0): ∇·v = 0 (to round-off
    // on the symmetric lattice), |∇×v| = R s (see `lattice_ratio`), so f ≈ 0. Pure compression
    // v = −x: ∇×v = 0 exactly (x_ij × x_ij = 0), ∇·v = −3R, so f = 3R/(3R + 10⁻⁴ c/h) ≈ 1 − 3.6e-4
    // for c = 1, h = 1.5/16.
    let n_cells = 16;
    for (name, field, expect_one) in [
        (
            "shear",
            (|x: &Vec3| [2.0 * x[1], 0.0, 0.0]) as fn(&Vec3) -> Vec3,
            false,
        ),
        ("compression", |x: &Vec3| [-x[0], -x[1], -x[2]], true),
    ] {
        let (set, interior) = lattice_set(LatticeKind::Sc, n_cells, 1.5, field);
        let (div, curl) = gradients(&set);
        let mut f = vec![0.0; set.len()];
        balsara_factors(&div, &curl, &set.sound_speed, &set.h, &mut f).unwrap();
        let (lo, hi) = interior
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &i| {
                (lo.min(f[i]), hi.max(f[i]))
            });
        eprintln!(
            "{name}: Balsara f in [{lo:.3e}, {hi:.3e}] over {} interior particles",
            interior.len()
        );
        for &i in &interior {
            let ratio = lattice_ratio(&set, i);
            if expect_one {
                assert_eq!(curl[i], 0.0);
                assert!((div[i] + 3.0 * ratio).abs() <= 1e-12 * 3.0);
            } else {
                assert!(div[i].abs() <= 1e-13);
                assert!((curl[i] - 2.0 * ratio).abs() <= 1e-12 * 2.0);
            }
        }
        if expect_one {
            assert!(lo >= 0.999 && hi <= 1.0);
        } else {
            assert!(hi <= 1e-12);
        }
    }
}

#[test]
#[ignore = "timing; run with --release -- --ignored --nocapture"]
fn timing() {
    for n in [100_000usize, 1_000_000] {
        let p = starsph::setup::uniform_random_density_one(
            n,
            Aabb {
                lo: [0.0; 3],
                hi: [1.0; 3],
            },
            3,
        )
        .unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let velocity: Vec<Vec3> = (0..n)
            .map(|_| std::array::from_fn(|_| rng.uniform_f64() - 0.5))
            .collect();
        let t0 = std::time::Instant::now();
        let set = complete(p.position, p.mass, velocity, 48, 0.0, 1);
        let prep = t0.elapsed().as_secs_f64();
        let mut tree = Tree::build(&set.position).unwrap();
        tree.set_smoothing_lengths(&set.h, 2.0).unwrap();
        let (mut div, mut curl) = (vec![0.0; n], vec![0.0; n]);
        let t1 = std::time::Instant::now();
        velocity_gradients(
            &M4,
            &mut tree,
            &set.mass,
            &set.h,
            &set.rho,
            &set.velocity,
            &mut div,
            &mut curl,
        )
        .unwrap();
        let grad = t1.elapsed().as_secs_f64();
        let mut f = Forces {
            acceleration: vec![[0.0; 3]; n],
            du: vec![0.0; n],
            v_sig: vec![0.0; n],
        };
        let mut out = HydroOutput {
            acceleration: &mut f.acceleration,
            internal_energy_rate: &mut f.du,
            max_signal_speed: &mut f.v_sig,
        };
        let t2 = std::time::Instant::now();
        hydro_forces(&M4, &mut tree, &set.input(), Viscosity::default(), &mut out).unwrap();
        let force = t2.elapsed().as_secs_f64();
        let t3 = std::time::Instant::now();
        let (mut rho, mut count) = (vec![0.0; n], vec![0; n]);
        density(&M4, &mut tree, &set.mass, &set.h, &mut rho, &mut count).unwrap();
        let dens = t3.elapsed().as_secs_f64();
        eprintln!(
            "N = {n}, {} threads: h+ρ+EOS+gradients setup {prep:.3} s; density {dens:.3} s; velocity_gradients {grad:.3} s; hydro_forces {force:.3} s ({:.1} ns/particle)",
            rayon::current_num_threads(),
            1e9 * force / n as f64
        );
    }
}
