use super::*;
use crate::kernel::Kernel;
use crate::math::norm;
use crate::setup::clustered::{clumps, plummer};
use crate::setup::spherical::{
    polytrope_n1, polytrope_n1_potential, uniform_sphere, uniform_sphere_potential,
};
use crate::smoothing::exact_smoothing_lengths;
use crate::tree::Tree;

fn solve<G: GravitySolver>(solver: &G, x: &[Vec3], m: &[f64], h: &[f64]) -> (Vec<Vec3>, Vec<f64>) {
    let mut a = vec![[0.0; 3]; x.len()];
    let mut p = vec![0.0; x.len()];
    solver.accelerations(x, m, h, &mut a, &mut p).unwrap();
    (a, p)
}

/// Smoothing lengths for N_N = 48.
fn smoothing(x: &[Vec3]) -> Vec<f64> {
    let tree = Tree::build(x).unwrap();
    exact_smoothing_lengths(&tree, 48, 2.0).unwrap()
}

/// The M4 softened pair written out (Price & Monaghan 2007, eqs. A1–A3, our h): field m(<q)/r² and
/// potential, per unit G m.
fn m4_pair(r: f64, h: f64) -> (f64, f64) {
    let q = r / h;
    if q < 1.0 {
        (
            (4.0 / 3.0 * q - 1.2 * q.powi(3) + 0.5 * q.powi(4)) / (h * h),
            (2.0 / 3.0 * q * q - 0.3 * q.powi(4) + 0.1 * q.powi(5) - 1.4) / h,
        )
    } else if q < 2.0 {
        (
            (8.0 / 3.0 * q - 3.0 * q * q + 1.2 * q.powi(3)
                - q.powi(4) / 6.0
                - 1.0 / (15.0 * q * q))
                / (h * h),
            (4.0 / 3.0 * q * q - q.powi(3) + 0.3 * q.powi(4) - q.powi(5) / 30.0 - 1.6
                + 1.0 / (15.0 * q))
                / h,
        )
    } else {
        (1.0 / (r * r), -1.0 / r)
    }
}

#[test]
fn two_particles_match_the_analytic_pair() {
    let g = 2.5;
    let (m0, m1) = (0.3, 1.7);
    for (h0, h1) in [(0.4, 0.4), (0.2, 0.9)] {
        for r in [0.05, 0.3, 0.55, 1.0, 1.7, 1.81, 2.5, 10.0] {
            let x = vec![[0.1, -0.2, 0.3], [0.1 + r * 0.6, -0.2 + r * 0.8, 0.3]];
            let (f0, p0) = m4_pair(r, h0);
            let (f1, p1) = m4_pair(r, h1);
            let (field, pot) = (0.5 * (f0 + f1), 0.5 * (p0 + p1));
            for solver in [SolverKind::Direct, SolverKind::Tree] {
                let opts = GravityOptions {
                    solver,
                    gravitational_constant: g,
                    ..Default::default()
                };
                let mut a = vec![[0.0; 3]; 2];
                let mut p = vec![0.0; 2];
                compute_gravity(&opts, &x, &[m0, m1], &[h0, h1], &mut a, &mut p).unwrap();
                // Particle 0 is pulled towards 1 along (0.6, 0.8). The tree evaluates the near
                // field in f32 (relative rounding ~10⁻⁷), the direct sum in f64.
                let tol = if solver == SolverKind::Direct {
                    1e-12
                } else {
                    1e-6
                };
                let want0 = [g * m1 * field * 0.6, g * m1 * field * 0.8, 0.0];
                for k in 0..3 {
                    assert!(
                        (a[0][k] - want0[k]).abs() <= tol * norm(&want0),
                        "{solver} r = {r}: {:?} vs {want0:?}",
                        a[0]
                    );
                    // Antisymmetric pair force: m0 a0 = −m1 a1.
                    assert!((m0 * a[0][k] + m1 * a[1][k]).abs() <= tol * 0.1 * m0 * norm(&a[0]));
                }
                assert!(
                    (p[0] - g * m1 * pot).abs() <= tol * (g * m1 * pot).abs(),
                    "{solver} r = {r}"
                );
                assert!(
                    (p[1] - g * m0 * pot).abs() <= tol * (g * m0 * pot).abs(),
                    "{solver} r = {r}"
                );
                if r >= 2.0 * h0.max(h1) {
                    assert!((norm(&a[0]) - g * m1 / (r * r)).abs() <= tol * norm(&a[0]));
                    assert!((p[0] + g * m1 / r).abs() <= tol * p[0].abs());
                }
            }
        }
    }
    // Coincident particles: no force, the central potential −7/5 G m/h.
    let (a, p) = solve(
        &DirectSum::default(),
        &[[0.5; 3], [0.5; 3]],
        &[1.0, 1.0],
        &[0.5, 0.5],
    );
    assert_eq!(a[0], [0.0; 3]);
    assert!((p[0] + 1.4 / 0.5).abs() < 1e-14);
}

#[test]
fn force_is_minus_the_gradient_of_the_potential() {
    // Small clustered set; every pair distance from well inside the kernel to far outside.
    let p = plummer(200, 0.2, 10.0, 1.0, 5).unwrap();
    let x = p.position.clone();
    let h: Vec<f64> = (0..x.len())
        .map(|i| 0.05 + 0.3 * ((i * 37 % 101) as f64 / 101.0))
        .collect();
    for kernel in [KernelChoice::M4, KernelChoice::WendlandC4] {
        let opts = GravityOptions {
            solver: SolverKind::Direct,
            kernel,
            ..Default::default()
        };
        let mut a = vec![[0.0; 3]; x.len()];
        let mut phi = vec![0.0; x.len()];
        compute_gravity(&opts, &x, &p.mass, &h, &mut a, &mut phi).unwrap();
        for i in (0..x.len()).step_by(17) {
            for k in 0..3 {
                let d = 1e-6;
                let mut shifted = x.clone();
                let mut pot_at = |s: f64| {
                    shifted[i][k] = x[i][k] + s;
                    let mut aa = vec![[0.0; 3]; x.len()];
                    let mut pp = vec![0.0; x.len()];
                    compute_gravity(&opts, &shifted, &p.mass, &h, &mut aa, &mut pp).unwrap();
                    pp[i]
                };
                let grad = (pot_at(d) - pot_at(-d)) / (2.0 * d);
                assert!(
                    (a[i][k] + grad).abs() <= 1e-6 * norm(&a[i]),
                    "{kernel} particle {i} axis {k}: a = {}, −∇φ = {}",
                    a[i][k],
                    -grad
                );
            }
        }
    }
}

#[test]
fn direct_sum_conserves_momentum_to_round_off() {
    let p = clumps(
        3000,
        crate::math::Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        },
        3,
    )
    .unwrap();
    let h = smoothing(&p.position);
    let (a, _) = solve(&DirectSum::default(), &p.position, &p.mass, &h);
    let (mut total, mut scale) = ([0.0; 3], 0.0);
    for (ai, &m) in a.iter().zip(&p.mass) {
        for k in 0..3 {
            total[k] += m * ai[k];
        }
        scale += m * norm(ai);
    }
    assert!(
        norm(&total) <= 1e-13 * scale,
        "|Σ m a| / Σ m|a| = {:e}",
        norm(&total) / scale
    );
}

/// Tree against direct on clustered sets: the rms relative error falls with θ and is ≤ 10⁻³ at
/// θ = 0.5; the tree's momentum drift stays below its force error.
#[test]
fn tree_matches_direct_on_clustered_sets() {
    let sets = [
        ("plummer", plummer(12_000, 0.1, 100.0, 1.0, 7).unwrap()),
        (
            "clumps",
            clumps(
                12_000,
                crate::math::Aabb {
                    lo: [0.0; 3],
                    hi: [1.0; 3],
                },
                8,
            )
            .unwrap(),
        ),
    ];
    for (name, p) in sets {
        let h = smoothing(&p.position);
        let (a_direct, p_direct) = solve(&DirectSum::default(), &p.position, &p.mass, &h);
        let mut last = f64::INFINITY;
        for theta in [0.7, 0.5, 0.3] {
            let bh = BarnesHut::new(M4, 1.0, theta);
            let (a, pot) = solve(&bh, &p.position, &p.mass, &h);
            let err = rms_relative_error(&a, &a_direct).unwrap();
            // The same walk all in f64: single precision adds rounding that matters only where
            // the net force is a small remainder of large contributions (near a centre).
            let (a64, _) = solve(
                &BarnesHut {
                    single_precision: false,
                    ..bh
                },
                &p.position,
                &p.mass,
                &h,
            );
            let err64 = rms_relative_error(&a64, &a_direct).unwrap();
            eprintln!("{name} θ = {theta}: all-f64 rms |Δa|/|a| = {err64:.3e}");
            assert!(
                err <= 1.01 * err64 + 1e-6,
                "{name} θ = {theta}: f32 {err:e} vs f64 {err64:e}"
            );
            let pot_err = (pot
                .iter()
                .zip(&p_direct)
                .map(|(x, y)| ((x - y) / y).powi(2))
                .sum::<f64>()
                / pot.len() as f64)
                .sqrt();
            let (mut total, mut scale) = ([0.0; 3], 0.0);
            for (ai, &m) in a.iter().zip(&p.mass) {
                for k in 0..3 {
                    total[k] += m * ai[k];
                }
                scale += m * norm(ai);
            }
            let drift = norm(&total) / scale;
            eprintln!("{name} θ = {theta}: rms |Δa|/|a| = {err:.3e}, rms Δφ/φ = {pot_err:.3e}, momentum drift {drift:.3e}");
            assert!(err < last, "{name}: error does not fall with θ");
            assert!(
                drift <= err,
                "{name} θ = {theta}: drift {drift:e} above the force error {err:e}"
            );
            assert!(pot_err <= err, "{name} θ = {theta}");
            if theta == 0.5 {
                assert!(err <= 1e-3, "{name}: rms error {err:e} at θ = 0.5");
            }
            last = err;
        }
    }
}

#[test]
fn zero_opening_angle_is_the_direct_sum() {
    let p = plummer(2000, 0.1, 20.0, 1.0, 2).unwrap();
    let h = smoothing(&p.position);
    let (a_direct, p_direct) = solve(&DirectSum::default(), &p.position, &p.mass, &h);
    // All in f64: the same pairs as the direct sum, in another order.
    let exact = BarnesHut {
        single_precision: false,
        ..BarnesHut::new(M4, 1.0, 0.0)
    };
    let (a, pot) = solve(&exact, &p.position, &p.mass, &h);
    assert!(rms_relative_error(&a, &a_direct).unwrap() < 1e-13);
    for (x, y) in pot.iter().zip(&p_direct) {
        assert!((x - y).abs() < 1e-13 * y.abs());
    }
    // The default near field in f32 with f64 sums every 64 sources: ~10⁻⁷.
    let (a, pot) = solve(&BarnesHut::new(M4, 1.0, 0.0), &p.position, &p.mass, &h);
    let err = rms_relative_error(&a, &a_direct).unwrap();
    eprintln!("θ = 0, f32 near field: rms error {err:.3e}");
    assert!(err < 1e-6, "{err:e}");
    for (x, y) in pot.iter().zip(&p_direct) {
        assert!((x - y).abs() < 1e-6 * y.abs());
    }
}

#[test]
fn bit_identical_for_one_and_two_threads() {
    let p = clumps(
        20_000,
        crate::math::Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        },
        4,
    )
    .unwrap();
    let h = smoothing(&p.position);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let tree = solve(&BarnesHut::default(), &p.position, &p.mass, &h);
            let sample: Vec<usize> = (0..p.len()).step_by(97).collect();
            let mut a = vec![[0.0; 3]; sample.len()];
            let mut q = vec![0.0; sample.len()];
            DirectSum::default()
                .accelerations_at(&sample, &p.position, &p.mass, &h, &mut a, &mut q)
                .unwrap();
            (tree, a, q)
        })
    };
    let one = run(1);
    let two = run(2);
    assert!(one == two, "results differ between 1 and 2 threads");
    // The subset direct sum equals the full one on the sampled particles.
    let (a_full, p_full) = solve(&DirectSum::default(), &p.position, &p.mass, &h);
    for (k, i) in (0..p.len()).step_by(97).enumerate() {
        assert_eq!(one.1[k], a_full[i]);
        assert_eq!(one.2[k], p_full[i]);
    }
}

/// One workspace kept across calls of different particle sets, sizes, solvers, kernels and
/// thread counts gives exactly the results of fresh calls, and a repeated call reuses its buffers.
#[test]
fn workspace_reuse_is_bit_identical() {
    let cube = crate::math::Aabb {
        lo: [0.0; 3],
        hi: [1.0; 3],
    };
    let big = clumps(6000, cube, 3).unwrap();
    let small = plummer(2500, 0.1, 20.0, 1.0, 5).unwrap();
    let (h_big, h_small) = (smoothing(&big.position), smoothing(&small.position));
    let fresh = |o: &GravityOptions, x: &[Vec3], m: &[f64], h: &[f64]| {
        let mut a = vec![[0.0; 3]; x.len()];
        let mut p = vec![0.0; x.len()];
        compute_gravity(o, x, m, h, &mut a, &mut p).unwrap();
        (a, p)
    };
    let reused =
        |ws: &mut GravityWorkspace, o: &GravityOptions, x: &[Vec3], m: &[f64], h: &[f64]| {
            let mut a = vec![[1.0; 3]; x.len()];
            let mut p = vec![1.0; x.len()];
            compute_gravity_in(ws, o, x, m, h, &mut a, &mut p).unwrap();
            (a, p)
        };
    let tree = GravityOptions::default();
    let wendland = GravityOptions {
        kernel: KernelChoice::WendlandC4,
        opening_angle: 0.3,
        ..tree
    };
    let direct = GravityOptions {
        solver: SolverKind::Direct,
        ..tree
    };
    let mut ws = GravityWorkspace::new();
    let sets = [
        (&big, &h_big, tree),
        (&small, &h_small, tree),
        (&big, &h_big, wendland),
        (&small, &h_small, direct),
        (&big, &h_big, tree),
    ];
    for (k, (p, h, o)) in sets.into_iter().enumerate() {
        let want = fresh(&o, &p.position, &p.mass, h);
        let got = reused(&mut ws, &o, &p.position, &p.mass, h);
        assert!(
            got == want,
            "call {k}: a reused workspace changes the result"
        );
    }
    // Two threads on the workspace left by one thread.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let want = fresh(&tree, &big.position, &big.mass, &h_big);
    let got = pool.install(|| reused(&mut ws, &tree, &big.position, &big.mass, &h_big));
    assert!(got == want, "two threads on a reused workspace");
    // The same set again: every N-sized buffer but the tree is the one of the last call.
    let before = ws.tree_buffer_addresses();
    let got = pool.install(|| reused(&mut ws, &tree, &big.position, &big.mass, &h_big));
    assert!(got == want);
    let after = ws.tree_buffer_addresses();
    assert_eq!(after.0, before.0, "buffers were reallocated");
    // At most one scratch per task running at once.
    assert!(
        after.1 <= rayon::current_num_threads().max(2),
        "{} scratches",
        after.1
    );
    eprintln!("{ws:?}");
}

/// Mean of the particles' potential minus the analytic one in radial shells, relative to |φ(0)|.
fn shell_errors(
    x: &[Vec3],
    pot: &[f64],
    radius: f64,
    exact: impl Fn(f64) -> f64,
) -> Vec<(f64, f64)> {
    let shells = 10;
    let mut sum = vec![(0.0, 0usize); shells];
    for (q, &phi) in x.iter().zip(pot) {
        let r = norm(q);
        let s = ((r / radius * shells as f64) as usize).min(shells - 1);
        sum[s].0 += phi - exact(r);
        sum[s].1 += 1;
    }
    let scale = exact(0.0).abs();
    sum.iter()
        .enumerate()
        .filter(|(_, s)| s.1 > 50)
        .map(|(k, s)| {
            (
                (k as f64 + 0.5) / shells as f64 * radius,
                s.0 / s.1 as f64 / scale,
            )
        })
        .collect()
}

/// A uniform sphere of 30 000 particles against φ = −GM(3R² − r²)/(2R³) inside. Single particles'
/// potentials scatter (random sampling), so shell means are compared; their sampling scatter is
/// σ ≈ √(Σ m_j²/r_j²)/|φ(0)| ≈ 0.2 % here (smaller than for the polytrope: no central
/// concentration), and softening smooths the sharp edge over 2h ≈ 0.1 R, which lowers the mass the
/// edge particles see by ~0.1 %. Shells agree to 0.5 %; E_pot = −3GM²/(5R) (pairs only) to 0.5 %.
#[test]
fn uniform_sphere_matches_its_analytic_potential() {
    let (radius, mass, g) = (2.0, 3.0, 1.5);
    let p = uniform_sphere(30_000, radius, mass, 11).unwrap();
    let h = smoothing(&p.position);
    let (_, pot) = solve(&BarnesHut::new(M4, g, 0.5), &p.position, &p.mass, &h);
    let errors = shell_errors(&p.position, &pot, radius, |r| {
        uniform_sphere_potential(r, radius, mass, g)
    });
    eprintln!("uniform sphere shell errors: {errors:.4?}");
    for &(r, e) in &errors {
        assert!(e.abs() < 0.005, "shell at r = {r}: relative error {e}");
    }
    let e_pot = potential_energy(&p.mass, &pot).unwrap();
    let want = -0.6 * g * mass * mass / radius;
    eprintln!("uniform sphere E_pot = {e_pot}, analytic {want}");
    assert!(
        (e_pot / want - 1.0).abs() < 0.005,
        "E_pot = {e_pot}, analytic {want}"
    );
}

/// The n = 1 polytrope (M = R = G = 1) against φ = −1 − sin(πr)/(πr). Here the random sampling
/// dominates: at the centre φ = −Σ m_j/r_j, whose sampling standard deviation is
/// σ ≈ √(Σ m_j²/r_j²) ≈ 0.7 % of |φ(0)| = 2 for 30 000 particles (estimated from the sample
/// itself below), while softening changes φ(0) by ~0.1 % (h ≈ 0.1 at the centre). Shell means must
/// agree to 3σ; E_pot = −3GM²/((5 − n)R) = −0.75, far less noisy, to 0.5 %.
#[test]
fn polytrope_matches_its_analytic_potential() {
    let p = polytrope_n1(30_000, 12).unwrap();
    let h = smoothing(&p.position);
    let (_, pot) = solve(&BarnesHut::default(), &p.position, &p.mass, &h);
    let errors = shell_errors(&p.position, &pot, 1.0, polytrope_n1_potential);
    let sigma = p
        .position
        .iter()
        .zip(&p.mass)
        .map(|(q, &m)| m * m / norm(q).powi(2))
        .sum::<f64>()
        .sqrt()
        / 2.0;
    eprintln!("polytrope shell errors: {errors:.4?}, σ = {sigma:.4}");
    for &(r, e) in &errors {
        assert!(
            e.abs() < 3.0 * sigma,
            "shell at r = {r}: relative error {e}, σ = {sigma}"
        );
    }
    let e_pot = potential_energy(&p.mass, &pot).unwrap();
    eprintln!("polytrope E_pot = {e_pot}");
    assert!((e_pot / -0.75 - 1.0).abs() < 0.005, "E_pot = {e_pot}");
}

#[test]
fn wendland_tree_matches_wendland_direct() {
    let p = plummer(5000, 0.1, 50.0, 1.0, 9).unwrap();
    let h = smoothing(&p.position);
    let (a_direct, _) = solve(&DirectSum::new(WendlandC4, 1.0), &p.position, &p.mass, &h);
    let (a, _) = solve(
        &BarnesHut::new(WendlandC4, 1.0, 0.5),
        &p.position,
        &p.mass,
        &h,
    );
    assert!(rms_relative_error(&a, &a_direct).unwrap() < 1e-3);
    assert_eq!(WendlandC4.support(), 2.0);
}

#[test]
fn bad_input_is_an_error() {
    let x = vec![[0.0; 3], [1.0, 0.0, 0.0]];
    let mut a = vec![[0.0; 3]; 2];
    let mut p = vec![0.0; 2];
    let tree = BarnesHut::default();
    let direct = DirectSum::default();
    let solvers: [&dyn GravitySolver; 2] = [&tree, &direct];
    for s in solvers {
        assert!(matches!(
            s.accelerations(&x, &[1.0], &[0.1, 0.1], &mut a, &mut p),
            Err(Error::LengthMismatch { what: "masses", .. })
        ));
        assert!(matches!(
            s.accelerations(&x, &[1.0, 1.0], &[0.1, 0.1], &mut a[..1], &mut p),
            Err(Error::LengthMismatch { .. })
        ));
        assert!(matches!(
            s.accelerations(&x, &[1.0, 0.0], &[0.1, 0.1], &mut a, &mut p),
            Err(Error::InvalidParticle {
                index: 1,
                field: "m",
                ..
            })
        ));
        assert!(matches!(
            s.accelerations(&x, &[1.0, 1.0], &[0.1, f64::NAN], &mut a, &mut p),
            Err(Error::InvalidParticle {
                index: 1,
                field: "h",
                ..
            })
        ));
        let bad = vec![[0.0; 3], [f64::NAN, 0.0, 0.0]];
        assert!(matches!(
            s.accelerations(&bad, &[1.0, 1.0], &[0.1, 0.1], &mut a, &mut p),
            Err(Error::InvalidParticle {
                index: 1,
                field: "x",
                ..
            })
        ));
        assert!(matches!(
            s.accelerations(&[], &[], &[], &mut [], &mut []),
            Err(Error::InvalidParameter { .. })
        ));
    }
    for theta in [-0.1, f64::NAN, f64::INFINITY] {
        let t = BarnesHut::new(M4, 1.0, theta);
        assert!(matches!(
            t.accelerations(&x, &[1.0, 1.0], &[0.1, 0.1], &mut a, &mut p),
            Err(Error::InvalidParameter { .. })
        ));
    }
    assert!(DirectSum::new(M4, -1.0)
        .accelerations(&x, &[1.0, 1.0], &[0.1, 0.1], &mut a, &mut p)
        .is_err());
    assert!(DirectSum::default()
        .accelerations_at(&[2], &x, &[1.0, 1.0], &[0.1, 0.1], &mut a[..1], &mut p[..1])
        .is_err());
    assert!("tree".parse::<SolverKind>().is_ok() && "octree".parse::<SolverKind>().is_err());
    assert!(potential_energy(&[1.0], &[1.0, 2.0]).is_err());
}

/// Net force Σ m a, net torque Σ m x × a, and their scales Σ m |a|, Σ m |x| |a|.
fn net_force_and_torque(x: &[Vec3], m: &[f64], a: &[Vec3]) -> (f64, f64, f64, f64) {
    let (mut f, mut t, mut fs, mut ts) = ([0.0; 3], [0.0; 3], 0.0, 0.0);
    for ((xi, &mi), ai) in x.iter().zip(m).zip(a) {
        for k in 0..3 {
            f[k] += mi * ai[k];
        }
        t[0] += mi * (xi[1] * ai[2] - xi[2] * ai[1]);
        t[1] += mi * (xi[2] * ai[0] - xi[0] * ai[2]);
        t[2] += mi * (xi[0] * ai[1] - xi[1] * ai[0]);
        fs += mi * norm(ai);
        ts += mi * norm(xi) * norm(ai);
    }
    (norm(&f), norm(&t), fs, ts)
}

/// Two n = 1 polytropes of 1000 particles, 3 R apart and offset off the axes (a collision's
/// start). Without the correction the tree leaves a net force of ~10⁻⁵ Σ m|a| at θ = 0.5 (its
/// far field's truncation errors are not mutual), the same in f64, while θ = 0 (everything near
/// field, in f32) leaves ~10⁻⁹: the far field is the cause. With it (the default) Σ m a and
/// Σ m x × a vanish to f64 round-off of the sums (~√N 10⁻¹⁶ of their scales; 10⁻¹² allows for
/// the correction's own rounding), and the force error against the direct sum does not grow.
#[test]
fn tree_conserves_linear_and_angular_momentum() {
    let a = polytrope_n1(1000, 1).unwrap();
    let b = polytrope_n1(1000, 2).unwrap();
    let mut x = a.position.clone();
    x.extend(
        b.position
            .iter()
            .map(|p| [p[0] + 3.0, p[1] + 0.25, p[2] + 0.1]),
    );
    let m: Vec<f64> = a.mass.iter().chain(&b.mass).copied().collect();
    let h = smoothing(&x);
    let (a_direct, _) = solve(&DirectSum::default(), &x, &m, &h);
    let (f, t, fs, ts) = net_force_and_torque(&x, &m, &a_direct);
    assert!(f <= 1e-12 * fs && t <= 1e-12 * ts, "direct: {f:e} {t:e}");

    let raw = |theta: f64, single_precision: bool| BarnesHut {
        conserve_momentum: false,
        single_precision,
        ..BarnesHut::new(M4, 1.0, theta)
    };
    // θ = 0, f32 near field: rounding only.
    let (a0, _) = solve(&raw(0.0, true), &x, &m, &h);
    let (f0, t0, _, _) = net_force_and_torque(&x, &m, &a0);
    assert!(f0 < 1e-8 * fs && t0 < 1e-8 * ts, "θ = 0: {f0:e} {t0:e}");
    for theta in [0.5, 0.35] {
        let err_raw = {
            let (ar, _) = solve(&raw(theta, true), &x, &m, &h);
            let (fr, tr, _, _) = net_force_and_torque(&x, &m, &ar);
            let (a64, _) = solve(&raw(theta, false), &x, &m, &h);
            let (f64_, _, _, _) = net_force_and_torque(&x, &m, &a64);
            // The uncorrected walk: a net force far above the f32 rounding, the same in f64.
            assert!(
                fr > 1e-6 * fs && tr > 1e-6 * ts,
                "θ = {theta}: {fr:e} {tr:e}"
            );
            assert!(
                (fr - f64_).abs() < 0.01 * fr,
                "θ = {theta}: f32 {fr:e} f64 {f64_:e}"
            );
            rms_relative_error(&ar, &a_direct).unwrap()
        };
        let bh = BarnesHut::new(M4, 1.0, theta);
        assert!(bh.conserve_momentum);
        let (ac, _) = solve(&bh, &x, &m, &h);
        let (fc, tc, _, _) = net_force_and_torque(&x, &m, &ac);
        assert!(
            fc <= 1e-12 * fs && tc <= 1e-12 * ts,
            "θ = {theta}: |Σ m a| {fc:e} of {fs:e}, |Σ m x × a| {tc:e} of {ts:e}"
        );
        let err = rms_relative_error(&ac, &a_direct).unwrap();
        assert!(
            err <= 1.01 * err_raw,
            "θ = {theta}: rms error {err:e} vs {err_raw:e}"
        );
    }
}
