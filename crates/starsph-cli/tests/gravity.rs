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
