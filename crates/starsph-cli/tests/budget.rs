//! End-to-end tests of the budgets: particle counts over the memory limit (`--max-memory`,
//! `STARSPH_MAX_MEMORY`), `--bins`, snapshot counts, all refused before anything is allocated or
//! written, with the flag or key named.

mod common;

use common::{assert_no_panic, Dir, Table, BIN};
use std::process::{Command, Output};

/// Runs `starsph ARGS` in `d` with the environment variable STARSPH_MAX_MEMORY set to `limit`.
fn run_with_env(d: &Dir, limit: &str, args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .env("STARSPH_MAX_MEMORY", limit)
        .current_dir(&d.path)
        .output()
        .expect("cannot start starsph")
}

/// Requires exit status 1, no panic, and every one of `needles` in stderr.
fn refused(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr:\n{stderr}");
    assert_no_panic(out);
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}:\n{stderr}");
    }
}

#[test]
fn particle_counts_past_the_limit_are_refused_naming_the_flag() {
    let d = Dir::new("budget-counts");
    let huge = "1000000000000";
    for args in [
        vec!["generate", "uniform", "-N", huge, "-o", "u.txt"],
        vec!["generate", "lattice", "-N", huge, "-o", "l.sph"],
        vec!["bench", "hydro", "-N", huge],
        vec!["bench", "density", "-N", huge],
        vec!["bench", "collision", "-N", huge],
        vec!["bench", "gravity", "-N", huge],
        vec![
            "setup",
            "star",
            "--polytrope",
            "1.5",
            "-N",
            huge,
            "-o",
            "s.sph",
        ],
    ] {
        d.fails(
            &args,
            1,
            &[
                "--particles = 1000000000000",
                "particles the tree can index",
            ],
        );
    }
    assert!(d.entries().is_empty(), "files written: {:?}", d.entries());
}

#[test]
fn the_limit_comes_from_the_flag_then_the_environment() {
    let d = Dir::new("budget-limit");
    // 1000 particles are counted as about 2 MiB.
    let gen = ["generate", "lattice", "-N", "1000", "-o", "l.txt"];
    let mut with_flag = gen.to_vec();
    with_flag.extend(["--max-memory", "1M"]);
    d.fails(
        &with_flag,
        1,
        &[
            "--particles = 1000 needs about 2.0 MiB",
            "the 1.0 MiB of --max-memory",
        ],
    );
    refused(
        &run_with_env(&d, "1M", &gen),
        &["--particles = 1000", "the 1.0 MiB of STARSPH_MAX_MEMORY"],
    );
    assert!(!d.exists("l.txt"));
    // The flag overrides the environment.
    let mut raised = gen.to_vec();
    raised.extend(["--max-memory", "1G"]);
    let out = run_with_env(&d, "1M", &raised);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(d.exists("l.txt"));
    // Sizes that are not sizes.
    refused(
        &run_with_env(
            &d,
            "plenty",
            &["generate", "lattice", "-N", "10", "-o", "m.txt"],
        ),
        &["STARSPH_MAX_MEMORY", "plenty"],
    );
    d.fails(
        &[
            "generate",
            "lattice",
            "-N",
            "10",
            "-o",
            "m.txt",
            "--max-memory",
            "12Q",
        ],
        2,
        &["--max-memory"],
    );
    assert!(!d.exists("m.txt"));
}

#[test]
fn profile_bins_and_bench_repeats_are_bounded() {
    let d = Dir::new("budget-bins");
    d.fails(
        &["profile", "--bins", "1000000000000", "p.toml", "s.sph"],
        1,
        &["--bins = 1000000000000", "1000000 bins"],
    );
    for bench in ["hydro", "density", "collision", "gravity"] {
        d.fails(
            &["bench", bench, "-N", "100", "--repeat", "1000000000000"],
            1,
            &["--repeat = 1000000000000", "10000 repetitions"],
        );
    }
}

const SOD: &str =
    "[run]\nend_time = 0.2\noutput_interval = 0.05\n[eos]\nkind = \"ideal\"\ngamma = 1.4\n\
[boundary]\nlo = [-0.5, 0.0, 0.0]\nhi = [1.5, 0.0625, 0.0625]\nperiodic = [true, true, true]\n\
[initial]\nkind = \"shock-tube\"\nresolution = 16\n";

#[test]
fn runs_over_a_budget_write_nothing() {
    let d = Dir::new("budget-run");
    for (name, text, needles) in [
        (
            "every-step.toml",
            SOD.replace("output_interval = 0.05", "output_interval = 1e-9"),
            vec!["run.output_interval = 1e-9", "run.max_snapshots = 100000"],
        ),
        (
            "forever.toml",
            SOD.replace("end_time = 0.2", "end_time = 1e300"),
            vec!["run.output_interval = 0.05", "run.end_time = 1e300"],
        ),
        (
            "huge.toml",
            SOD.replace("resolution = 16", "resolution = 1000000"),
            vec!["initial.resolution = 1000000 makes about"],
        ),
    ] {
        d.write(name, text);
        d.fails(&["run", name, "-o", "out"], 1, &needles);
        assert!(!d.exists("out"), "{name}: the output folder was created");
    }
    // 10⁹ lattice particles: an error naming the key, not an abort in the allocator.
    let lattice = "[run]\nend_time = 0.1\noutput_interval = 0.05\n[eos]\nkind = \"ideal\"\n\
[boundary]\nlo = [0.0, 0.0, 0.0]\nhi = [1.0, 1.0, 1.0]\n\
[initial]\nkind = \"lattice\"\nlattice = \"fcc\"\nparticles = 1000000000\ninternal_energy = 1.0\n";
    d.write("lattice.toml", lattice);
    d.fails(
        &["run", "lattice.toml", "-o", "out", "--max-memory", "1G"],
        1,
        &[
            "initial.particles = 1000000000 needs about 1.9 TiB",
            "--max-memory",
        ],
    );
    assert!(!d.exists("out"));
}

#[test]
fn a_thin_box_gets_about_the_asked_count() {
    let d = Dir::new("budget-thin");
    d.ok(&[
        "generate",
        "lattice",
        "-N",
        "500",
        "--box",
        "0,0,0,1,1,0.000001",
        "-o",
        "thin.txt",
    ]);
    let n = Table::parse(&d.read("thin.txt")).rows.len();
    assert!((400..=600).contains(&n), "{n} sites for 500 asked");
}
