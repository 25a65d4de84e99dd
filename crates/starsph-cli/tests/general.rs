//! End-to-end tests of what all commands share: help and version, `-q` and `-v`, unknown
//! flags and bad option values, and outputs that cannot be written.

mod common;

use common::{assert_no_panic, generate, stdout, Dir};
use std::fs;

#[test]
fn help_and_version() {
    let d = Dir::new("help");
    for args in [
        &["--help"][..],
        &["-h"],
        &["density", "--help"],
        &["generate", "--help"],
        &["bench", "--help"],
        &["bench", "density", "--help"],
        &["help"],
        &["help", "density"],
    ] {
        let o = d.ok(args);
        let s = stdout(&o);
        assert!(s.contains("Usage:"), "{args:?}: {s}");
    }
    assert!(stdout(&d.ok(&["density", "--help"])).contains("--fixed-h"));
    assert!(stdout(&d.ok(&["generate", "--help"])).contains("--lattice"));
    assert!(stdout(&d.ok(&["bench", "density", "--help"])).contains("--json"));
    let v = stdout(&d.ok(&["--version"]));
    assert!(v.starts_with("starsph "), "{v}");
    // No subcommand: usage error.
    let o = d.run(&[]);
    assert_eq!(o.status.code(), Some(2));
    assert_no_panic(&o);
}

#[test]
fn quiet_and_verbose() {
    let d = Dir::new("quiet");
    let o = d.ok(&["-q", "generate", "uniform", "-N", "500", "-o", "in.txt"]);
    assert!(o.stderr.is_empty() && o.stdout.is_empty());
    let o = d.ok(&["density", "in.txt", "-o", "out.txt", "-q"]);
    assert!(
        o.stderr.is_empty(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.stdout.is_empty());
    let o = d.ok(&["density", "in.txt", "--quiet"]);
    assert!(o.stderr.is_empty());
    assert_eq!(stdout(&o), d.read("out.txt"));
    // Default: a summary on stderr, nothing on stdout with -o.
    let o = d.ok(&["density", "in.txt", "-o", "out2.txt"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("500 particles") && e.contains("N_N = 48") && e.contains("wrote out2.txt"),
        "{e}"
    );
    assert!(o.stdout.is_empty());
    // -v adds the stage timings.
    let o = d.ok(&["-v", "density", "in.txt", "-o", "out3.txt"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("index") && e.contains("wall"), "{e}");
    // -q and -v conflict.
    d.fails(
        &["-q", "-v", "density", "in.txt"],
        2,
        &["cannot be used with"],
    );
    // Errors still print with -q.
    d.fails(&["-q", "density", "missing.txt"], 1, &["missing.txt"]);
}

#[test]
fn unknown_flags_and_bad_option_values() {
    let d = Dir::new("flags");
    generate(&d, 100, "in.txt");
    let e = d.fails(
        &["density", "in.txt", "--bogus", "-o", "x.txt"],
        2,
        &["--bogus"],
    );
    assert!(e.contains("unexpected argument"), "{e}");
    d.fails(&["--bogus"], 2, &["--bogus"]);
    d.fails(&["frobnicate"], 2, &["frobnicate"]);
    d.fails(&["density"], 2, &["<INPUT>"]);
    d.fails(
        &["density", "in.txt", "--kernel", "bogus", "-o", "x.txt"],
        2,
        &["bogus", "m4", "m4-table", "wendland-c4"],
    );
    d.fails(
        &["density", "in.txt", "--threads", "many", "-o", "x.txt"],
        2,
        &["many"],
    );
    d.fails(
        &["density", "in.txt", "--threads=-1", "-o", "x.txt"],
        2,
        &["-1"],
    );
    assert!(!d.exists("x.txt"));
    // --threads 0 is refused by the program itself.
    d.density_fails(&["in.txt", "--threads", "0"], &["--threads", "at least 1"]);
}

#[test]
fn unwritable_outputs() {
    let d = Dir::new("unwritable");
    generate(&d, 100, "in.txt");
    // Output into a folder that does not exist.
    d.fails(
        &["density", "in.txt", "-o", "no/such/dir/out.txt"],
        1,
        &["cannot write", "no/such/dir/out.txt"],
    );
    d.fails(
        &["generate", "uniform", "-N", "10", "-o", "no/such/dir/g.sph"],
        1,
        &["no/such/dir/g.sph"],
    );
    // Output over a folder: refused, the folder and its contents survive, no temp file left.
    fs::create_dir(d.join("outdir.txt")).unwrap();
    fs::write(d.join("outdir.txt").join("inside"), "x").unwrap();
    d.fails(
        &["density", "in.txt", "-o", "outdir.txt"],
        1,
        &["outdir.txt"],
    );
    assert!(d.join("outdir.txt").join("inside").exists());
    d.assert_no_temp_files();
}

#[test]
fn an_mpi_launch_of_several_processes_is_refused() {
    // mpirun -np 4 would start four copies of the same job into the same outputs: each one stops
    // before any work, naming the launcher's variable; -np 1 (or no launcher) runs.
    let d = Dir::new("launcher");
    common::generate(&d, 200, "in.txt");
    for (var, size) in [("OMPI_COMM_WORLD_SIZE", "4"), ("PMI_SIZE", "2")] {
        let out = std::process::Command::new(common::BIN)
            .args(["density", "in.txt", "-o", "rho.txt"])
            .current_dir(&d.path)
            .env(var, size)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(stderr.contains(&format!("{var} = {size}")), "{stderr}");
        assert!(stderr.contains("single process"), "{stderr}");
        assert!(!d.exists("rho.txt"), "no output");
    }
    let out = std::process::Command::new(common::BIN)
        .args(["density", "in.txt", "-o", "rho.txt", "-q"])
        .current_dir(&d.path)
        .env("OMPI_COMM_WORLD_SIZE", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(d.exists("rho.txt"));
}
