//! End-to-end test of `starsph run`: a small periodic run and the refused parameter files.

mod common;

use common::Dir;

/// A small periodic lattice run: 2 outputs, then the bad-parameter cases of `starsph run`, each an
/// error naming the key, exit 1, and no output folder created.
#[test]
fn run_small_lattice_and_bad_parameters() {
    let d = Dir::new("run");
    let good = common::LATTICE_RUN;
    d.write("good.toml", good);
    d.ok(&["run", "good.toml", "-o", "out", "-q"]);
    for f in [
        "out/out0000.sph",
        "out/out0001.sph",
        "out/out0002.sph",
        "out/energy.csv",
    ] {
        assert!(d.exists(f), "{f} missing");
    }
    let csv = d.read("out/energy.csv");
    assert!(
        csv.starts_with("step,t,dt,ekin,eint,epot,etot,px,py,pz,lx,ly,lz\n"),
        "{csv}"
    );
    let snap = starsph::io::sph::read(&d.join("out/out0002.sph")).unwrap();
    assert!(
        (snap.header.t - 0.02).abs() < 1e-12 && snap.header.nnopt == 32 && snap.header.nout == 2
    );

    for (name, from, to, needle) in [
        (
            "unknown-key.toml",
            "gamma = 1.4",
            "gamma = 1.4\ngama = 2",
            "gama",
        ),
        (
            "wrong-type.toml",
            "end_time = 0.02",
            "end_time = \"soon\"",
            "line 3",
        ),
        (
            "negative-end.toml",
            "end_time = 0.02",
            "end_time = -1.0",
            "run.end_time",
        ),
        ("gamma.toml", "gamma = 1.4", "gamma = 1.0", "eos.gamma"),
        (
            "u.toml",
            "internal_energy = 1.0",
            "internal_energy = -1.0",
            "initial.internal_energy",
        ),
        (
            "thin.toml",
            "hi = [1.0, 1.0, 1.0]",
            "hi = [1.0, 1.0, 0.1]",
            "parameter box: the shortest periodic edge",
        ),
        (
            "few.toml",
            "particles = 500",
            "particles = 20",
            "needs at least 33 particles",
        ),
    ] {
        d.write(name, good.replace(from, to));
        let out_dir = format!("out-{name}");
        d.fails(&["run", name, "-o", &out_dir], 1, &[needle]);
        assert!(
            !d.exists(&out_dir),
            "{name}: the failed run created {out_dir}"
        );
    }
    d.fails(&["run", "missing.toml"], 1, &["missing.toml"]);
}

/// A short self-gravitating run of two stars (the collision set-up with 300 particles per star,
/// no relaxation, to t = 0.2): bound.csv, remnants.csv and events.csv, with one row per snapshot,
/// the whole mass accounted for, the cores where the set-up put the stars (3 apart) and not merged.
#[test]
fn run_collision_writes_the_remnant_tables() {
    let d = Dir::new("run-remnants");
    d.write(
        "pair.toml",
        r#"
[run]
end_time = 0.2
output_interval = 0.1

[sph]
neighbours = 32

[eos]
kind = "ideal"
gamma = 1.6666666666666667

[gravity]
solver = "tree"
theta = 0.5

[initial]
kind = "collision"
star = { profile = { kind = "polytrope", n = 1.5 }, particles = 300 }
relax_time = 0.0
periastron = 0.25
separation = 3.0
"#,
    );
    d.ok(&["run", "pair.toml", "-o", "out", "-q"]);
    let bound = d.read("out/bound.csv");
    let remnants = d.read("out/remnants.csv");
    let events = d.read("out/events.csv");
    assert_eq!(bound.lines().count(), 1 + 3, "{bound}");
    assert!(
        bound.starts_with("t,bound_star1,bound_star2,ejected\n"),
        "{bound}"
    );
    let header: Vec<&str> = remnants.lines().next().unwrap().split(',').collect();
    let mut expected = vec!["t".to_string()];
    for id in [1, 2] {
        for c in [
            "m", "x", "y", "z", "vx", "vy", "vz", "rcore", "lx", "ly", "lz",
        ] {
            expected.push(format!("{c}_{id}"));
        }
    }
    expected.push("separation_1_2".into());
    expected.push("merged_1_2".into());
    assert_eq!(header, expected);
    let rows: Vec<Vec<f64>> = remnants
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let bound_rows: Vec<Vec<f64>> = bound
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 3);
    for (r, b) in rows.iter().zip(&bound_rows) {
        assert_eq!(r.len(), header.len());
        assert_eq!((r[0], r[1], r[12]), (b[0], b[1], b[2]), "same t and masses");
        // Two stars of mass 1: remnants plus ejecta hold it all.
        assert!((b[1] + b[2] + b[3] - 2.0).abs() < 1e-9, "{b:?}");
        // The cores start 3 apart and close at under 2 per unit time; the core of an n = 1.5
        // polytrope's densest tenth has a half-mass radius well inside R = 1.
        let sep = r[23];
        assert!(sep > 2.5 && sep < 3.0 + 1e-2, "{r:?}");
        assert!(
            r[8] > 0.0 && r[8] < 0.5 && r[19] > 0.0 && r[19] < 0.5,
            "{r:?}"
        );
        assert_eq!(r[24], 0.0, "not merged");
    }
    assert!((rows[0][23] - 3.0).abs() < 1e-2, "{:?}", rows[0]);
    assert!(rows[2][23] < rows[0][23], "falling together: {rows:?}");
    assert_eq!(events, "event,t,star_a,star_b,separation\n");
    d.assert_no_temp_files();
}

#[test]
fn run_names_the_file_and_place_of_a_bad_particle() {
    let d = Dir::new("run-bad-particle");
    let params = |path: &str| {
        format!(
            "[run]\nend_time = 0.01\noutput_interval = 0.01\n[sph]\nneighbours = 8\n\
             [eos]\nkind = \"ideal\"\ngamma = 1.4\n[initial]\nkind = \"file\"\npath = \"{path}\"\n"
        )
    };
    // u < 0 for particle 4, on the table's line 6: named by file, line, particle and field.
    let mut bad = String::from("# x y z m u\n");
    for i in 0..30 {
        let f = i as f64;
        let u = if i == 4 { -2.0 } else { 1.0 };
        bad.push_str(&format!(
            "{} {} {} 1 {u}\n",
            (f * 0.37).sin(),
            (f * 0.61).cos(),
            0.05 * f
        ));
    }
    d.write("bad.txt", &bad);
    d.write("bad.toml", params("bad.txt"));
    d.fails(
        &["run", "bad.toml", "-o", "out-txt", "-q"],
        1,
        &["bad.txt", "line 6", "particle 4", "u = -2"],
    );
    assert!(!d.exists("out-txt/out0000.sph"), "nothing written");
    // The same in a snapshot: the record of the particle (record 1 is the header).
    let mut p = starsph::Particles::zeroed(30);
    for (i, x) in p.position.iter_mut().enumerate() {
        let f = i as f64;
        *x = [(f * 0.37).sin(), (f * 0.61).cos(), 0.05 * f];
    }
    p.mass.fill(1.0);
    p.smoothing_length.fill(0.3);
    p.internal_energy.fill(1.0);
    p.velocity[11][1] = f64::NAN;
    starsph::io::sph::write(
        &d.join("bad.sph"),
        &starsph::io::SphSnapshot {
            header: Default::default(),
            particles: p,
            cooling: None,
        },
    )
    .unwrap();
    d.write("badsph.toml", params("bad.sph"));
    d.fails(
        &["run", "badsph.toml", "-o", "out-sph", "-q"],
        1,
        &["bad.sph", "record 13", "particle 11", "vy = NaN"],
    );
    assert!(!d.exists("out-sph/out0000.sph"), "nothing written");
}
