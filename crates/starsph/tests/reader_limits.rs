//! The readers' limits (`starsph::io::limits`): endless and huge inputs fail fast with an error
//! naming the file and line, a `.sph` header's particle count reserves nothing the file does not
//! hold, headers are checked in linear time, and the line-ending rules (BOM skipped, CRLF
//! accepted, CR alone rejected) and bounded error messages hold for every text reader.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};

use starsph::io::limits::{MAX_COLUMNS, MAX_LINE_BYTES, MAX_PARAMETER_FILE_BYTES};
use starsph::io::sph::{self, SphHeader, SphSnapshot};
use starsph::io::{self, text};
use starsph::params::RunParameters;
use starsph::setup::star::{read_mesa, read_table};
use starsph::{Error, Particles};

/// A global allocator that records, on threads that ask for it, the largest single allocation.
struct Tracking;

thread_local! {
    static TRACK: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn record(size: usize) {
    if TRACK.with(Cell::get) {
        LARGEST.with(|l| l.set(l.get().max(size)));
    }
}

unsafe impl GlobalAlloc for Tracking {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record(layout.size());
        System.alloc(layout)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        record(layout.size());
        System.alloc_zeroed(layout)
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record(new_size);
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Tracking = Tracking;

/// `f`'s result and the largest single allocation it made on this thread.
fn largest_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    LARGEST.with(|l| l.set(0));
    TRACK.with(|t| t.set(true));
    let out = f();
    TRACK.with(|t| t.set(false));
    (out, LARGEST.with(Cell::get))
}

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("starsph-limits-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn write(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The path, line and message of an [`Error::Parse`].
fn parse_error(e: &Error) -> (&Path, usize, &str) {
    match e {
        Error::Parse {
            path,
            line,
            message,
        } => (path, *line, message),
        other => panic!("expected Error::Parse, got {other:?}"),
    }
}

fn mesa_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/polytrope_n3.data")
}

fn sod_parameters() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/sod/sod.toml")
}

const TABLE: &str = "# x y z m h\n0 0 0 1 0.5\n1 0.5 0.25 2 0.5\n-1 2 3 0.5 1\n";
const PROFILE: &str = "# r rho P\n0 1 1\n0.5 0.5 0.3\n1 0 0\n";

/// The line-length error of every text reader, naming the file and line 1.
fn assert_line_too_long(e: &Error, path: &Path, line: usize) {
    let (p, l, message) = parse_error(e);
    assert_eq!((p, l), (path, line), "{e}");
    assert_eq!(
        message,
        format!("the line is longer than {MAX_LINE_BYTES} bytes, the most a line may have"),
        "{e}"
    );
}

#[test]
fn dev_zero_fails_fast_with_the_line_length_error() {
    let zero = Path::new("/dev/zero");
    if !zero.exists() {
        eprintln!("no /dev/zero; skipped");
        return;
    }
    assert_line_too_long(&text::read(zero).unwrap_err(), zero, 1);
    assert_line_too_long(&io::read_input(zero).unwrap_err(), zero, 1);
    assert_line_too_long(&read_table(zero, 5.0 / 3.0).unwrap_err(), zero, 1);
    assert_line_too_long(&read_mesa(zero).unwrap_err(), zero, 1);
    match RunParameters::read(zero) {
        Err(Error::File { path, message }) => {
            assert_eq!(path, zero);
            assert!(
                message.contains(&format!("larger than {MAX_PARAMETER_FILE_BYTES} bytes")),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
    // As a snapshot: the first length marker is 0, not 164.
    match sph::read(zero) {
        Err(Error::Record {
            path,
            record,
            message,
        }) => {
            assert_eq!((path.as_path(), record), (zero, 1));
            assert!(message.contains("says 0 bytes, expected 164"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_two_mib_line_is_rejected_naming_its_line() {
    let dir = TempDir::new("long-line");
    let mut bytes = b"# x y z m\n1 2 3 4\n".to_vec();
    bytes.resize(bytes.len() + (2 << 20), b'7');
    bytes.extend_from_slice(b"\n1 2 3 4\n");
    let path = dir.write("long.txt", &bytes);
    assert_line_too_long(&text::read(&path).unwrap_err(), &path, 3);
    let path = dir.write("long-profile.txt", &bytes);
    assert_line_too_long(&read_table(&path, 5.0 / 3.0).unwrap_err(), &path, 3);
    // A line of exactly the limit is read (and fails only for what it holds).
    let mut bytes = b"# x y z m\n".to_vec();
    bytes.resize(bytes.len() + MAX_LINE_BYTES - 7, b' ');
    bytes.extend_from_slice(b"1 2 3 4\n");
    let path = dir.write("at-limit.txt", &bytes);
    let table = text::read(&path).unwrap();
    assert_eq!(table.particles.position, [[1.0, 2.0, 3.0]]);
    assert_eq!(table.lines, [2]);
}

#[test]
fn huge_headers_are_rejected_fast_by_the_column_limit() {
    let dir = TempDir::new("columns");
    // 10⁶ columns within the line limit: 999 999 commas.
    let mut header = b"#".to_vec();
    header.resize(header.len() + 999_999, b',');
    header.extend_from_slice(b"\n1 2 3 4\n");
    let path = dir.write("million.txt", &header);
    let e = text::read(&path).unwrap_err();
    let (p, line, message) = parse_error(&e);
    assert_eq!((p, line), (path.as_path(), 1));
    assert_eq!(
        message,
        format!("the header names more than {MAX_COLUMNS} columns, the most a table may have")
    );
    let path = dir.write("million-profile.txt", &header);
    let e = read_table(&path, 5.0 / 3.0).unwrap_err();
    assert!(parse_error(&e).2.contains("more than 4096 columns"), "{e}");
    // 10⁶ named columns are longer than a line may be.
    let names: String = (0..1_000_000).map(|k| format!(" c{k}")).collect();
    let path = dir.write("named.txt", format!("#{names}\n").as_bytes());
    assert_line_too_long(&text::read(&path).unwrap_err(), &path, 1);

    // 4000 distinct columns and a duplicate: found (in linear time) and named.
    let mut names: Vec<String> = ["x", "y", "z", "m"].map(String::from).to_vec();
    names.extend((0..4000).map(|k| format!("extra{k}")));
    names.push("extra1234".to_string());
    let path = dir.write("dup.txt", format!("# {}\n", names.join(" ")).as_bytes());
    let e = text::read(&path).unwrap_err();
    let (_, line, message) = parse_error(&e);
    assert_eq!(line, 1);
    assert_eq!(message, "duplicate column name `extra1234` in the header");
    // 4096 columns are accepted.
    let names: Vec<String> = (0..MAX_COLUMNS - 4)
        .map(|k| format!("c{k}"))
        .chain(["x", "y", "z", "m"].map(String::from))
        .collect();
    let values = vec!["1"; MAX_COLUMNS].join(" ");
    let path = dir.write(
        "wide.txt",
        format!("# {}\n{values}\n", names.join(" ")).as_bytes(),
    );
    assert_eq!(text::read(&path).unwrap().columns.len(), MAX_COLUMNS);

    // A MESA profile whose column names go past the limit.
    let good = std::fs::read_to_string(mesa_fixture()).unwrap();
    let mut lines: Vec<String> = good.lines().map(str::to_string).collect();
    lines[5].push_str(&" extra".repeat(MAX_COLUMNS));
    let path = dir.write("wide.data", (lines.join("\n") + "\n").as_bytes());
    let e = read_mesa(&path).unwrap_err();
    let (_, line, message) = parse_error(&e);
    assert_eq!(line, 6, "{e}");
    assert!(message.contains("more than 4096 columns"), "{e}");
}

/// A header record claiming `ntot` particles (no cooling), without any particle record.
fn header_only(ntot: i32) -> Vec<u8> {
    let dir = TempDir::new(&format!("header-{ntot}"));
    let path = dir.0.join("one.sph");
    let snap = SphSnapshot {
        header: SphHeader::default(),
        particles: Particles::new(),
        cooling: None,
    };
    sph::write(&path, &snap).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.truncate(4 + 164 + 4);
    bytes[4..8].copy_from_slice(&ntot.to_le_bytes());
    bytes
}

#[test]
fn a_sparse_sph_claiming_two_to_the_31_particles_reserves_nothing_big() {
    let dir = TempDir::new("sparse");
    let path = dir.write("sparse.sph", &header_only(i32::MAX));
    // As long as the header says: 2³¹ − 1 records of 148 bytes, a final record — all holes.
    let full = 172 + (i32::MAX as u64) * 148 + 12;
    let file = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    if file.set_len(full).is_err() {
        eprintln!("this file system has no sparse files of {full} bytes; skipped");
        return;
    }
    drop(file);
    let (result, largest) = largest_allocation(|| sph::read(&path));
    match result {
        Err(Error::Record {
            path: p,
            record,
            message,
        }) => {
            assert_eq!((p, record), (path.clone(), 2));
            assert!(
                message.contains("particle record length marker says 0 bytes, expected 140"),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(largest < 8 << 20, "largest allocation {largest} bytes");

    // Truncated to a megabyte of holes: the same error, as little memory.
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(1 << 20)
        .unwrap();
    let (result, largest) = largest_allocation(|| sph::read(&path));
    assert!(
        matches!(result, Err(Error::Record { record: 2, .. })),
        "{result:?}"
    );
    assert!(largest < 8 << 20, "largest allocation {largest} bytes");

    // Only the header: the file ends before record 2.
    let path = dir.write("short.sph", &header_only(i32::MAX));
    match sph::read(&path) {
        Err(Error::Record {
            record, message, ..
        }) => {
            assert_eq!(record, 2);
            assert!(
                message.contains("file ends before the particle record"),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
}

/// A snapshot of `n` particles with distinct values.
fn sample_snapshot(n: usize) -> SphSnapshot {
    let mut p = Particles::new();
    for i in 0..n {
        let x = i as f64;
        p.position.push([x, 2.0 * x, -x]);
        p.velocity.push([0.5 * x, 0.0, 1.0]);
        p.acceleration.push([0.0, x, 0.0]);
        p.mass.push(1.0 + x);
        p.smoothing_length.push(0.1 + x);
        p.density.push(3.0 + x);
        p.internal_energy.push(4.0 + x);
        p.internal_energy_rate.push(-x);
        p.potential.push(-1.0 - x);
        p.mean_molecular_weight.push(0.6);
        p.star.push((i % 2) as i32);
        p.velocity_divergence.push(0.25 * x);
        p.neighbour_count.push(0);
    }
    SphSnapshot {
        header: SphHeader::default(),
        particles: p,
        cooling: None,
    }
}

#[test]
fn sph_reads_grow_with_the_records() {
    let dir = TempDir::new("grow");
    // More particles than are reserved before the first record: the growth keeps every one.
    let snap = sample_snapshot(70_000);
    let path = dir.0.join("big.sph");
    sph::write(&path, &snap).unwrap();
    assert_eq!(sph::read(&path).unwrap(), snap);
}

#[test]
fn sph_and_text_read_through_a_pipe() {
    let dir = TempDir::new("pipe");
    let snap = sample_snapshot(5);
    let file = dir.0.join("five.sph");
    sph::write(&file, &snap).unwrap();
    let bytes = std::fs::read(&file).unwrap();
    let fifo = dir.0.join("pipe");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if !matches!(made, Ok(s) if s.success()) {
        eprintln!("mkfifo not available; skipped");
        return;
    }
    let feed = |content: Vec<u8>| {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::write(&fifo, content).unwrap())
    };
    let writer = feed(bytes.clone());
    assert_eq!(sph::read(&fifo).unwrap(), snap);
    writer.join().unwrap();
    // Cut short, and with data after the final record.
    let writer = feed(bytes[..bytes.len() - 6].to_vec());
    let e = sph::read(&fifo).unwrap_err();
    assert!(matches!(e, Error::Record { record: 7, .. }), "{e}");
    writer.join().unwrap();
    let mut extra = bytes.clone();
    extra.extend_from_slice(b"junk");
    let writer = feed(extra);
    match sph::read(&fifo) {
        Err(Error::Record {
            record, message, ..
        }) => {
            assert_eq!(record, 8);
            assert!(
                message.starts_with("4 bytes of unexpected data"),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
    writer.join().unwrap();
    // Nothing at all.
    let writer = feed(Vec::new());
    assert!(
        matches!(sph::read(&fifo), Err(Error::File { message, .. }) if message == "empty file")
    );
    writer.join().unwrap();
    // A text table.
    let writer = feed(TABLE.as_bytes().to_vec());
    let piped = text::read(&fifo).unwrap();
    writer.join().unwrap();
    let path = dir.write("t.txt", TABLE.as_bytes());
    assert_eq!(piped.particles, text::read(&path).unwrap().particles);
}

fn with_bom(s: &str) -> Vec<u8> {
    let mut b = b"\xEF\xBB\xBF".to_vec();
    b.extend_from_slice(s.as_bytes());
    b
}

#[test]
fn a_byte_order_mark_is_skipped() {
    let dir = TempDir::new("bom");
    let plain = text::read(&dir.write("plain.txt", TABLE.as_bytes())).unwrap();
    let bom = text::read(&dir.write("bom.txt", &with_bom(TABLE))).unwrap();
    assert_eq!(bom, plain);
    assert_eq!(bom.particles.len(), 3);

    let plain = read_table(&dir.write("p.txt", PROFILE.as_bytes()), 5.0 / 3.0).unwrap();
    let bom = read_table(&dir.write("pb.txt", &with_bom(PROFILE)), 5.0 / 3.0).unwrap();
    assert_eq!(bom, plain);

    let good = std::fs::read_to_string(mesa_fixture()).unwrap();
    let bom = read_mesa(&dir.write("bom.data", &with_bom(&good))).unwrap();
    assert_eq!(bom, read_mesa(&mesa_fixture()).unwrap());

    let toml = std::fs::read_to_string(sod_parameters()).unwrap();
    let bom = RunParameters::read(&dir.write("bom.toml", &with_bom(&toml))).unwrap();
    assert_eq!(bom, RunParameters::read(&sod_parameters()).unwrap());

    // Only at the start: a BOM on line 2 is text before the header.
    let e = text::read(&dir.write("late.txt", &[b"\n".to_vec(), with_bom(TABLE)].concat()))
        .unwrap_err();
    assert_eq!(parse_error(&e).1, 2, "{e}");
}

#[test]
fn crlf_is_accepted_and_cr_alone_rejected() {
    let dir = TempDir::new("cr");
    let crlf = |s: &str| s.replace('\n', "\r\n");
    let cr = |s: &str| s.replace('\n', "\r");

    let plain = text::read(&dir.write("plain.txt", TABLE.as_bytes())).unwrap();
    assert_eq!(
        text::read(&dir.write("crlf.txt", crlf(TABLE).as_bytes())).unwrap(),
        plain
    );
    let plain = read_table(&dir.write("p.txt", PROFILE.as_bytes()), 5.0 / 3.0).unwrap();
    let p = dir.write("pcrlf.txt", crlf(PROFILE).as_bytes());
    assert_eq!(read_table(&p, 5.0 / 3.0).unwrap(), plain);
    let good = std::fs::read_to_string(mesa_fixture()).unwrap();
    let p = dir.write("crlf.data", crlf(&good).as_bytes());
    assert_eq!(read_mesa(&p).unwrap(), read_mesa(&mesa_fixture()).unwrap());
    let toml = std::fs::read_to_string(sod_parameters()).unwrap();
    let p = dir.write("crlf.toml", crlf(&toml).as_bytes());
    assert_eq!(
        RunParameters::read(&p).unwrap(),
        RunParameters::read(&sod_parameters()).unwrap()
    );

    let assert_cr_only = |e: Error, path: &Path| {
        let (p, line, message) = parse_error(&e);
        assert_eq!((p, line), (path, 1), "{e}");
        assert!(message.contains("CR-only line endings"), "{e}");
    };
    let p = dir.write("cr.txt", cr(TABLE).as_bytes());
    assert_cr_only(text::read(&p).unwrap_err(), &p);
    let p = dir.write("cr-profile.txt", cr(PROFILE).as_bytes());
    assert_cr_only(read_table(&p, 5.0 / 3.0).unwrap_err(), &p);
    let p = dir.write("cr.toml", cr(&toml).as_bytes());
    assert_cr_only(RunParameters::read(&p).unwrap_err(), &p);
    // The MESA reader, too.
    let p = dir.write("cr.data", cr(&good).as_bytes());
    let e = read_mesa(&p).unwrap_err();
    assert!(parse_error(&e).2.contains("CR-only line endings"), "{e}");
}

#[test]
fn overlong_fields_and_names_are_shortened_in_messages() {
    let dir = TempDir::new("long-field");
    let long = "9".repeat(100_000) + "x";
    let p = dir.write("field.txt", format!("# x y z m\n1 2 3 {long}\n").as_bytes());
    let e = text::read(&p).unwrap_err();
    let (_, line, message) = parse_error(&e);
    assert_eq!(line, 2);
    assert!(message.starts_with("column m: `9999"), "{message}");
    assert!(message.contains("…"), "{message}");
    assert!(message.chars().count() < 100, "{message}");

    let name = "n".repeat(100_000);
    let p = dir.write("name.txt", format!("# x y z {name}\n1 2 3 4\n").as_bytes());
    let e = text::read(&p).unwrap_err();
    let message = parse_error(&e).2;
    assert!(message.starts_with("header lacks column m"), "{message}");
    assert!(message.chars().count() < 120, "{message}");

    let p = dir.write("dup.txt", format!("# x y z m {name} {name}\n").as_bytes());
    let message = text::read(&p).unwrap_err().to_string();
    assert!(message.contains("duplicate column name `nnnn"), "{message}");
    assert!(message.len() < 200, "{message}");

    let many: String = (0..4000).map(|k| format!(" c{k}")).collect();
    let p = dir.write("many.txt", format!("#{many}\n").as_bytes());
    let message = text::read(&p).unwrap_err().to_string();
    assert!(message.contains("(4000 names)"), "{message}");
    assert!(message.len() < 400, "{message}");

    let p = dir.write("profile.txt", format!("# r rho P\n0 1 {long}\n").as_bytes());
    let message = read_table(&p, 5.0 / 3.0).unwrap_err().to_string();
    assert!(
        message.contains("column P") && message.contains("…"),
        "{message}"
    );
    assert!(message.len() < 200, "{message}");
    let p = dir.write("profile-names.txt", format!("# r {name}\n").as_bytes());
    let message = read_table(&p, 5.0 / 3.0).unwrap_err().to_string();
    assert!(message.contains("no density column"), "{message}");
    assert!(message.len() < 300, "{message}");
}
