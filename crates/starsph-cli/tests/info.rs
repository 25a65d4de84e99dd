//! End-to-end tests of `starsph info`: the header, counts, mass, energies, ranges, centre of mass
//! and stars of a snapshot with known values, as text and as JSON; a text table; and the refusal
//! of truncated and missing files.

mod common;

use common::{small_table, stdout, Dir};
use starsph::io::{sph, SphHeader, SphSnapshot};
use starsph::Particles;

/// Ten particles with known sums: m_i = i + 1 (total 55), x_i = i (centre of mass x = 330/55 = 6),
/// v = (1, 0, 0) (kinetic ½ Σ m = 27.5), u = 2 (internal 110), grpot = −1 (potential −27.5),
/// h_i = i + 1 (median 5.5), ρ = 3; star 1 the first four (mass 10), star 2 the rest (mass 45).
fn known_snapshot(d: &Dir, name: &str) {
    let n = 10;
    let mut p = Particles::zeroed(n);
    for i in 0..n {
        p.position[i] = [i as f64, 0.0, -(i as f64) * 0.5];
        p.velocity[i] = [1.0, 0.0, 0.0];
        p.mass[i] = (i + 1) as f64;
        p.smoothing_length[i] = (i + 1) as f64;
        p.density[i] = 3.0;
        p.internal_energy[i] = 2.0;
        p.potential[i] = -1.0;
        p.star[i] = if i < 4 { 1 } else { 2 };
    }
    let header = SphHeader {
        nnopt: 99,
        t: 12.5,
        nout: 7,
        nit: 1234,
        ..SphHeader::default()
    };
    let snap = SphSnapshot {
        header,
        particles: p,
        cooling: None,
    };
    sph::write(&d.join(name), &snap).unwrap();
}

/// The text after `key` on the line that starts with it.
fn field<'a>(report: &'a str, key: &str) -> &'a str {
    report
        .lines()
        .find(|l| l.starts_with(key) && l[key.len()..].starts_with(' '))
        .map(|l| l[key.len()..].trim())
        .unwrap_or_else(|| panic!("no line `{key}` in:\n{report}"))
}

#[test]
fn known_snapshot_as_text() {
    let d = Dir::new("info-text");
    known_snapshot(&d, "known.sph");
    let r = stdout(&d.ok(&["info", "known.sph"]));
    assert_eq!(field(&r, "particles"), "10");
    assert_eq!(field(&r, "total mass"), "55");
    assert_eq!(field(&r, "time"), "t = 12.5");
    assert!(r.contains("ntot = 10, nnopt = 99"), "{r}");
    assert!(r.contains("nout = 7, nit = 1234"), "{r}");
    assert!(field(&r, "kinetic energy").starts_with("27.5 "), "{r}");
    assert!(field(&r, "internal energy").starts_with("110 "), "{r}");
    let pot = field(&r, "potential energy");
    assert!(pot.starts_with("-27.5 ") && pot.contains("grpot"), "{r}");
    assert_eq!(field(&r, "x"), "min 0  max 9");
    assert_eq!(field(&r, "z"), "min -4.5  max -0");
    assert_eq!(field(&r, "h"), "min 1  median 5.5  max 10");
    assert_eq!(field(&r, "rho"), "min 3  median 3  max 3");
    // Centre of mass: x = Σ (i+1) i / 55 = 6, z = −3.
    assert_eq!(field(&r, "centre of mass"), "6 0 -3");
    assert_eq!(field(&r, "stars"), "2");
    assert_eq!(field(&r, "  cc = 1"), "4 particles, mass 10");
    assert_eq!(field(&r, "  cc = 2"), "6 particles, mass 45");
}

#[test]
fn known_snapshot_as_json() {
    let d = Dir::new("info-json");
    known_snapshot(&d, "known.sph");
    let j = stdout(&d.ok(&["info", "known.sph", "--json"]));
    let j = j.trim();
    assert!(j.starts_with('{') && j.ends_with('}'), "{j}");
    for needle in [
        "\"file\": \"known.sph\"",
        "\"ntot\": 10",
        "\"nnopt\": 99",
        "\"t\": 12.5",
        "\"tjumpahead\": 1e30",
        "\"particles\": 10",
        "\"total_mass\": 55",
        "\"kinetic_energy\": 27.5",
        "\"internal_energy\": 110",
        "\"potential_energy\": -27.5",
        "\"potential_energy_from\": \"half the sum of m grpot",
        "\"x\": [0, 9]",
        "\"h\": {\"min\": 1, \"median\": 5.5, \"max\": 10}",
        "\"centre_of_mass\": [6, 0, -3]",
        "\"stars\": [{\"cc\": 1, \"particles\": 4, \"mass\": 10}, {\"cc\": 2, \"particles\": 6, \"mass\": 45}]",
    ] {
        assert!(j.contains(needle), "JSON lacks {needle}:\n{j}");
    }
    // Balanced brackets outside strings, and no NaN or inf tokens.
    let (mut depth, mut in_string, mut escaped) = (0i32, false, false);
    for c in j.chars() {
        match (in_string, c) {
            (true, '\\') if !escaped => {
                escaped = true;
                continue;
            }
            (true, '"') if !escaped => in_string = false,
            (false, '"') => in_string = true,
            (false, '{' | '[') => depth += 1,
            (false, '}' | ']') => depth -= 1,
            _ => {}
        }
        escaped = false;
        assert!(depth >= 0);
    }
    assert_eq!(depth, 0);
    assert!(!j.contains("NaN") && !j.contains("inf"), "{j}");
}

#[test]
fn text_table_reports_only_its_columns() {
    let d = Dir::new("info-table");
    d.write("t.txt", small_table(25, Some(0.5)));
    let r = stdout(&d.ok(&["info", "t.txt"]));
    assert_eq!(field(&r, "particles"), "25");
    assert_eq!(field(&r, "total mass"), "25");
    assert_eq!(field(&r, "columns"), "x y z m h");
    assert_eq!(field(&r, "h"), "min 0.5  median 0.5  max 0.5");
    for absent in [
        "rho",
        "kinetic energy",
        "internal energy",
        "potential energy",
        "stars",
        "header",
    ] {
        assert!(
            !r.lines().any(|l| l.starts_with(absent)),
            "a text table without it reports {absent}:\n{r}"
        );
    }
    let j = stdout(&d.ok(&["info", "t.txt", "--json"]));
    assert!(
        j.contains("\"particles\": 25")
            && j.contains("\"columns\": [\"x\", \"y\", \"z\", \"m\", \"h\"]"),
        "{j}"
    );
    assert!(!j.contains("potential") && !j.contains("stars"), "{j}");
}

#[test]
fn truncated_and_missing_files_are_refused() {
    let d = Dir::new("info-bad");
    known_snapshot(&d, "known.sph");
    let bytes = std::fs::read(d.join("known.sph")).unwrap();
    d.write("cut.sph", &bytes[..bytes.len() - 17]);
    d.fails(&["info", "cut.sph"], 1, &["cut.sph"]);
    d.fails(&["info", "cut.sph", "--json"], 1, &["cut.sph"]);
    d.write("header-only.sph", &bytes[..200]);
    d.fails(&["info", "header-only.sph"], 1, &["header-only.sph"]);
    d.fails(&["info", "missing.sph"], 1, &["missing.sph"]);
    d.fails(&["info", "missing.txt"], 1, &["missing.txt"]);
}

#[test]
fn temperature_and_mu_ranges_of_a_snapshot() {
    use starsph::eos::GasRadiation;
    // Four gas particles at ρ = 1 with T = 10⁶, 10⁷, 3·10⁷, 10⁸ K and μ = 0.6, 0.62, 0.62, 1.3
    // (u from the ideal gas + radiation), and a point mass (u = 0) that is left out.
    let d = Dir::new("info-temperature");
    let temperatures = [1e6, 1e7, 3e7, 1e8];
    let mus = [0.6, 0.62, 0.62, 1.3];
    let mut p = Particles::zeroed(5);
    for i in 0..5 {
        p.position[i] = [i as f64, 0.0, 0.0];
        p.mass[i] = 1.0;
        p.smoothing_length[i] = 1.0;
        p.density[i] = 1.0;
    }
    for i in 0..4 {
        p.internal_energy[i] = GasRadiation::pressure_and_energy(1.0, temperatures[i], mus[i]).1;
        p.mean_molecular_weight[i] = mus[i];
    }
    p.mean_molecular_weight[4] = 0.62;
    let snap = SphSnapshot {
        header: SphHeader::default(),
        particles: p,
        cooling: None,
    };
    sph::write(&d.join("t.sph"), &snap).unwrap();
    let r = stdout(&d.ok(&["info", "t.sph"]));
    assert_eq!(field(&r, "mu"), "min 0.6  median 0.62  max 1.3");
    let t = field(&r, "temperature");
    let words: Vec<&str> = t.split_whitespace().collect();
    // The printed value is the solve's T, which reproduces the input to ~1e-15 (1e-12 margin).
    let value = |name: &str| -> f64 {
        let k = words.iter().position(|w| *w == name).unwrap();
        words[k + 1].parse().unwrap()
    };
    for (name, expected) in [("min", 1e6), ("median", 2e7), ("max", 1e8)] {
        let got = value(name);
        assert!(
            (got - expected).abs() <= 1e-12 * expected,
            "{name}: {got} in {t}"
        );
    }
    assert!(t.contains("4 particles"), "{t}");
    let j = stdout(&d.ok(&["info", "t.sph", "--json"]));
    assert!(
        j.contains("\"mu\": {\"min\": 0.6, \"median\": 0.62, \"max\": 1.3}"),
        "{j}"
    );
    assert!(
        j.contains("\"temperature\": {\"min\": ")
            && j.contains("\"particles\": 4, \"unit\": \"K\""),
        "{j}"
    );
    // The snapshot of `known_snapshot` has μ = 0 everywhere: no temperature.
    known_snapshot(&d, "known.sph");
    let r = stdout(&d.ok(&["info", "known.sph"]));
    assert!(field(&r, "temperature").starts_with("none"), "{r}");
    assert_eq!(field(&r, "mu"), "min 0  median 0  max 0");
}
