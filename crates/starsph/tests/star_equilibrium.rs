//! A relaxed star holds its equilibrium (issue 4; docs/VALIDATION.md "Polytropes"): an n = 1.5
//! polytrope (M = R = G = 1, γ = 5/3, 3 000 particles, N_N = 48) is relaxed with StarSmasher's drag
//! (`[relaxation]`, t_relax = 1 t_dyn) for 5 dynamical times t_dyn = √(R³/GM) = 1, then evolved
//! freely for 10 t_dyn. Asserted between the relaxed state and every later snapshot: the central
//! density (mean SPH ρ of the 32 particles nearest the centre of mass) and the radius holding 90 % of
//! the mass within 5 % ("a few per cent"; measured at most +3.0 % and −2.8 %, a slow contraction
//! of a star relaxed for only 5 t_dyn), total energy within 0.5 % (measured −5.0·10⁻⁵; see
//! docs/VALIDATION.md), and the relaxed central density within 10 % of the
//! profile's ρ_c = 5.99070 ρ̄ (SPH smooths the peak over ~2h).

use starsph::io::sph;
use starsph::params::RunParameters;
use starsph::particles::Particles;
use starsph::simulation::{run, snapshot_name};

const COMMON: &str = r#"
[sph]
neighbours = 48

[eos]
kind = "ideal"
gamma = 1.6666666666666667

[gravity]
solver = "tree"
theta = 0.5
"#;

/// (central density, radius of 90 % of the mass) about the centre of mass.
fn structure(p: &Particles) -> (f64, f64) {
    let total: f64 = p.mass.iter().sum();
    let mut c = [0.0; 3];
    for i in 0..p.len() {
        for k in 0..3 {
            c[k] += p.mass[i] * p.position[i][k] / total;
        }
    }
    let mut by_r: Vec<(f64, usize)> = (0..p.len())
        .map(|i| {
            (
                ((p.position[i][0] - c[0]).powi(2)
                    + (p.position[i][1] - c[1]).powi(2)
                    + (p.position[i][2] - c[2]).powi(2))
                .sqrt(),
                i,
            )
        })
        .collect();
    by_r.sort_by(|a, b| a.0.total_cmp(&b.0));
    let rho_c = by_r[..32].iter().map(|&(_, i)| p.density[i]).sum::<f64>() / 32.0;
    let mut m = 0.0;
    let r90 = by_r.iter().find(|&&(_, i)| {
        m += p.mass[i];
        m >= 0.9 * total
    });
    (rho_c, r90.unwrap().0)
}

#[test]
fn relaxed_polytrope_holds_its_structure_for_ten_dynamical_times() {
    let out = std::env::temp_dir().join(format!("starsph-star-eq-{}", std::process::id()));
    let relax_dir = out.join("relax");
    let relax = format!(
        "[run]\nend_time = 5.0\noutput_interval = 5.0\n{COMMON}\n[relaxation]\ndamping_time = 1.0\n\n[initial]\nkind = \"star\"\nparticles = 3000\nprofile = {{ kind = \"polytrope\", n = 1.5 }}\n"
    );
    let params = RunParameters::from_toml(&relax, std::path::Path::new("relax.toml")).unwrap();
    let relaxed = run(&params, &out, &relax_dir, &Default::default(), |_, _| {}).unwrap();
    let relaxed_path = relax_dir.join(snapshot_name(relaxed.snapshots - 1));

    let free_dir = out.join("free");
    let free = format!("[run]\nend_time = 10.0\noutput_interval = 2.5\n{COMMON}\n[initial]\nkind = \"file\"\npath = \"{}\"\n", relaxed_path.display());
    let params = RunParameters::from_toml(&free, std::path::Path::new("free.toml")).unwrap();
    let summary = run(&params, &out, &free_dir, &Default::default(), |_, _| {}).unwrap();

    let rho_bar = 1.0 / (4.0 / 3.0 * std::f64::consts::PI);
    let (rho0, r0) = structure(
        &sph::read(&free_dir.join(snapshot_name(0)))
            .unwrap()
            .particles,
    );
    println!("relaxed: ρ_c = {rho0:.4} (profile {:.4}), r90 = {r0:.4}; free run {} steps, energy drift {:.3e}", 5.99070 * rho_bar, summary.steps, summary.energy_drift());
    let mut worst: (f64, f64) = (0.0, 0.0);
    for k in 1..summary.snapshots {
        let snap = sph::read(&free_dir.join(snapshot_name(k))).unwrap();
        let (rho, r) = structure(&snap.particles);
        println!(
            "t = {:.1}: ρ_c = {rho:.4} ({:+.2} %), r90 = {r:.4} ({:+.2} %)",
            snap.header.t,
            100.0 * (rho / rho0 - 1.0),
            100.0 * (r / r0 - 1.0)
        );
        worst = (
            worst.0.max((rho / rho0 - 1.0).abs()),
            worst.1.max((r / r0 - 1.0).abs()),
        );
    }
    std::fs::remove_dir_all(&out).unwrap();
    assert!(
        (rho0 / (5.99070 * rho_bar) - 1.0).abs() < 0.10,
        "relaxed ρ_c = {rho0}"
    );
    assert!(worst.0 < 0.05, "central density drifted by {}", worst.0);
    assert!(worst.1 < 0.05, "r90 drifted by {}", worst.1);
    assert!(
        summary.energy_drift().abs() < 0.005,
        "energy drift {}",
        summary.energy_drift()
    );
}
