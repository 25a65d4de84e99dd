//! Where outputs go: a run folder holding an earlier run is refused (or cleared with
//! `--overwrite`), no command writes over its own input, atomic writes keep modes and links and
//! leave no temporaries, and a closed or broken standard output is an error, never a panic.

mod common;

use common::{assert_no_panic, Dir, BIN};
use std::fs;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use common::LATTICE_RUN as LATTICE;

/// The same run from the particles in `path`.
fn from_file(path: &str) -> String {
    let i = LATTICE.find("[initial]").unwrap();
    format!(
        "{}[initial]\nkind = \"file\"\npath = \"{path}\"\n",
        &LATTICE[..i]
    )
}

fn plummer() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/plummer-10k.txt")
}

/// Every file of `dir/sub` with its content, sorted by name.
fn snapshot_of(d: &Dir, sub: &str) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = fs::read_dir(d.join(sub))
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn run_refuses_a_folder_with_an_earlier_run_and_overwrite_clears_it() {
    let d = Dir::new("places-run");
    d.write("lattice.toml", LATTICE);
    fs::create_dir(d.join("out")).unwrap();
    d.write("out/out0000.sph", "old snapshot");
    d.write("out/out0007.sph", "old snapshot 7");
    d.write("out/energy.csv", "old energy");
    d.write("out/bound.csv", "old bound");
    d.write("out/notes.txt", "keep me");
    d.write("out/outline.sph", "not a snapshot name");
    let before = snapshot_of(&d, "out");
    d.fails(
        &["run", "lattice.toml", "-o", "out"],
        1,
        &[
            "out",
            "earlier run",
            "energy.csv",
            "out0000.sph",
            "--overwrite",
        ],
    );
    assert_eq!(
        snapshot_of(&d, "out"),
        before,
        "the refused run touched out/"
    );

    d.ok(&["run", "lattice.toml", "-o", "out", "--overwrite", "-q"]);
    let files: Vec<String> = snapshot_of(&d, "out").into_iter().map(|(n, _)| n).collect();
    assert_eq!(
        files,
        [
            "energy.csv",
            "notes.txt",
            "out0000.sph",
            "out0001.sph",
            "out0002.sph",
            "outline.sph"
        ]
    );
    assert!(d.read("out/energy.csv").starts_with("step,t,dt,"));
    assert_eq!(d.read("out/notes.txt"), "keep me");
    assert_eq!(d.read("out/outline.sph"), "not a snapshot name");
    starsph::io::sph::read(&d.join("out/out0000.sph")).unwrap();

    // An empty folder that exists is fine.
    fs::create_dir(d.join("empty")).unwrap();
    d.ok(&["run", "lattice.toml", "-o", "empty", "-q"]);
    assert!(d.exists("empty/out0002.sph"));
    d.assert_no_temp_files();
}

#[test]
fn run_never_writes_over_its_input() {
    let d = Dir::new("places-run-input");
    d.write("lattice.toml", LATTICE);
    d.ok(&["run", "lattice.toml", "-o", "first", "-q"]);
    let input = fs::read(d.join("first/out0002.sph")).unwrap();

    // The input is one of the snapshots the run would write in its folder.
    d.write("again.toml", from_file("first/out0002.sph"));
    for extra in [&[][..], &["--overwrite"][..]] {
        let mut args = vec!["run", "again.toml", "-o", "first"];
        args.extend_from_slice(extra);
        d.fails(&args, 1, &["first/out0002.sph", "input", "destroy"]);
        assert_eq!(fs::read(d.join("first/out0002.sph")).unwrap(), input);
        assert!(d.exists("first/out0000.sph") && d.exists("first/energy.csv"));
    }

    // An output there that is a hard link to the input.
    fs::create_dir(d.join("linked")).unwrap();
    fs::hard_link(d.join("first/out0002.sph"), d.join("linked/out0001.sph")).unwrap();
    d.fails(
        &["run", "again.toml", "-o", "linked", "--overwrite"],
        1,
        &["linked/out0001.sph", "first/out0002.sph"],
    );
    assert_eq!(fs::read(d.join("first/out0002.sph")).unwrap(), input);
    assert!(d.exists("linked/out0001.sph"));

    // The input beside the outputs under another name is read, not written.
    fs::create_dir(d.join("beside")).unwrap();
    fs::copy(d.join("first/out0002.sph"), d.join("beside/start.sph")).unwrap();
    d.write("beside.toml", from_file("beside/start.sph"));
    d.ok(&["run", "beside.toml", "-o", "beside", "-q"]);
    assert_eq!(fs::read(d.join("beside/start.sph")).unwrap(), input);
    assert!(d.exists("beside/out0002.sph"));
    d.assert_no_temp_files();
}

#[test]
fn profile_gravity_and_setup_refuse_their_inputs_as_output() {
    let d = Dir::new("places-profile");
    d.write("lattice.toml", LATTICE);
    d.ok(&["run", "lattice.toml", "-o", "run", "-q"]);
    let params = d.read("lattice.toml");
    d.fails(
        &[
            "profile",
            "lattice.toml",
            "run/out0002.sph",
            "-o",
            "lattice.toml",
        ],
        1,
        &["lattice.toml", "is the input", "destroy"],
    );
    assert_eq!(d.read("lattice.toml"), params);
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink("lattice.toml", d.join("alias.toml")).unwrap();
        d.fails(
            &[
                "profile",
                "lattice.toml",
                "run/out0002.sph",
                "-o",
                "alias.toml",
            ],
            1,
            &["alias.toml", "lattice.toml"],
        );
        assert_eq!(d.read("lattice.toml"), params);
    }
    let snap = fs::read(d.join("run/out0002.sph")).unwrap();
    d.fails(
        &[
            "profile",
            "lattice.toml",
            "run/out0002.sph",
            "-o",
            "run/./out0002.sph",
        ],
        1,
        &["run/out0002.sph"],
    );
    assert_eq!(fs::read(d.join("run/out0002.sph")).unwrap(), snap);
    d.ok(&[
        "profile",
        "lattice.toml",
        "run/out0002.sph",
        "-o",
        "profile.txt",
        "-q",
    ]);

    common::generate(&d, 200, "cloud.txt");
    let cloud = d.read("cloud.txt");
    d.fails(
        &["gravity", "cloud.txt", "-o", "cloud.txt"],
        1,
        &["cloud.txt", "input"],
    );
    d.fails(
        &["gravity", "cloud.txt", "-o", "./cloud.txt"],
        1,
        &["cloud.txt", "input"],
    );
    assert_eq!(d.read("cloud.txt"), cloud, "gravity touched its input");
    d.fails(
        &[
            "setup",
            "collision",
            "cloud.txt",
            "cloud.txt",
            "--circular",
            "--separation",
            "3",
            "-o",
            "cloud.txt",
        ],
        1,
        &["cloud.txt", "input"],
    );
    assert_eq!(
        d.read("cloud.txt"),
        cloud,
        "setup collision touched its input"
    );
    // `density -o INPUT` rewrites the table in place (it is read whole first).
    d.ok(&["density", "cloud.txt", "-o", "./cloud.txt", "-q"]);
    assert!(d.read("cloud.txt").starts_with("# x y z m h rho nn\n"));
    d.assert_no_temp_files();
}

#[cfg(unix)]
#[test]
fn outputs_keep_their_mode_and_links_and_stale_temporaries_go() {
    use std::os::unix::fs::PermissionsExt;
    let d = Dir::new("places-atomic");
    common::generate(&d, 200, "cloud.txt");
    d.write("private.txt", "old");
    fs::set_permissions(d.join("private.txt"), fs::Permissions::from_mode(0o600)).unwrap();
    d.ok(&["density", "cloud.txt", "-o", "private.txt", "-q"]);
    let meta = fs::metadata(d.join("private.txt")).unwrap();
    assert_eq!(meta.permissions().mode() & 0o777, 0o600);
    assert!(d.read("private.txt").starts_with("# x y z m h rho nn\n"));

    fs::create_dir(d.join("store")).unwrap();
    d.write("store/table.txt", "old");
    std::os::unix::fs::symlink("store/table.txt", d.join("table.txt")).unwrap();
    d.ok(&["density", "cloud.txt", "-o", "table.txt", "-q"]);
    assert!(fs::symlink_metadata(d.join("table.txt"))
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(d
        .read("store/table.txt")
        .starts_with("# x y z m h rho nn\n"));

    // The temporaries of a killed write (a pid above Linux's largest pid_max) are removed.
    if cfg!(target_os = "linux") {
        d.write(".result.txt.tmp-4194399-0", "a killed write");
        d.write(".result.txt.tmp-4194399-12", "another");
        d.ok(&["density", "cloud.txt", "-o", "result.txt", "-q"]);
        assert!(d.exists("result.txt"));
    }
    d.assert_no_temp_files();
}

/// `starsph ARGS` through `sh -c SCRIPT` (the binary is `$0`): returns the script's standard
/// output and error.
fn shell(d: &Dir, script: &str, args: &[&str]) -> (String, String) {
    let out = Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(BIN)
        .args(args)
        .current_dir(&d.path)
        .output()
        .expect("cannot start sh");
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[cfg(unix)]
#[test]
fn closed_or_broken_standard_output_is_an_error_not_a_panic() {
    let d = Dir::new("places-pipes");
    let input = plummer();
    let input = input.to_str().unwrap();

    // Both streams into a pipe whose reader has gone: exit 141, not a panic (101).
    let (status, _) = shell(
        &d,
        r#"exec 3>&1; { "$0" density "$1" 2>&1; echo "status $?" >&3; } | head -c 0"#,
        &[input],
    );
    assert_eq!(status.trim(), "status 141");

    // Standard output's reader gone, standard error kept.
    let mut child = Command::new(BIN)
        .args(["density", input])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert_no_panic(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "{stderr}");
    assert!(
        stderr.contains("error: cannot write to standard output"),
        "{stderr}"
    );

    // Standard output closed: an error before any work, exit 1.
    d.write("tiny.toml", LATTICE);
    for args in [
        &["density", input][..],
        &["gravity", input][..],
        &["bench", "density", "-N", "2000", "--repeat", "1"][..],
    ] {
        let mut a = vec!["-q"];
        a.extend_from_slice(args);
        let (status, stderr) = shell(&d, r#""$0" "$@" >&-; echo "status $?""#, &a);
        assert_eq!(status.trim(), "status 1", "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(
            stderr.contains("standard output") && stderr.contains("closed"),
            "{args:?}: {stderr}"
        );
    }
    // A shell's `> /dev/null` is a deliberate sink, not a closed stream.
    let (status, stderr) = shell(
        &d,
        r#""$0" -q density "$1" > /dev/null; echo "status $?""#,
        &[input],
    );
    assert_eq!(status.trim(), "status 0", "{stderr}");
    // Standard error closed: the work is done and the exit status kept.
    let (status, _) = shell(
        &d,
        r#""$0" density "$1" -o out.txt 2>&-; echo "status $?""#,
        &[input],
    );
    assert_eq!(status.trim(), "status 0");
    assert!(d.exists("out.txt"));
    let (status, _) = shell(
        &d,
        r#""$0" density missing.txt 2>&-; echo "status $?""#,
        &[],
    );
    assert_eq!(status.trim(), "status 1");
}

/// SIGTERM and SIGINT during a run: exit 143 and 130 and no temporary file left. (Whether the
/// signal lands during a write is up to the timing; what is checked holds either way.)
#[cfg(unix)]
#[test]
fn signals_stop_a_run_without_leaving_temporaries() {
    let d = Dir::new("places-signals");
    // A run that takes far longer than the test waits: many snapshots, so that writes are often
    // in progress.
    d.write(
        "long.toml",
        LATTICE
            .replace(
                "end_time = 0.02",
                "end_time = 1000.0\nmax_steps = 100000000\nmax_snapshots = 100000000",
            )
            .replace("output_interval = 0.01", "output_interval = 0.0001"),
    );
    for (signal, code) in [("TERM", 143), ("INT", 130)] {
        let out = format!("out-{signal}");
        let mut child = Command::new(BIN)
            .args(["run", "long.toml", "-o", &out, "-q"])
            .current_dir(&d.path)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Wait for the third snapshot (the run is under way and writing).
        let third = d.join(&out).join("out0002.sph");
        while !third.exists() {
            if let Some(status) = child.try_wait().unwrap() {
                panic!("the run ended early: {status:?}");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let kill = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let output = child.wait_with_output().unwrap();
        assert_no_panic(&output);
        assert_eq!(
            output.status.code(),
            Some(code),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        let tmp: Vec<String> = fs::read_dir(d.join(&out))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp-"))
            .collect();
        assert!(tmp.is_empty(), "temporaries left: {tmp:?}");
    }
}
