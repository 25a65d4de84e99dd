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

/// Every file of a run's output folder, by name.
fn outputs(d: &Dir, folder: &str) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = fs::read_dir(d.join(folder))
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

/// Runs `params` once in one process and on 1–4 in-process ranks; every output file is the same,
/// byte for byte.
fn run_on_ranks_is_byte_identical(name: &str, params: &str, expect: &[&str]) {
    let d = Dir::new(name);
    d.write("p.toml", params);
    d.ok(&["run", "p.toml", "-o", "serial", "-q"]);
    let serial = outputs(&d, "serial");
    let names: Vec<&str> = serial.iter().map(|(n, _)| n.as_str()).collect();
    for e in expect {
        assert!(names.contains(e), "{e} missing from {names:?}");
    }
    for k in ["1", "2", "3", "4"] {
        let folder = format!("r{k}");
        d.ok(&["run", "p.toml", "--ranks", k, "-o", &folder, "-q"]);
        let got = outputs(&d, &folder);
        assert_eq!(
            got.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>(),
            names,
            "{k} ranks: the same files"
        );
        for ((n, a), (_, b)) in got.iter().zip(&serial) {
            assert!(a == b, "{name}: {n} differs on {k} ranks");
        }
    }
    d.assert_no_temp_files();
}

const EVRARD: &str = r#"
[run]
end_time = 0.12
output_interval = 0.06
courant = 0.3
acceleration = 0.3
[sph]
neighbours = 40
[eos]
kind = "ideal"
gamma = 1.6666666666666667
[viscosity]
kind = "balsara"
alpha = 1.0
beta = 2.0
[gravity]
solver = "tree"
theta = 0.5
[initial]
kind = "evrard"
lattice = "fcc"
resolution = 4
mass = 1.0
radius = 1.0
internal_energy = 0.05
"#;

#[test]
fn evrard_collapse_on_one_to_four_ranks_is_byte_identical() {
    run_on_ranks_is_byte_identical(
        "ranks-run-evrard",
        EVRARD,
        &["out0000.sph", "out0002.sph", "energy.csv", "bound.csv"],
    );
}

#[test]
fn gather_scatter_direct_sum_and_starcrash_h_on_ranks_are_byte_identical() {
    let params = EVRARD
        .replace("[sph]\n", "[sph]\nformulation = \"gather-scatter\"\n")
        .replace("solver = \"tree\"", "solver = \"direct\"");
    run_on_ranks_is_byte_identical("ranks-run-gs", &params, &["out0002.sph", "energy.csv"]);
    let params = EVRARD.replace(
        "[sph]\n",
        "[sph]\nformulation = \"gather-scatter\"\nsmoothing = \"starcrash\"\n",
    );
    run_on_ranks_is_byte_identical("ranks-run-starcrash", &params, &["out0002.sph"]);
}

#[test]
fn collision_on_one_to_four_ranks_is_byte_identical() {
    let params = r#"
[run]
end_time = 0.4
output_interval = 0.2
[sph]
neighbours = 40
[eos]
kind = "ideal"
gamma = 1.6666666666666667
[viscosity]
kind = "balsara"
alpha = 1.0
beta = 2.0
[gravity]
solver = "tree"
theta = 0.5
[initial]
kind = "collision"
star = { profile = { kind = "polytrope", n = 1.5 }, particles = 700 }
relax_time = 0.3
damping_time = 1.0
periastron = 0.25
separation = 2.2
"#;
    run_on_ranks_is_byte_identical(
        "ranks-run-collision",
        params,
        &[
            "out0002.sph",
            "energy.csv",
            "bound.csv",
            "remnants.csv",
            "events.csv",
        ],
    );
}

#[test]
fn periodic_sod_tube_on_one_to_four_ranks_is_byte_identical() {
    // The periodic images are halo particles: numbered and placed as the serial halo's, they
    // join the decomposition, and their columns come from their particles.
    let sod = fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/sod/sod.toml"
    ))
    .unwrap()
    .replace("end_time = 0.2", "end_time = 0.02")
    .replace("output_interval = 0.05", "output_interval = 0.01");
    run_on_ranks_is_byte_identical("ranks-run-sod", &sod, &["out0002.sph", "energy.csv"]);
    let starcrash = sod.replace("[sph]\n", "[sph]\nsmoothing = \"starcrash\"\n");
    assert!(starcrash.contains("starcrash"));
    run_on_ranks_is_byte_identical("ranks-run-sod-starcrash", &starcrash, &["out0002.sph"]);
    let grad_h = sod.replace("[sph]\n", "[sph]\nformulation = \"grad-h\"\n");
    assert!(grad_h.contains("grad-h"));
    run_on_ranks_is_byte_identical("ranks-run-sod-grad-h", &grad_h, &["out0002.sph"]);
}

/// `mpirun -np K starsph run …` (a build with the `mpi` feature) against the single-process
/// run: every output file byte-identical; a command not distributed is refused by rank 0.
#[cfg(feature = "mpi")]
#[test]
fn run_under_mpirun_is_byte_identical() {
    use common::BIN;
    let d = Dir::new("ranks-run-mpirun");
    let sod = fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/sod/sod.toml"
    ))
    .unwrap()
    .replace("end_time = 0.2", "end_time = 0.02")
    .replace("output_interval = 0.05", "output_interval = 0.01");
    for (name, params) in [("evrard", EVRARD.to_string()), ("sod", sod)] {
        d.write("p.toml", params);
        let serial_folder = format!("serial-{name}");
        d.ok(&["run", "p.toml", "-o", &serial_folder, "-q"]);
        let serial = outputs(&d, &serial_folder);
        for k in ["1", "2", "3", "4"] {
            let folder = format!("mpi{k}-{name}");
            let out = std::process::Command::new("mpirun")
                .args(["--allow-run-as-root", "--oversubscribe", "-np", k, BIN])
                .args(["run", "p.toml", "-o", &folder, "-q", "--threads", "1"])
                .current_dir(&d.path)
                .output()
                .expect("mpirun not found: install Open MPI (openmpi-bin)");
            assert!(
                out.status.success(),
                "mpirun -np {k}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(outputs(&d, &folder) == serial, "{name}: {k} processes");
        }
    }
    let out = std::process::Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", "2", BIN])
        .args([
            "profile",
            "p.toml",
            "serial-sod/out0001.sph",
            "-o",
            "prof.txt",
        ])
        .current_dir(&d.path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("distributed so far"), "{stderr}");
    assert!(!d.exists("prof.txt"));
}

/// `mpirun -np 2 starsph run …` stopped by SIGTERM (sent to mpirun, which passes it to its
/// processes): every process stops at the same step after rank 0's checkpoint, and the run
/// resumed under `mpirun -np 3` writes the files of the uninterrupted single-process run.
#[cfg(all(feature = "mpi", unix))]
#[test]
fn a_run_under_mpirun_stopped_by_sigterm_resumes_on_other_ranks() {
    use common::BIN;
    let d = Dir::new("ranks-mpirun-resume");
    let params = EVRARD
        .replace(
            "end_time = 0.12",
            "end_time = 0.3\ncheckpoint_interval = 1e-9",
        )
        .replace("output_interval = 0.06", "output_interval = 0.1");
    d.write("p.toml", params);
    d.ok(&["run", "p.toml", "-o", "serial", "-q"]);
    let serial = outputs(&d, "serial");
    let mut child = std::process::Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", "2", BIN])
        .args(["run", "p.toml", "-o", "stopped", "-q", "--threads", "1"])
        .current_dir(&d.path)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("mpirun not found: install Open MPI (openmpi-bin)");
    // Once a few steps are written (and so a checkpoint), SIGTERM to mpirun.
    let energy = d.join("stopped").join("energy.csv");
    let mut stopped = false;
    loop {
        let rows = fs::read(&energy).map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count());
        if rows >= 5 && d.join("stopped").join("checkpoint.bin").exists() {
            let kill = std::process::Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status()
                .unwrap();
            assert!(kill.success());
            stopped = true;
            break;
        }
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let out = child.wait_with_output().unwrap();
    common::assert_no_panic(&out);
    assert!(stopped, "the run ended before it could be stopped");
    assert!(d.join("stopped").join("checkpoint.bin").exists());
    let out = std::process::Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", "3", BIN])
        .args(["run", "p.toml", "-o", "stopped", "-q", "--threads", "1"])
        .current_dir(&d.path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "resumed on 3 processes: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        outputs(&d, "stopped") == serial,
        "the resumed run's files differ from the uninterrupted serial run's"
    );
}

#[test]
fn relaxation_of_a_star_on_ranks_is_byte_identical() {
    let params = r#"
[run]
end_time = 0.3
output_interval = 0.15
[sph]
neighbours = 40
[eos]
kind = "ideal"
gamma = 1.6666666666666667
[gravity]
solver = "tree"
theta = 0.5
[relaxation]
damping_time = 1.0
[initial]
kind = "star"
particles = 800
profile = { kind = "polytrope", n = 1.5 }
mode = "stretch"
"#;
    run_on_ranks_is_byte_identical(
        "ranks-run-relax",
        params,
        &["out0002.sph", "energy.csv", "bound.csv"],
    );
}

#[test]
fn a_run_on_ranks_with_a_missing_input_fails_on_every_rank_and_writes_nothing() {
    let d = Dir::new("ranks-run-missing");
    d.write(
        "p.toml",
        EVRARD.replace(
            "[initial]\nkind = \"evrard\"\nlattice = \"fcc\"\nresolution = 4\nmass = 1.0\nradius = 1.0\ninternal_energy = 0.05\n",
            "[initial]\nkind = \"file\"\npath = \"missing.sph\"\n",
        ),
    );
    assert!(d.read("p.toml").contains("missing.sph"));
    d.fails(
        &["run", "p.toml", "--ranks", "3", "-o", "o"],
        1,
        &["missing.sph"],
    );
    assert!(!d.exists("o"), "no output folder");
    d.assert_no_temp_files();
}
