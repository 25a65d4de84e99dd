//! Restarting `starsph run` from its checkpoint: a run killed at a random step (SIGKILL) or
//! stopped by SIGTERM/SIGINT and resumed writes the same files, byte for byte, as the run that
//! was not interrupted, on any number of ranks (`--ranks`); a corrupt or truncated checkpoint,
//! one of other parameters and a missing one with `--resume` are refused naming the file or the
//! flag; `--overwrite` starts afresh.

mod common;

use common::{assert_no_panic, Dir, BIN};
use std::fs;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// examples/sod shortened to t = 0.03 (outputs every 0.01) with a checkpoint after every step.
fn sod() -> String {
    fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/sod/sod.toml"
    ))
    .unwrap()
    .replace(
        "end_time = 0.2",
        "end_time = 0.03\ncheckpoint_interval = 1e-9",
    )
    .replace("output_interval = 0.05", "output_interval = 0.01")
}

/// Two self-gravitating stars of 300 particles falling together (the remnant tracker's tables),
/// with a checkpoint after every step.
const PAIR: &str = r#"
[run]
end_time = 0.3
output_interval = 0.1
checkpoint_interval = 1e-9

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
"#;

/// StarSmasher's relaxation of a star of 400 particles (the entropy each particle is held on),
/// with a checkpoint after every step.
const RELAX: &str = r#"
[run]
end_time = 0.4
output_interval = 0.1
checkpoint_interval = 1e-9
[sph]
neighbours = 32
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
particles = 400
profile = { kind = "polytrope", n = 1.5 }
mode = "stretch"
"#;

/// RELAX's star (300 particles, no relaxation) with a point mass at its centre that accretes
/// the gas bound to it within 0.15 and a second one orbiting outside, with a checkpoint after
/// every step: the point masses, the accretion and the removed particles survive a restart.
const POINT_MASSES: &str = r#"
[run]
end_time = 0.3
output_interval = 0.1
checkpoint_interval = 1e-9
[sph]
neighbours = 32
[eos]
kind = "ideal"
gamma = 1.6666666666666667
[gravity]
solver = "tree"
theta = 0.5
[initial]
kind = "star"
particles = 300
profile = { kind = "polytrope", n = 1.5 }
mode = "stretch"
[[point_masses]]
mass = 0.2
position = [0.0, 0.0, 0.0]
softening = 0.05
accretion_radius = 0.15
[[point_masses]]
mass = 0.1
position = [2.0, 0.0, 0.0]
velocity = [0.0, 0.8, 0.0]
softening = 0.05
"#;

/// A disruption: a star of 300 particles (no relaxation) 1.5 tidal radii from a point mass of
/// 10³, with a checkpoint after every step: bound.csv (remnant, bound, unbound) and the final
/// debris.csv survive a restart.
const DISRUPTION: &str = r#"
[run]
end_time = 0.3
output_interval = 0.1
checkpoint_interval = 1e-9
[sph]
neighbours = 32
[eos]
kind = "ideal"
gamma = 1.6666666666666667
[gravity]
solver = "tree"
theta = 0.5
[initial]
kind = "disruption"
beta = 1.0
start = 1.5
point_mass = { mass = 1.0e3 }
star = { particles = 300, profile = { kind = "polytrope", n = 1.5 } }
"#;

/// Every file of a run's output folder with its content, by name.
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

/// Asserts that `folder` holds the same files as `reference`, byte for byte.
fn assert_same(d: &Dir, reference: &[(String, Vec<u8>)], folder: &str, what: &str) {
    let got = outputs(d, folder);
    let names = |v: &[(String, Vec<u8>)]| v.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&got), names(reference), "{what}: the same files");
    for ((n, a), (_, b)) in got.iter().zip(reference) {
        assert!(a == b, "{what}: {n} differs from the uninterrupted run's");
    }
}

fn spawn(d: &Dir, args: &[&str]) -> Child {
    Command::new(BIN)
        .args(args)
        .current_dir(&d.path)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Complete rows of `folder/energy.csv` (0 while it does not exist).
fn energy_rows(d: &Dir, folder: &str) -> usize {
    fs::read(d.join(folder).join("energy.csv"))
        .map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count())
}

/// Waits until `folder` holds a checkpoint and `rows` rows of energy.csv (header included);
/// false when the run ended first.
fn wait_for(d: &Dir, child: &mut Child, folder: &str, rows: usize) -> bool {
    let checkpoint = d.join(folder).join("checkpoint.bin");
    loop {
        if checkpoint.exists() && energy_rows(d, folder) >= rows {
            return true;
        }
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The run of `params` uninterrupted, then killed with SIGKILL at a pseudo-random step for each
/// seed and resumed (with `--resume`, or by starting it again): every file of the folder,
/// checkpoint.bin included, equals the uninterrupted run's. With `ranks`, the interrupted runs
/// and their resumptions run on in-process ranks, a different number each time (2 then 3, one
/// then 2, 3 then one): a checkpoint does not depend on the number of ranks that wrote it.
/// Returns the test folder.
fn killed_and_resumed(name: &str, params: &str, expect: &[&str], ranks: bool) -> Dir {
    let d = Dir::new(name);
    d.write("p.toml", params);
    d.ok(&["run", "p.toml", "-o", "full", "-q"]);
    let reference = outputs(&d, "full");
    for e in expect {
        assert!(reference.iter().any(|(n, _)| n == e), "{e} missing");
    }
    let rows = energy_rows(&d, "full");
    assert!(rows > 6, "{rows} rows: too short a run to interrupt");
    let mut killed = 0;
    for seed in 1..=3u64 {
        // A step between the second and the one before the last.
        let x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407)
            >> 33;
        let target = 3 + (x as usize) % (rows - 4);
        let folder = format!("killed{seed}");
        let (killed_on, resumed_on): (&[&str], &[&str]) = match (ranks, seed) {
            (false, _) => (&[], &[]),
            (true, 1) => (&["--ranks", "2"], &["--ranks", "3"]),
            (true, 2) => (&[], &["--ranks", "2"]),
            (true, _) => (&["--ranks", "3"], &[]),
        };
        let mut args = vec!["run", "p.toml", "-o", &folder, "-q"];
        args.extend_from_slice(killed_on);
        let mut child = spawn(&d, &args);
        if wait_for(&d, &mut child, &folder, target) {
            child.kill().unwrap();
            killed += 1;
        }
        let status = child.wait().unwrap();
        assert!(
            status.code().is_none() || status.success(),
            "seed {seed}: {status:?}"
        );
        let resume: &[&str] = if seed % 2 == 1 { &["--resume"] } else { &[] };
        let mut args = vec!["run", "p.toml", "-o", &folder, "-q"];
        args.extend_from_slice(resume);
        args.extend_from_slice(resumed_on);
        d.ok(&args);
        assert_same(&d, &reference, &folder, &format!("seed {seed}"));
    }
    assert!(killed > 0, "no run was killed before its end");
    d.assert_no_temp_files();
    for seed in 1..=3 {
        let tmp: Vec<String> = fs::read_dir(d.join(&format!("killed{seed}")))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp-"))
            .collect();
        assert!(tmp.is_empty(), "temporaries left: {tmp:?}");
    }
    d
}

#[test]
fn a_shock_tube_killed_and_resumed_writes_the_same_files() {
    killed_and_resumed(
        "restart-sod",
        &sod(),
        &["out0003.sph", "energy.csv", "checkpoint.bin"],
        false,
    );
}

#[test]
fn a_collision_killed_and_resumed_writes_the_same_files() {
    killed_and_resumed(
        "restart-pair",
        PAIR,
        &[
            "out0003.sph",
            "energy.csv",
            "bound.csv",
            "remnants.csv",
            "events.csv",
            "checkpoint.bin",
        ],
        false,
    );
}

#[test]
fn a_collision_on_ranks_killed_and_resumed_writes_the_serial_files() {
    killed_and_resumed(
        "restart-pair-ranks",
        PAIR,
        &["out0003.sph", "bound.csv", "events.csv", "checkpoint.bin"],
        true,
    );
}

#[test]
fn a_relaxation_killed_and_resumed_writes_the_same_files() {
    killed_and_resumed(
        "restart-relax",
        RELAX,
        &["out0004.sph", "energy.csv", "bound.csv", "checkpoint.bin"],
        false,
    );
}

#[test]
fn a_relaxation_on_ranks_killed_and_resumed_writes_the_serial_files() {
    killed_and_resumed(
        "restart-relax-ranks",
        RELAX,
        &["out0004.sph", "bound.csv", "checkpoint.bin"],
        true,
    );
}

#[test]
fn a_star_with_point_masses_killed_and_resumed_writes_the_same_files() {
    let d = killed_and_resumed(
        "restart-point-masses",
        POINT_MASSES,
        &["out0003.sph", "energy.csv", "bound.csv", "checkpoint.bin"],
        false,
    );
    // energy.csv ends with the accreted energy; the snapshots end with the two point masses
    // (u = 0), fewer gas particles than the 300 at the start once the centre has accreted.
    let energy = fs::read_to_string(d.join("full/energy.csv")).unwrap();
    assert!(energy.lines().next().unwrap().ends_with(",lz,eacc"));
    let last: f64 = energy
        .lines()
        .last()
        .unwrap()
        .rsplit(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(last.is_finite());
    let info = d.ok(&["info", "full/out0003.sph"]);
    let text = String::from_utf8_lossy(&info.stdout).into_owned();
    assert!(text.contains("point masses       2"), "{text}");
    assert!(text.contains("point mass 1"), "{text}");
    assert!(text.contains("softening 0.05"), "{text}");
    let particles: usize = text
        .lines()
        .find_map(|l| l.strip_prefix("particles"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!(
        particles < 300,
        "{particles} gas particles: nothing accreted"
    );
}

/// Sends `signal` to a run of `p.toml` into `folder` once it has taken a few steps; the run
/// writes its checkpoint and exits with `code`. Returns its standard error.
#[cfg(unix)]
fn stop_with(d: &Dir, folder: &str, signal: &str, code: i32, more: &[&str]) -> String {
    let mut args = vec!["run", "p.toml", "-o", folder, "-q"];
    args.extend_from_slice(more);
    let mut child = spawn(d, &args);
    assert!(wait_for(d, &mut child, folder, 4), "the run ended early");
    let kill = Command::new("kill")
        .args([format!("-{signal}"), child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let output = child.wait_with_output().unwrap();
    assert_no_panic(&output);
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(output.status.code(), Some(code), "{stderr}");
    assert!(stderr.contains("checkpoint"), "{stderr}");
    assert!(d.join(folder).join("checkpoint.bin").exists());
    stderr
}

/// SIGTERM and SIGINT: a checkpoint, exit 143 and 130, then the resumed run matches (also for a
/// run on 2 ranks resumed on 3); the refusals
/// of a corrupt, truncated or foreign checkpoint, and `--overwrite`.
#[cfg(unix)]
#[test]
fn signals_write_a_checkpoint_and_bad_checkpoints_are_refused() {
    let d = Dir::new("restart-signals");
    let params = PAIR;
    d.write("p.toml", params);
    d.ok(&["run", "p.toml", "-o", "full", "-q"]);
    let reference = outputs(&d, "full");

    let stderr = stop_with(&d, "term", "TERM", 143, &[]);
    assert!(stderr.contains("SIGTERM"), "{stderr}");
    stop_with(&d, "int", "INT", 130, &[]);
    // On ranks: every rank stops at the same step, and the checkpoint resumes on other ranks.
    let stderr = stop_with(&d, "ranks", "TERM", 143, &["--ranks", "2"]);
    assert!(stderr.contains("--resume"), "{stderr}");
    let mid = outputs(&d, "term");
    // Copies of the stopped run for the refusals below.
    for copy in ["flipped", "short", "other", "fresh", "cut"] {
        fs::create_dir(d.join(copy)).unwrap();
        for (n, b) in &mid {
            fs::write(d.join(copy).join(n), b).unwrap();
        }
    }
    d.ok(&["run", "p.toml", "-o", "term", "--resume", "-q"]);
    assert_same(&d, &reference, "term", "after SIGTERM");
    d.ok(&["run", "p.toml", "-o", "int", "-q"]);
    assert_same(&d, &reference, "int", "after SIGINT");
    d.ok(&["run", "p.toml", "-o", "ranks", "-q", "--ranks", "3"]);
    assert_same(
        &d,
        &reference,
        "ranks",
        "after SIGTERM on 2 ranks, resumed on 3",
    );

    // One flipped byte, and a truncated file: refused naming the file; nothing touched.
    let path = d.join("flipped/checkpoint.bin");
    let mut bytes = fs::read(&path).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x10;
    fs::write(&path, &bytes).unwrap();
    let before = outputs(&d, "flipped");
    d.fails(
        &["run", "p.toml", "-o", "flipped"],
        1,
        &["flipped/checkpoint.bin", "corrupt"],
    );
    assert!(
        outputs(&d, "flipped") == before,
        "the refused run touched the folder"
    );
    let path = d.join("short/checkpoint.bin");
    let bytes = fs::read(&path).unwrap();
    fs::write(&path, &bytes[..bytes.len() * 2 / 3]).unwrap();
    d.fails(
        &["run", "p.toml", "-o", "short", "--resume"],
        1,
        &["short/checkpoint.bin", "truncated"],
    );

    // A table shorter than at the checkpoint: refused naming it, nothing cut.
    fs::write(d.join("cut/bound.csv"), "t,").unwrap();
    let before = outputs(&d, "cut");
    d.fails(
        &["run", "p.toml", "-o", "cut"],
        1,
        &["cut/bound.csv", "fewer than", "checkpoint"],
    );
    assert!(
        outputs(&d, "cut") == before,
        "the refused run touched the folder"
    );

    // Other parameters: refused naming the checkpoint and the parameter.
    d.write("q.toml", params.replace("theta = 0.5", "theta = 0.6"));
    let before = outputs(&d, "other");
    d.fails(
        &["run", "q.toml", "-o", "other"],
        1,
        &[
            "other/checkpoint.bin",
            "gravity.theta",
            "0.5",
            "0.6",
            "--overwrite",
        ],
    );
    assert!(
        outputs(&d, "other") == before,
        "the refused run touched the folder"
    );
    // --overwrite starts afresh.
    d.ok(&["run", "q.toml", "-o", "other", "--overwrite", "-q"]);
    assert!(d.read("other/energy.csv").starts_with("step,"));
    assert!(outputs(&d, "other") != before);

    // Another interval between checkpoints is the same run: it resumes.
    d.write(
        "r.toml",
        params.replace("checkpoint_interval = 1e-9", "checkpoint_interval = 1e-6"),
    );
    d.ok(&["run", "r.toml", "-o", "fresh", "-q"]);
    assert_same(&d, &reference, "fresh", "another checkpoint_interval");
    // A finished run started again in its folder: nothing to do, nothing changes.
    d.ok(&["run", "p.toml", "-o", "fresh", "-q"]);
    assert_same(&d, &reference, "fresh", "run again");
    d.ok(&["run", "p.toml", "-o", "fresh", "--overwrite", "-q"]);
    assert_same(&d, &reference, "fresh", "--overwrite");

    // --resume without a checkpoint (in one process and on ranks), and with --overwrite.
    d.fails(
        &["run", "p.toml", "-o", "none", "--resume"],
        1,
        &["none/checkpoint.bin", "no checkpoint to resume from"],
    );
    assert!(!d.exists("none/energy.csv"));
    d.fails(
        &["run", "p.toml", "-o", "fresh", "--resume", "--overwrite"],
        2,
        &["--overwrite"],
    );
    d.fails(
        &["run", "p.toml", "-o", "none", "--resume", "--ranks", "2"],
        1,
        &["none/checkpoint.bin", "no checkpoint to resume from"],
    );
    assert!(!d.exists("none/energy.csv"));
    assert_same(&d, &reference, "fresh", "after the refusals");
    d.assert_no_temp_files();
}

/// `checkpoint_interval = 0` writes no checkpoint, and a bad interval is refused naming the key.
#[test]
fn a_zero_interval_writes_no_checkpoint() {
    let d = Dir::new("restart-off");
    d.write(
        "p.toml",
        common::LATTICE_RUN.replace(
            "output_interval = 0.01",
            "output_interval = 0.01\ncheckpoint_interval = 0",
        ),
    );
    d.ok(&["run", "p.toml", "-o", "out", "-q"]);
    assert!(d.exists("out/out0002.sph") && !d.exists("out/checkpoint.bin"));
    d.write(
        "bad.toml",
        common::LATTICE_RUN.replace(
            "output_interval = 0.01",
            "output_interval = 0.01\ncheckpoint_interval = -5.0",
        ),
    );
    d.fails(
        &["run", "bad.toml", "-o", "bad"],
        1,
        &["run.checkpoint_interval", "-5"],
    );
    assert!(!d.exists("bad"));
}

#[test]
fn a_disruption_killed_and_resumed_writes_the_same_files() {
    let d = killed_and_resumed(
        "restart-disruption",
        DISRUPTION,
        &["out0003.sph", "bound.csv", "debris.csv", "checkpoint.bin"],
        false,
    );
    let bound = fs::read_to_string(d.join("full/bound.csv")).unwrap();
    assert!(
        bound.starts_with("t,remnant,bound_to_point_mass,unbound\n"),
        "{bound}"
    );
    assert_eq!(bound.lines().count(), 5, "{bound}");
}
