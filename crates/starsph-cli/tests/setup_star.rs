//! End-to-end tests of `starsph setup star`: each runs the real executable in its own scratch
//! folder and checks the snapshot it writes, its messages and exit codes, and that a failed set-up
//! leaves no output file.

mod common;

use common::Dir;
use starsph::io::sph;
use starsph::math::{norm, norm2};
use std::fs;
use std::path::{Path, PathBuf};

/// Runs `setup star ARGS -o OUT` for a new .sph and a new text output; both must fail with exit
/// code `code`, stderr naming every needle, and neither output may appear.
fn setup_star_fails(d: &Dir, args: &[&str], code: i32, needles: &[&str]) {
    for out_name in ["new.sph", "new.txt"] {
        let mut a = vec!["setup", "star"];
        a.extend_from_slice(args);
        a.extend_from_slice(&["-o", out_name]);
        let out = d.run(&a);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "starsph {a:?}:\n{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        for n in needles {
            assert!(
                stderr.contains(n),
                "starsph {a:?}: stderr lacks {n:?}:\n{stderr}"
            );
        }
        assert!(
            !d.join(out_name).exists(),
            "starsph {a:?} failed but wrote {out_name}"
        );
    }
    let leftovers: Vec<String> = d
        .entries()
        .into_iter()
        .filter(|n| n.contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

fn mesa_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../starsph/tests/data/polytrope_n3.data")
}

#[test]
fn polytrope_to_sph_snapshot() {
    let d = Dir::new("poly-sph");
    let out = d.ok(&[
        "setup",
        "star",
        "--polytrope",
        "1.5",
        "-N",
        "3000",
        "--mass",
        "2",
        "--radius",
        "0.5",
        "--nn",
        "40",
        "-o",
        "star.sph",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("particles (asked 3000)") && stderr.contains("wrote star.sph"),
        "{stderr}"
    );
    let snap = sph::read(&d.join("star.sph")).unwrap();
    let p = &snap.particles;
    assert!(p.len().abs_diff(3000) < 30, "N = {}", p.len());
    assert_eq!(snap.header.nnopt, 40);
    assert!((p.mass.iter().sum::<f64>() - 2.0).abs() < 1e-12);
    assert!(
        p.mass.iter().all(|&m| m == p.mass[0]),
        "stretch mode: equal masses"
    );
    assert!(p.smoothing_length.iter().all(|&h| h > 0.0) && p.density.iter().all(|&r| r > 0.0));
    assert!(p.internal_energy.iter().all(|&u| u > 0.0) && p.star.iter().all(|&s| s == 1));
    let r_max = p.position.iter().map(norm).fold(0.0, f64::max);
    assert!(r_max < 0.5 && r_max > 0.4, "r_max = {r_max}");
}

#[test]
fn equal_spacing_to_text_and_quiet() {
    let d = Dir::new("poly-text");
    let out = d.ok(&[
        "-q",
        "setup",
        "star",
        "--polytrope",
        "3",
        "-N",
        "2000",
        "--mode",
        "equal-spacing",
        "--gamma",
        "1.4",
        "-o",
        "star.txt",
    ]);
    assert!(
        out.stderr.is_empty() && out.stdout.is_empty(),
        "-q printed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = fs::read_to_string(d.join("star.txt")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("# x y z m h rho u"));
    let masses: Vec<f64> = lines
        .map(|l| l.split_whitespace().nth(3).unwrap().parse().unwrap())
        .collect();
    assert!((masses.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let (min, max) = masses
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &m| (a.min(m), b.max(m)));
    assert!(max / min > 100.0, "masses ∝ ρ: {min} .. {max}");
}

#[test]
fn mesa_and_table_profiles() {
    let d = Dir::new("files");
    let mesa = mesa_fixture();
    let out = d.ok(&[
        "setup",
        "star",
        "--mesa",
        mesa.to_str().unwrap(),
        "-N",
        "2000",
        "--mass",
        "1.5",
        "-v",
        "-o",
        "mesa.sph",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("MESA profile"));
    let p = sph::read(&d.join("mesa.sph")).unwrap().particles;
    assert!((p.mass.iter().sum::<f64>() - 1.5).abs() < 1e-12);

    // r rho P of a uniform-ish star, no mass column (integrated).
    let mut table = String::from("# r rho P\n");
    for k in 0..=50 {
        let r = k as f64 / 50.0;
        table.push_str(&format!(
            "{r} {} {}\n",
            1.0 - 0.5 * r * r,
            0.1 * (1.0 - r * r)
        ));
    }
    fs::write(d.join("profile.txt"), table).unwrap();
    d.ok(&[
        "setup",
        "star",
        "--table",
        "profile.txt",
        "-N",
        "1500",
        "-o",
        "table.sph",
    ]);
    let p = sph::read(&d.join("table.sph")).unwrap().particles;
    let mass = 4.0 * std::f64::consts::PI * (1.0 / 3.0 - 0.5 / 5.0);
    assert!(
        (p.mass.iter().sum::<f64>() / mass - 1.0).abs() < 1e-3,
        "{}",
        p.mass.iter().sum::<f64>()
    );
}

#[test]
fn bad_requests_fail_without_output() {
    let d = Dir::new("bad");
    setup_star_fails(&d, &["--polytrope", "5"], 1, &["profile.n", "0 < n < 5"]);
    setup_star_fails(&d, &["--polytrope", "7.5"], 1, &["profile.n"]);
    setup_star_fails(&d, &["--polytrope", "1", "--gamma", "1"], 1, &["gamma"]);
    setup_star_fails(&d, &["--polytrope", "1", "--mass", "-1"], 1, &["mass"]);
    setup_star_fails(&d, &["--polytrope", "1", "-N", "0"], 1, &["particles"]);
    setup_star_fails(
        &d,
        &["--polytrope", "1", "-N", "100", "--nn", "200"],
        1,
        &["neighbours"],
    );
    fs::write(d.join("bad.txt"), "# r rho P\n0 1 1\n0.5 -0.5 0.5\n1 0 0\n").unwrap();
    setup_star_fails(
        &d,
        &["--table", "bad.txt"],
        1,
        &["bad.txt", "line 3", "rho"],
    );
    fs::write(
        d.join("cut.data"),
        fs::read_to_string(mesa_fixture())
            .unwrap()
            .lines()
            .take(5)
            .collect::<Vec<_>>()
            .join("\n"),
    )
    .unwrap();
    setup_star_fails(&d, &["--mesa", "cut.data"], 1, &["cut.data", "cut short"]);
    setup_star_fails(&d, &["--table", "missing.txt"], 1, &["missing.txt"]);
    // clap: no profile, or two of them.
    setup_star_fails(&d, &[], 2, &["--polytrope"]);
    setup_star_fails(
        &d,
        &["--polytrope", "1", "--table", "x.txt"],
        2,
        &["cannot be used with"],
    );
    setup_star_fails(&d, &["--polytrope", "1", "--mode", "grid"], 2, &["stretch"]);
}

#[test]
fn help_lists_the_options() {
    let d = Dir::new("help");
    let out = d.ok(&["setup", "star", "--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for opt in [
        "--polytrope",
        "--table",
        "--mesa",
        "--mass",
        "--radius",
        "--particles",
        "--mode",
        "--gamma",
        "--nn",
        "--output",
    ] {
        assert!(text.contains(opt), "--help lacks {opt}:\n{text}");
    }
}

#[test]
fn setup_collision_places_two_stars_on_the_orbit_and_refuses_an_overlap() {
    let d = Dir::new("collision");
    d.ok(&[
        "setup",
        "star",
        "--polytrope",
        "1.5",
        "-N",
        "300",
        "-o",
        "a.sph",
        "-q",
    ]);
    d.ok(&[
        "setup",
        "star",
        "--polytrope",
        "3",
        "--mass",
        "0.5",
        "--radius",
        "0.6",
        "-N",
        "200",
        "-o",
        "b.sph",
        "-q",
    ]);
    d.ok(&[
        "setup",
        "collision",
        "a.sph",
        "b.sph",
        "--periastron",
        "0.4",
        "--separation",
        "4",
        "-o",
        "pair.sph",
        "-q",
    ]);
    let (a, b) = (
        sph::read(&d.join("a.sph")).unwrap().particles,
        sph::read(&d.join("b.sph")).unwrap().particles,
    );
    let pair = sph::read(&d.join("pair.sph")).unwrap().particles;
    assert_eq!(pair.len(), a.len() + b.len());
    let (m1, m2): (f64, f64) = (a.mass.iter().sum(), b.mass.iter().sum());
    let centre = |range: std::ops::Range<usize>, m: f64| -> ([f64; 3], [f64; 3]) {
        let mut x = [0.0; 3];
        let mut v = [0.0; 3];
        for i in range {
            for k in 0..3 {
                x[k] += pair.mass[i] * pair.position[i][k] / m;
                v[k] += pair.mass[i] * pair.velocity[i][k] / m;
            }
        }
        (x, v)
    };
    let (x1, v1) = centre(0..a.len(), m1);
    let (x2, v2) = centre(a.len()..pair.len(), m2);
    // Centre of mass at rest at the origin; separation 4; the relative orbit parabolic with
    // periastron 0.4: E = ½v² − GM/r = 0 and L = √(2 G M r_p) (Murray & Dermott eqs. 2.26–2.27).
    let (rx, rv): ([f64; 3], [f64; 3]) = (
        std::array::from_fn(|k| x2[k] - x1[k]),
        std::array::from_fn(|k| v2[k] - v1[k]),
    );
    for k in 0..3 {
        assert!((m1 * x1[k] + m2 * x2[k]).abs() < 1e-12 && (m1 * v1[k] + m2 * v2[k]).abs() < 1e-12);
    }
    let r = norm(&rx);
    let v2_rel = norm2(&rv);
    let l = rx[0] * rv[1] - rx[1] * rv[0];
    assert!((r - 4.0).abs() < 1e-12);
    assert!((0.5 * v2_rel - (m1 + m2) / r).abs() < 1e-12);
    assert!((l - (2.0 * (m1 + m2) * 0.4f64).sqrt()).abs() < 1e-12);
    assert!(
        pair.star[..a.len()].iter().all(|&s| s == 1)
            && pair.star[a.len()..].iter().all(|&s| s == 2)
    );

    // Overlapping at the start (R₁ + R₂ = 1.6 > 1.2), a missing star, a NaN: exit ≠ 0, nothing written.
    for (args, needle) in [
        (
            vec![
                "a.sph",
                "b.sph",
                "--periastron",
                "0.4",
                "--separation",
                "1.2",
            ],
            "--separation",
        ),
        (
            vec!["a.sph", "missing.sph", "--periastron", "0.4"],
            "missing.sph",
        ),
        (vec!["a.sph", "b.sph", "--periastron", "NaN"], "periastron"),
        (vec!["a.sph", "b.sph", "--circular"], "--separation"),
    ] {
        let mut full = vec!["setup", "collision"];
        full.extend(&args);
        full.extend(["-o", "bad.sph"]);
        let out = d.run(&full);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{full:?} succeeded");
        assert!(stderr.contains(needle), "{full:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!d.join("bad.sph").exists());
    }
}

/// `setup binary`: two stars relaxed in corotation at a = 4 and set turning: their centres of
/// mass on the x axis at ∓2 (held there to round-off, 1e-12), the velocities a rigid rotation
/// (v_z = 0, L_z = I Ω to round-off, no net momentum) at an Ω within 1 % of Kepler's
/// √(G M/a³) (the stars' tidal distortion raises it by ~10⁻³ at a = 4 R); then `kind = "file"`
/// runs the snapshot. Bad flags: exit ≠ 0 naming the flag, nothing written.
#[test]
fn setup_binary_turns_two_stars_in_corotation() {
    let d = Dir::new("binary");
    d.ok(&[
        "setup",
        "star",
        "--polytrope",
        "1.5",
        "-N",
        "300",
        "--nn",
        "32",
        "-o",
        "a.sph",
        "-q",
    ]);
    d.ok(&[
        "setup",
        "binary",
        "a.sph",
        "a.sph",
        "--separation",
        "4",
        "--orbits",
        "0.02",
        "--nn",
        "32",
        "-o",
        "pair.sph",
        "-q",
    ]);
    let a = sph::read(&d.join("a.sph")).unwrap().particles;
    let pair = sph::read(&d.join("pair.sph")).unwrap().particles;
    assert_eq!(pair.len(), 2 * a.len());
    let m: f64 = pair.mass.iter().sum();
    let (mut x1, mut x2, mut p, mut l, mut inertia) = ([0.0; 3], [0.0; 3], [0.0; 3], 0.0, 0.0);
    for i in 0..pair.len() {
        let (x, v, mi) = (pair.position[i], pair.velocity[i], pair.mass[i]);
        let c = if pair.star[i] == 1 { &mut x1 } else { &mut x2 };
        for k in 0..3 {
            c[k] += 2.0 * mi * x[k] / m;
            p[k] += mi * v[k];
        }
        assert_eq!(v[2], 0.0);
        l += mi * (x[0] * v[1] - x[1] * v[0]);
        inertia += mi * (x[0] * x[0] + x[1] * x[1]);
    }
    for (c, want) in [(x1, -2.0), (x2, 2.0)] {
        assert!(
            (c[0] - want).abs() < 1e-12 && c[1].abs() < 1e-12 && c[2].abs() < 1e-12,
            "{c:?}"
        );
    }
    assert!(p.iter().all(|q| q.abs() < 1e-12), "{p:?}");
    let omega = l / inertia;
    let kepler = (m / 64.0f64).sqrt();
    assert!(
        (omega / kepler - 1.0).abs() < 0.01,
        "Ω = {omega}, Kepler {kepler}"
    );
    d.write(
        "orbit.toml",
        "[run]\nend_time = 0.2\noutput_interval = 0.1\n[sph]\nneighbours = 32\n[eos]\nkind = \"ideal\"\ngamma = 1.6666666666666667\n[gravity]\nsolver = \"tree\"\n[initial]\nkind = \"file\"\npath = \"pair.sph\"\n",
    );
    d.ok(&["run", "orbit.toml", "-o", "out", "-q"]);
    assert!(d.join("out/out0002.sph").exists());

    for (args, needle) in [
        (
            vec!["a.sph", "a.sph", "--separation", "1.5"],
            "--separation",
        ),
        (
            vec!["a.sph", "a.sph", "--separation", "NaN"],
            "--separation",
        ),
        (
            vec!["a.sph", "a.sph", "--separation", "4", "--orbits", "-1"],
            "--orbits",
        ),
        (
            vec!["a.sph", "a.sph", "--separation", "4", "--gamma", "1"],
            "--gamma",
        ),
        (
            vec!["a.sph", "missing.sph", "--separation", "4"],
            "missing.sph",
        ),
        (vec!["a.sph", "a.sph"], "--separation"),
    ] {
        let mut full = vec!["setup", "binary"];
        full.extend(&args);
        full.extend(["-o", "bad.sph"]);
        let out = d.run(&full);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{full:?} succeeded");
        assert!(stderr.contains(needle), "{full:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!d.join("bad.sph").exists());
    }
}

/// `setup giant` writes a profile that `setup star --table` reads; `--core-mass` puts the core's
/// point mass last (u = 0, ρ = 0, h = ε, the header's hco); `setup disruption` puts the star on a
/// parabolic orbit about a point mass written after the gas. Bad values name their flag and
/// leave no file.
#[test]
fn softened_core_giant_and_disruption() {
    let d = Dir::new("core");
    d.ok(&["setup", "giant", "-o", "giant.txt", "-q"]);
    let out = d.ok(&[
        "setup",
        "star",
        "--table",
        "giant.txt",
        "--core-mass",
        "0.3",
        "-N",
        "400",
        "--nn",
        "32",
        "-o",
        "giant.sph",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("softened core: M_c = 0.3"), "{stderr}");
    let snap = sph::read(&d.join("giant.sph")).unwrap();
    let p = &snap.particles;
    let last = p.len() - 1;
    assert_eq!(p.mass[last], 0.3);
    assert_eq!((p.internal_energy[last], p.density[last]), (0.0, 0.0));
    assert_eq!(snap.header.hco, p.smoothing_length[last]);
    assert!(p.smoothing_length[last] > 0.0 && p.position[last] == [0.0; 3]);
    assert!(p.density[..last].iter().all(|&r| r > 0.0));
    assert!((p.mass.iter().sum::<f64>() - 1.5).abs() < 1e-10);
    for args in [
        vec!["--table", "giant.txt", "--core-radius", "40"],
        vec!["--table", "giant.txt", "--core-mass", "2"],
    ] {
        let flag = args[2];
        setup_star_fails(&d, &args, 1, &[flag]);
    }
    setup_star_fails(
        &d,
        &[
            "--polytrope",
            "3",
            "--core-mass",
            "0.1",
            "--core-radius",
            "0.1",
        ],
        2,
        &["cannot be used with"],
    );

    d.ok(&[
        "setup",
        "disruption",
        "giant.sph",
        "--mass",
        "1000",
        "--beta",
        "2",
        "-o",
        "tde.txt",
        "-q",
    ]);
    let tde = starsph::io::read_input(&d.join("tde.txt"))
        .unwrap()
        .particles;
    assert_eq!(tde.len(), p.len() + 1);
    let (hole, core) = (tde.len() - 2, tde.len() - 1);
    assert_eq!((tde.mass[hole], tde.mass[core]), (1000.0, 0.3));
    assert_eq!(tde.internal_energy[hole], 0.0);
    // The centre of mass of the system at rest at the origin.
    let m: f64 = tde.mass.iter().sum();
    for k in 0..3 {
        let x: f64 = (0..tde.len())
            .map(|i| tde.mass[i] * tde.position[i][k])
            .sum();
        let v: f64 = (0..tde.len())
            .map(|i| tde.mass[i] * tde.velocity[i][k])
            .sum();
        assert!(x.abs() < 1e-9 * m && v.abs() < 1e-9 * m, "{x} {v}");
    }
    for (flag, value) in [("--beta", "0"), ("--mass", "-5"), ("--start", "0.5")] {
        let mut a = vec![
            "setup",
            "disruption",
            "giant.sph",
            "--mass",
            "1000",
            "--beta",
            "2",
        ];
        if flag == "--start" {
            a.extend_from_slice(&[flag, value]);
        } else {
            let i = a.iter().position(|x| *x == flag).unwrap();
            a[i + 1] = value;
        }
        a.extend_from_slice(&["-o", "bad.sph"]);
        let out = d.run(&a);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{a:?}: {stderr}");
        assert!(stderr.contains(flag), "{a:?}: {stderr}");
        assert!(!d.join("bad.sph").exists());
    }
}
