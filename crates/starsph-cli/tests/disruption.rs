//! Tidal disruptions with `starsph run`: `bound.csv` splits the gas into the star's remnant, the
//! debris bound to the point mass and the unbound debris, and `debris.csv` gives dM/dE and the
//! fallback rate at the end.
//!
//! A Sun-like n = 1.5 polytrope (G = M = R = 1, 600 particles, not relaxed) passes a point mass
//! of 10⁶ (r_t = 100), starting 3 r_t out (periastron at t ≈ 3.0–3.3) and followed for 2–4
//! dynamical times after it.

mod common;

use common::Dir;

/// The parameters with penetration factor `beta`, accretion radius `accretion` and end time
/// `end` (outputs every 1).
fn params(beta: f64, accretion: f64, end: u32) -> String {
    format!(
        r#"
[run]
end_time = {end}.0
output_interval = 1.0
[sph]
neighbours = 32
[eos]
kind = "ideal"
gamma = 1.6666666666666667
[gravity]
solver = "tree"
theta = 0.5
[initial]
kind = "disruption"
beta = {beta}
start = 3.0
point_mass = {{ mass = 1.0e6, accretion_radius = {accretion} }}
star = {{ particles = 600, profile = {{ kind = "polytrope", n = 1.5 }} }}
"#
    )
}

/// The rows of a comma-separated table after its header.
fn rows(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// Runs the disruption of penetration factor `beta` to `end`; returns the last row of bound.csv
/// (t, remnant, bound, unbound), the mass the point mass gained, and the folder.
fn disrupt(name: &str, beta: f64, accretion: f64, end: u32) -> ([f64; 4], f64, Dir) {
    let d = Dir::new(name);
    d.write("p.toml", params(beta, accretion, end));
    d.ok(&["run", "p.toml", "-o", "out", "-q"]);
    let bound = d.read("out/bound.csv");
    assert_eq!(
        bound.lines().next().unwrap(),
        "t,remnant,bound_to_point_mass,unbound"
    );
    let table = rows(&bound);
    assert_eq!(table.len(), end as usize + 1, "a row per snapshot: {bound}");
    let last: Vec<f64> = table
        .last()
        .unwrap()
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
    // The first row: the whole star is the remnant.
    let first: Vec<f64> = table[0].iter().map(|s| s.parse().unwrap()).collect();
    assert!(first[1] > 0.99, "{bound}");
    let (_, pm) =
        starsph::io::sph::read_with_point_masses(&d.join(&format!("out/out000{end}.sph"))).unwrap();
    assert_eq!(pm.len(), 1);
    let accreted = pm.mass[0] - 1.0e6;
    // Mass conserved: remnant + bound + unbound + accreted = the star's mass, 1.
    let total = last[1] + last[2] + last[3] + accreted;
    assert!((total - 1.0).abs() < 1e-9, "total {total}: {bound}");
    assert_eq!(last[0], f64::from(end));
    (std::array::from_fn(|k| last[k]), accreted, d)
}

/// A deep encounter (β = 2, r_p = r_t/2) tears the star apart: essentially no remnant (< 5 %)
/// and about half the mass bound to the point mass (0.5 ± 0.1: the debris's energies spread
/// symmetrically about ε = 0 to first order in R/r_p, Rees 1988, Nature 333, 523; 600
/// particles resolve the split to a few per cent, and the remnant's residue and the star's
/// own binding energy tilt it by a few per cent more). Measured 2 dynamical times after the
/// periastron (t = 5): later, at this resolution, the self-gravity of the densest part of the
/// stream gathers a clump that the classification counts as a remnant (≈ 0.2 at t = 6–7).
/// debris.csv holds half of its bins on each side of ε = 0, the bound ones with finite return
/// times and a fallback rate, and its masses add up to the debris mass.
#[test]
fn a_deep_encounter_leaves_no_remnant_and_half_the_mass_bound() {
    let (last, accreted, d) = disrupt("tde-deep", 2.0, 2.0, 5);
    let [_, remnant, bound, unbound] = last;
    assert!(remnant < 0.05, "remnant {remnant}");
    assert!((bound - 0.5).abs() < 0.1, "bound {bound}");
    assert!((unbound - 0.5).abs() < 0.1, "unbound {unbound}");
    assert!(accreted >= 0.0);
    let debris = d.read("out/debris.csv");
    assert_eq!(
        debris.lines().next().unwrap(),
        "side,e_low,e_high,mass,dm_de,t_start,t_end,fallback_rate"
    );
    let table = rows(&debris);
    assert_eq!(table.len(), 40);
    let value = |r: &Vec<String>, k: usize| r[k].parse::<f64>().unwrap();
    let (mut mb, mut mu, mut peak) = (0.0, 0.0, 0.0f64);
    for (k, r) in table.iter().enumerate() {
        let (lo, hi, m) = (value(r, 1), value(r, 2), value(r, 3));
        assert!(lo < hi);
        assert!((value(r, 4) - m / (hi - lo)).abs() <= 1e-12 * value(r, 4).abs());
        if k < 20 {
            assert_eq!(r[0], "bound");
            assert!(hi <= 0.0);
            mb += m;
            assert!(value(r, 5).is_finite(), "{debris}");
            peak = peak.max(value(r, 7));
        } else {
            assert_eq!(r[0], "unbound");
            assert!(lo >= 0.0);
            assert_eq!(r[5], "inf");
            assert_eq!(value(r, 7), 0.0);
            mu += m;
        }
    }
    assert!((mb - bound).abs() < 1e-12 && (mu - unbound).abs() < 1e-12);
    assert!(peak > 0.0);
}

/// A gentle encounter (β = 0.5, r_p = 2 r_t) only raises tides: most of the mass (> 80 %)
/// stays in the remnant.
#[test]
fn a_gentle_encounter_leaves_most_mass_in_the_remnant() {
    let (last, _, _) = disrupt("tde-gentle", 0.5, 0.0, 7);
    let [_, remnant, bound, unbound] = last;
    assert!(
        remnant > 0.8,
        "remnant {remnant} bound {bound} unbound {unbound}"
    );
}
