//! End-to-end tests of `starsph generate`: lattices, uniform random particles, `--box`, and the
//! refused arguments.

mod common;

use common::{Dir, Table};
use starsph::io::sph;

#[test]
fn generate_lattices() {
    let d = Dir::new("lattices");
    for (kind, basis) in [("sc", 1), ("bcc", 2), ("fcc", 4), ("hcp", 2)] {
        let name = format!("{kind}.txt");
        d.ok(&[
            "generate",
            "lattice",
            "--lattice",
            kind,
            "--particles",
            "1000",
            "-o",
            &name,
        ]);
        let t = Table::parse(&d.read(&name));
        assert_eq!(t.header, "# x y z m", "{kind}");
        let n = t.rows.len();
        assert!(
            (500..=2000).contains(&n),
            "{kind}: {n} sites for 1000 asked"
        );
        assert_eq!(n % basis, 0, "{kind}: {n} sites");
        for c in ["x", "y", "z"] {
            assert!(
                t.values(c).iter().all(|&v| (0.0..=1.0).contains(&v)),
                "{kind}: {c} outside the unit box"
            );
        }
        // Density 1: total mass = volume = 1.
        let mass: f64 = t.values("m").iter().sum();
        assert!((mass - 1.0).abs() < 1e-9, "{kind}: total mass {mass}");
        // Density runs on it.
        let out = format!("{kind}-rho.txt");
        d.ok(&["density", &name, "-o", &out, "-q"]);
        assert_eq!(Table::parse(&d.read(&out)).rows.len(), n);
    }
    // The default lattice is fcc; a .sph output works too; a custom box is honoured.
    d.ok(&["generate", "lattice", "-N", "1000", "-o", "default.txt"]);
    assert_eq!(d.read("default.txt"), d.read("fcc.txt"));
    d.ok(&["generate", "lattice", "-N", "1000", "-o", "fcc.sph"]);
    assert_eq!(
        sph::read(&d.join("fcc.sph")).unwrap().particles.len(),
        Table::parse(&d.read("fcc.txt")).rows.len()
    );
    d.ok(&[
        "generate",
        "lattice",
        "--lattice",
        "sc",
        "-N",
        "64",
        "--box=-1,-1,-1,1,1,1",
        "-o",
        "box.txt",
    ]);
    let t = Table::parse(&d.read("box.txt"));
    assert_eq!(t.rows.len(), 64);
    assert!(t.values("x").iter().all(|&x| (-1.0..=1.0).contains(&x)));
    assert!(t.values("x").iter().any(|&x| x < 0.0));
}

#[test]
fn generate_uniform_options() {
    let d = Dir::new("generate-uniform");
    d.ok(&["generate", "uniform", "-N", "1000", "-o", "a.txt"]);
    d.ok(&["generate", "uniform", "-N", "1000", "-o", "b.txt"]);
    d.ok(&[
        "generate", "uniform", "-N", "1000", "--seed", "2", "-o", "c.txt",
    ]);
    assert_eq!(
        d.read("a.txt"),
        d.read("b.txt"),
        "same seed, different output"
    );
    assert_ne!(
        d.read("a.txt"),
        d.read("c.txt"),
        "different seeds, same output"
    );
    d.ok(&[
        "generate", "uniform", "-N", "500", "--box", "2", "-o", "box.txt",
    ]);
    let t = Table::parse(&d.read("box.txt"));
    assert_eq!(t.rows.len(), 500);
    assert!(t.values("x").iter().all(|&x| (0.0..=2.0).contains(&x)));
    assert!(t.values("x").iter().any(|&x| x > 1.0));
    let mass: f64 = t.values("m").iter().sum();
    assert!(
        (mass - 8.0).abs() < 1e-9,
        "total mass {mass} for a box of volume 8"
    );
    d.ok(&[
        "generate",
        "uniform",
        "-N",
        "500",
        "--box",
        "0,0,0,1,2,3",
        "-o",
        "box6.sph",
    ]);
    let s = sph::read(&d.join("box6.sph")).unwrap();
    assert_eq!(s.particles.len(), 500);
    assert!(s
        .particles
        .position
        .iter()
        .all(|p| p[1] <= 2.0 && p[2] <= 3.0));
    // Overwriting an existing file works.
    d.ok(&["generate", "uniform", "-N", "10", "-o", "a.txt"]);
    assert_eq!(Table::parse(&d.read("a.txt")).rows.len(), 10);
    d.assert_no_temp_files();
}

#[test]
fn generate_bad_arguments() {
    let d = Dir::new("generate-bad");
    for dist in ["uniform", "lattice"] {
        d.fails(
            &["generate", dist, "--particles", "0", "-o", "g.txt"],
            1,
            &["particles", "at least one particle"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box", "1,2", "-o", "g.txt"],
            2,
            &["--box", "1,2", "x0,y0,z0,x1,y1,z1"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box", "abc", "-o", "g.txt"],
            2,
            &["--box", "'abc' is not a number"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box=0", "-o", "g.txt"],
            2,
            &["--box", "above its lower bound"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box=-1", "-o", "g.txt"],
            2,
            &["--box", "above its lower bound"],
        );
        d.fails(
            &[
                "generate",
                dist,
                "-N",
                "10",
                "--box",
                "0,0,0,1,1,0",
                "-o",
                "g.txt",
            ],
            2,
            &["--box", "above its lower bound"],
        );
        d.fails(
            &[
                "generate",
                dist,
                "-N",
                "10",
                "--box",
                "0,0,0,1,1,inf",
                "-o",
                "g.txt",
            ],
            2,
            &["--box", "finite"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box", "nan", "-o", "g.txt"],
            2,
            &["--box"],
        );
        d.fails(&["generate", dist, "-N", "10"], 2, &["--output"]);
        d.fails(&["generate", dist, "-o", "g.txt"], 2, &["--particles"]);
    }
    d.fails(
        &[
            "generate",
            "lattice",
            "-N",
            "10",
            "--lattice",
            "diamond",
            "-o",
            "g.txt",
        ],
        2,
        &["diamond", "sc, bcc, fcc, hcp"],
    );
    d.fails(
        &["generate", "gaussian", "-N", "10", "-o", "g.txt"],
        2,
        &["gaussian"],
    );
    assert!(!d.exists("g.txt"));
    // An existing output is kept when generation fails.
    d.write("keep.txt", "precious\n");
    d.fails(
        &["generate", "uniform", "-N", "0", "-o", "keep.txt"],
        1,
        &["particles"],
    );
    assert_eq!(d.read("keep.txt"), "precious\n");
    d.assert_no_temp_files();
}

/// `--box -1,-1,-1,1,1,1` is taken for an unknown flag `-1`; only `--box=-1,...` works.
#[test]
fn negative_box_without_equals_sign() {
    let d = Dir::new("negative-box");
    d.ok(&[
        "generate",
        "uniform",
        "-N",
        "10",
        "--box",
        "-1,-1,-1,1,1,1",
        "-o",
        "g.txt",
    ]);
    // And a bad negative box is reported as a bad box, not as an unknown argument.
    d.fails(
        &[
            "generate", "uniform", "-N", "10", "--box", "-1", "-o", "g.txt",
        ],
        2,
        &["above its lower bound"],
    );
}
