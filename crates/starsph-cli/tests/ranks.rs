//! `starsph density` and `starsph gravity` on several ranks: `--ranks K` (in-process ranks) and, in a build with the
//! `mpi` feature, `mpirun -np K`, against the single-process command, byte for byte.

mod common;

use common::{rich_snapshot, Dir};
use starsph::io::sph;
use std::fs;

fn bytes(d: &Dir, name: &str) -> Vec<u8> {
    fs::read(d.join(name)).unwrap()
}

#[test]
fn density_on_one_to_four_ranks_is_byte_identical_to_the_single_process_run() {
    let d = Dir::new("ranks-identical");
    d.ok(&["generate", "clumps", "-N", "3000", "-o", "in.txt", "-q"]);
    d.ok(&["generate", "plummer", "-N", "2500", "-o", "in.sph", "-q"]);
    d.ok(&["density", "in.txt", "-o", "serial.txt", "-q"]);
    d.ok(&["density", "in.sph", "-o", "serial.sph", "-q"]);
    let serial_stdout = d.ok(&["density", "in.txt", "-n", "32", "-q"]).stdout;
    for k in ["1", "2", "3", "4"] {
        d.ok(&["density", "in.txt", "--ranks", k, "-o", "r.txt", "-q"]);
        assert!(
            bytes(&d, "r.txt") == bytes(&d, "serial.txt"),
            "text, {k} ranks"
        );
        d.ok(&["density", "in.sph", "--ranks", k, "-o", "r.sph", "-q"]);
        assert!(
            bytes(&d, "r.sph") == bytes(&d, "serial.sph"),
            ".sph, {k} ranks"
        );
        let out = d
            .ok(&["density", "in.txt", "-n", "32", "--ranks", k, "-q"])
            .stdout;
        assert!(out == serial_stdout, "standard output, {k} ranks");
    }
    d.assert_no_temp_files();
}

#[test]
fn fixed_h_and_every_kernel_on_ranks() {
    let d = Dir::new("ranks-fixed-h");
    let snap = rich_snapshot(1500);
    sph::write(&d.join("in.sph"), &snap).unwrap();
    for kernel in ["m4", "m4-table", "wendland-c4"] {
        d.ok(&[
            "density",
            "in.sph",
            "--fixed-h",
            "--kernel",
            kernel,
            "-o",
            "s.sph",
            "-q",
        ]);
        d.ok(&[
            "density",
            "in.sph",
            "--fixed-h",
            "--kernel",
            kernel,
            "--ranks",
            "3",
            "-o",
            "r.sph",
            "-q",
        ]);
        assert!(bytes(&d, "r.sph") == bytes(&d, "s.sph"), "kernel {kernel}");
    }
}

#[test]
fn gravity_on_one_to_four_ranks_is_byte_identical() {
    let d = Dir::new("ranks-gravity");
    d.ok(&["generate", "clumps", "-N", "2000", "-o", "in.txt", "-q"]);
    d.ok(&["density", "in.txt", "-o", "in.sph", "-q"]);
    // Both solvers; without h (solved for N_N on the ranks first) and with the snapshot's h.
    for solver in [["--solver", "tree"], ["--solver", "direct"]] {
        for (input, out, ranked) in [("in.txt", "g.txt", "r.txt"), ("in.sph", "g.sph", "r.sph")] {
            let mut args = vec!["gravity", input, "--theta", "0.4", "-q", "-o"];
            let mut serial = args.clone();
            serial.push(out);
            serial.extend_from_slice(&solver);
            d.ok(&serial);
            let want = bytes(&d, out);
            args.extend_from_slice(&[ranked, solver[0], solver[1], "--ranks"]);
            for k in ["1", "2", "3", "4"] {
                let mut a = args.clone();
                a.push(k);
                d.ok(&a);
                assert!(bytes(&d, ranked) == want, "{solver:?}, {input}, {k} ranks");
            }
        }
    }
}

#[test]
fn verbose_ranks_report_their_share_and_halo() {
    let d = Dir::new("ranks-verbose");
    d.ok(&["generate", "uniform", "-N", "4000", "-o", "in.txt", "-q"]);
    let out = d.ok(&["density", "in.txt", "--ranks", "4", "-v", "-o", "o.txt"]);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    for r in 0..4 {
        let line = err
            .lines()
            .find(|l| l.starts_with(&format!("rank {r}:")))
            .unwrap_or_else(|| panic!("no line of rank {r} in:\n{err}"));
        assert!(line.contains("1000 own particles"), "{line}");
        assert!(line.contains("bytes sent"), "{line}");
    }
}

#[test]
fn bad_input_on_ranks_fails_cleanly() {
    let d = Dir::new("ranks-bad");
    d.ok(&["generate", "uniform", "-N", "100", "-o", "in.txt", "-q"]);
    d.fails(
        &["density", "missing.txt", "--ranks", "3", "-o", "o.txt"],
        1,
        &["missing.txt"],
    );
    d.fails(&["density", "in.txt", "--ranks", "0"], 1, &["--ranks"]);
    d.fails(
        &[
            "density", "in.txt", "-n", "200", "--ranks", "2", "-o", "o.txt",
        ],
        1,
        &["200"],
    );
    d.write("nan.txt", "# x y z m\n0 0 0 1\nnan 0 0 1\n");
    d.fails(
        &["density", "nan.txt", "--ranks", "2", "-o", "o.txt"],
        1,
        &["nan.txt", "line 3"],
    );
    assert!(!d.exists("o.txt"));
    d.assert_no_temp_files();
}

/// `mpirun -np K starsph density …` (a build with the `mpi` feature, where `mpirun` is on the
/// path: CI installs Open MPI) against the single-process command.
#[cfg(feature = "mpi")]
#[test]
fn density_under_mpirun_is_byte_identical() {
    use common::BIN;
    let d = Dir::new("ranks-mpirun");
    d.ok(&["generate", "clumps", "-N", "3000", "-o", "in.txt", "-q"]);
    d.ok(&["density", "in.txt", "-o", "serial.txt", "-q"]);
    for k in ["1", "2", "3", "4"] {
        let out = std::process::Command::new("mpirun")
            .args(["--allow-run-as-root", "--oversubscribe", "-np", k, BIN])
            .args(["density", "in.txt", "-o", "mpi.txt", "-q", "--threads", "1"])
            .current_dir(&d.path)
            .output()
            .expect("mpirun not found: install Open MPI (openmpi-bin)");
        assert!(
            out.status.success(),
            "mpirun -np {k}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            bytes(&d, "mpi.txt") == bytes(&d, "serial.txt"),
            "{k} processes"
        );
    }
    // A failing input takes every process down with rank 0's message (no hang).
    let out = std::process::Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", "3", BIN])
        .args(["density", "missing.txt", "-o", "o.txt"])
        .current_dir(&d.path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.txt"));
    assert!(!d.exists("o.txt"));
}
