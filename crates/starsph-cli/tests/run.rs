//! End-to-end test of `starsph run`: a small periodic run and the refused parameter files.

mod common;

use common::Dir;

/// A small periodic lattice run: 2 outputs, then the bad-parameter cases of `starsph run`, each an
/// error naming the key, exit 1, and no output folder created.
#[test]
fn run_small_lattice_and_bad_parameters() {
    let d = Dir::new("run");
    let good = r#"
[run]
end_time = 0.02
output_interval = 0.01

[sph]
neighbours = 32

[eos]
kind = "ideal"
gamma = 1.4

[boundary]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 1.0]
periodic = [true, true, true]

[initial]
kind = "lattice"
lattice = "fcc"
particles = 500
internal_energy = 1.0
"#;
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
