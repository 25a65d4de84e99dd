//! End-to-end tests of `starsph gravity`: each runs the real executable in its own scratch
//! folder.

mod common;

use common::Dir;
use starsph::io::sph;
use std::fs;

/// Requires exit code 1, no panic, nothing on stdout, the last stderr line `error: …`, and
/// every needle in stderr; with `-o new.txt` too, which must not appear.
fn fails_with_and_without_output(d: &Dir, args: &[&str], needles: &[&str]) {
    for with_output in [false, true] {
        let mut a = args.to_vec();
        if with_output {
            a.extend_from_slice(&["-o", "new.txt"]);
        }
        let out = d.run(&a);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(1),
            "starsph {a:?}: status {:?}\n{stderr}",
            out.status
        );
        assert!(!stderr.contains("panicked"), "panic:\n{stderr}");
        assert!(
            out.stdout.is_empty(),
            "starsph {a:?} printed to stdout on failure"
        );
        assert!(
            stderr.lines().last().unwrap_or("").starts_with("error: "),
            "{stderr}"
        );
        for n in needles {
            assert!(
                stderr.contains(n),
                "starsph {a:?}: stderr lacks {n:?}:\n{stderr}"
            );
        }
        assert!(
            !d.join("new.txt").exists(),
            "starsph {a:?} failed but wrote its output"
        );
    }
}

/// Columns of a `# a b c` table.
fn table(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .trim_start_matches('#')
        .split_whitespace()
        .map(String::from)
        .collect();
    let rows = lines
        .map(|l| {
            l.split_whitespace()
                .map(|v| v.parse::<f64>().unwrap())
                .collect()
        })
        .collect();
    (header, rows)
}

#[test]
fn gravity_writes_accelerations_and_potentials() {
    let d = Dir::new("gravity-table");
    d.ok(&["generate", "plummer", "-N", "400", "-o", "p.txt", "-q"]);
    let tree = d.ok(&["gravity", "p.txt", "-q"]);
    let (header, rows) = table(&String::from_utf8_lossy(&tree.stdout));
    assert_eq!(header, ["x", "y", "z", "m", "h", "ax", "ay", "az", "phi"]);
    assert_eq!(rows.len(), 400);
    assert!(rows
        .iter()
        .all(|r| r.len() == 9 && r.iter().all(|v| v.is_finite()) && r[8] < 0.0 && r[4] > 0.0));
    // The tree at θ = 0.5 against the direct sum, and the total momentum.
    d.ok(&[
        "gravity",
        "p.txt",
        "--solver",
        "direct",
        "-o",
        "direct.txt",
        "-q",
    ]);
    let (_, direct) = table(&fs::read_to_string(d.join("direct.txt")).unwrap());
    let mut sum = 0.0;
    let mut momentum = [0.0; 3];
    for (t, e) in rows.iter().zip(&direct) {
        let diff2: f64 = (5..8).map(|k| (t[k] - e[k]).powi(2)).sum();
        let norm2: f64 = (5..8).map(|k| e[k] * e[k]).sum();
        sum += diff2 / norm2;
        for k in 0..3 {
            momentum[k] += e[3] * e[5 + k];
        }
    }
    let rms = (sum / rows.len() as f64).sqrt();
    assert!(rms < 1e-3, "rms relative error {rms}");
    assert!(momentum.iter().all(|p| p.abs() < 1e-12), "{momentum:?}");
    // Smaller θ is closer; thread count changes nothing.
    let one = d.ok(&["gravity", "p.txt", "--theta", "0.3", "-t", "1", "-q"]);
    let two = d.ok(&["gravity", "p.txt", "--theta", "0.3", "-t", "2", "-q"]);
    assert_eq!(one.stdout, two.stdout);
    // Another neighbour number changes h, hence the softening.
    let nn = d.ok(&["gravity", "p.txt", "--nn", "32", "-q"]);
    assert_ne!(nn.stdout, tree.stdout);
    // The summary names E_pot.
    let out = d.ok(&["gravity", "p.txt", "-o", "g.txt"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("E_pot") && stderr.contains("wrote g.txt"),
        "{stderr}"
    );
}

#[test]
fn gravity_keeps_input_h_and_writes_sph() {
    let d = Dir::new("gravity-sph");
    let mut text = String::from("# x y z m h\n");
    for i in 0..60 {
        let f = i as f64;
        text.push_str(&format!(
            "{} {} {} 0.5 0.3\n",
            (f * 0.37).sin(),
            (f * 0.61).cos(),
            0.01 * f
        ));
    }
    fs::write(d.join("in.txt"), text).unwrap();
    d.ok(&["gravity", "in.txt", "-o", "out.sph", "-q"]);
    d.ok(&["gravity", "in.txt", "-o", "out.txt", "-q"]);
    let snap = sph::read(&d.join("out.sph")).unwrap();
    let (_, rows) = table(&fs::read_to_string(d.join("out.txt")).unwrap());
    assert_eq!(snap.particles.len(), 60);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[4], 0.3, "h from the input is kept");
        assert_eq!(snap.particles.smoothing_length[i], 0.3);
        assert_eq!(snap.particles.acceleration[i], [r[5], r[6], r[7]]);
        assert_eq!(snap.particles.potential[i], r[8]);
    }
    // The snapshot goes back in (h from the file) and gives the same accelerations.
    d.ok(&["gravity", "out.sph", "-o", "again.sph", "-q"]);
    let again = sph::read(&d.join("again.sph")).unwrap();
    assert_eq!(again.particles.acceleration, snap.particles.acceleration);
}

#[test]
fn gravity_rejects_bad_input() {
    let d = Dir::new("gravity-bad");
    fails_with_and_without_output(
        &d,
        &["gravity", "does-not-exist.txt"],
        &["does-not-exist.txt", "No such file or directory"],
    );
    fs::write(
        d.join("nan.txt"),
        "# x y z m h\n0 0 0 1 0.1\n1 0 0 NaN 0.1\n0 1 0 1 0.1\n",
    )
    .unwrap();
    fails_with_and_without_output(
        &d,
        &["gravity", "nan.txt"],
        &["nan.txt", "line 3", "column m", "NaN is not finite"],
    );
    fs::write(
        d.join("nanx.txt"),
        "# x y z m h\n0 0 0 1 0.1\n1 nan 0 1 0.1\n",
    )
    .unwrap();
    fails_with_and_without_output(
        &d,
        &["gravity", "nanx.txt"],
        &["nanx.txt", "line 3", "column y"],
    );
    // A snapshot can carry NaN; the gravity job names the particle and its record.
    let mut p = starsph::Particles::zeroed(10);
    for (i, x) in p.position.iter_mut().enumerate() {
        *x = [i as f64, 0.0, 0.0];
    }
    p.mass.fill(1.0);
    p.smoothing_length.fill(0.5);
    p.mass[7] = f64::NAN;
    let snap = starsph::io::SphSnapshot {
        header: Default::default(),
        particles: p,
        cooling: None,
    };
    sph::write(&d.join("nan.sph"), &snap).unwrap();
    fails_with_and_without_output(
        &d,
        &["gravity", "nan.sph"],
        &[
            "nan.sph",
            "record 9",
            "particle 7",
            "m = NaN",
            "not a finite number",
        ],
    );
    fs::write(d.join("ok.txt"), "# x y z m h\n0 0 0 1 0.1\n1 0 0 1 0.1\n").unwrap();
    fails_with_and_without_output(
        &d,
        &["gravity", "ok.txt", "--theta=-1"],
        &["theta", "opening angle"],
    );
    fails_with_and_without_output(
        &d,
        &["gravity", "ok.txt", "-G", "0"],
        &["G", "gravitational constant"],
    );
    // Without h the smoothing lengths need N_N + 1 particles.
    fs::write(d.join("few.txt"), "# x y z m\n0 0 0 1\n1 0 0 1\n").unwrap();
    fails_with_and_without_output(&d, &["gravity", "few.txt"], &["few.txt", "N_N = 48"]);
    let out = d.run(&["gravity", "ok.txt", "--solver", "fmm"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("tree, direct"));
}

#[test]
fn gravity_refuses_results_that_overflow() {
    let d = Dir::new("gravity-overflow");
    // A coordinate whose square overflows: rejected before any sum, naming the line and axis.
    d.write("far.txt", "# x y z m h\n0 0 0 1 0.1\n1e160 0 0 1 0.1\n");
    fails_with_and_without_output(
        &d,
        &["gravity", "far.txt"],
        &["far.txt", "line 3", "x = 1e160", "beyond ±1e150"],
    );
    // Finite inputs whose forces overflow (m = 10³⁰⁰ at 10⁻¹⁰⁰): an error naming the particle,
    // the field and the cause, with either solver; never NaN or inf in an output.
    d.write(
        "heavy.txt",
        "# x y z m h\n0 0 0 1e300 1e-102\n1e-100 0 0 1e300 1e-102\n",
    );
    for solver in ["tree", "direct"] {
        fails_with_and_without_output(
            &d,
            &["gravity", "heavy.txt", "--solver", solver],
            &[
                "heavy.txt",
                "line 2",
                "computed ax",
                "is not finite",
                "overflowed",
            ],
        );
    }
}

#[test]
fn gravity_solves_h_when_the_snapshot_has_none() {
    let d = Dir::new("gravity-h0");
    // The same particles with h = 0 in every row and without an h column give the same output
    // (h solved for N_N in both), and a row with h = 0 beside positive ones stays an error.
    let mut with_zero = String::from("# x y z m h\n");
    let mut without = String::from("# x y z m\n");
    for i in 0..80 {
        let f = i as f64;
        let (x, y, z) = ((f * 0.37).sin(), (f * 0.61).cos(), 0.013 * f);
        with_zero.push_str(&format!("{x} {y} {z} 0.25 0\n"));
        without.push_str(&format!("{x} {y} {z} 0.25\n"));
    }
    d.write("zero.txt", &with_zero);
    d.write("none.txt", &without);
    d.ok(&["gravity", "zero.txt", "-n", "20", "-o", "a.txt", "-q"]);
    d.ok(&["gravity", "none.txt", "-n", "20", "-o", "b.txt", "-q"]);
    let (_, a) = table(&d.read("a.txt"));
    let (_, b) = table(&d.read("b.txt"));
    assert_eq!(a.len(), 80);
    assert_eq!(a, b);
    assert!(a.iter().all(|r| r[4] > 0.0), "h solved");
    d.write(
        "mixed.txt",
        "# x y z m h\n0 0 0 1 0.1\n1 0 0 1 0\n0 1 0 1 0.1\n",
    );
    fails_with_and_without_output(
        &d,
        &["gravity", "mixed.txt"],
        &["mixed.txt", "line 3", "h = 0"],
    );
}

#[test]
fn theta_has_the_same_bounds_on_the_command_line_and_in_toml() {
    let d = Dir::new("gravity-theta");
    d.write("ok.txt", "# x y z m h\n0 0 0 1 0.1\n1 0 0 1 0.1\n");
    for (theta, good) in [
        ("0", true),
        ("1.49", true),
        ("1.5", false),
        ("-0.1", false),
        ("nan", false),
    ] {
        let out = d.run(&["gravity", "ok.txt", &format!("--theta={theta}"), "-q"]);
        assert_eq!(out.status.success(), good, "--theta {theta}");
        let toml = format!(
            "[run]\nend_time = 0.0\noutput_interval = 1.0\n[eos]\nkind = \"ideal\"\ngamma = 1.6666666666666667\n\
             [gravity]\ntheta = {}\n[initial]\nkind = \"file\"\npath = \"ok.txt\"\n",
            if theta == "nan" { "nan" } else { theta }
        );
        let toml_ok =
            starsph::params::RunParameters::from_toml(&toml, std::path::Path::new("t.toml"))
                .is_ok();
        assert_eq!(toml_ok, good, "[gravity] theta = {theta}");
        if !good {
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(
                stderr.contains("opening angle must be in [0, 1.5)"),
                "{stderr}"
            );
        }
    }
}
