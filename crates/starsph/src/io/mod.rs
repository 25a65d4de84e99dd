//! Snapshot input and output.
//!
//! Formats (byte layouts in `docs/FORMATS.md`):
//!
//! | format | module | read | write | FORMATS.md |
//! |---|---|---|---|---|
//! | StarSmasher `out*.sph` (Fortran unformatted, little-endian) | [`sph`] | [`sph::read`] | [`sph::write`] | §1 |
//! | plain text table, first comment line names the columns | [`text`] | [`text::read`] | [`text::write_density_table`] | §3 |
//! | HDF5 in GADGET's layout, read by yt (feature `hdf5`) | `hdf5` | `hdf5::read` | `hdf5::write` | §2 |
//!
//! [`read_input`] picks the reader from the file name ([`Format::from_path`], and [`is_hdf5`] for
//! `.hdf5`/`.h5`, read only in a build with the feature `hdf5`); [`read_snapshot`] reads a
//! `.sph` or HDF5 snapshot with its header. Every writer goes
//! through [`atomic_write`], so a failed or interrupted write never leaves a half-written file under
//! the final name; [`check_not_input`] keeps a command from writing over one of its own inputs.
//! Every reader works within the limits of [`limits`] (line length, column count, file size), so
//! that no input makes it hang or exhaust memory.

#[cfg(feature = "hdf5")]
pub mod hdf5;
pub mod limits;
pub mod sph;
pub mod text;

use std::fs::{File, Permissions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};

use crate::error::{Error, Result};
use crate::particles::Particles;

pub use sph::{Cooling, SphHeader, SphSnapshot};

/// Buffer size of the writers and readers (1 MiB).
const BUFFER_BYTES: usize = 1 << 20;

/// Writes a file atomically: `f` writes into a temporary file in the same directory as `path`
/// (named `.<name>.tmp-<pid>-<k>`, `k` counting this process's writes), which is flushed, synced and then renamed over `path`.
///
/// On any error the temporary file is removed, an existing file at `path` is left untouched, and
/// the error is returned as [`Error::Io`] naming `path`.
///
/// - A `path` that is a symbolic link is written through: the link is followed to its final
///   target, and the temporary file is made and renamed beside that target, so the link stays a
///   link and the target gets the new content.
/// - When the file being replaced exists, the replacement gets its permission bits (the mode of a
///   0600 file stays 0600; the temporary file is never more open than that while it is written).
///   Its owner is not copied: the replacement belongs to the user writing it.
/// - Temporary files of this output left by a process that no longer runs (a write that was
///   killed) are removed before writing; on Linux a process is taken as gone when `/proc/<pid>`
///   does not exist.
/// - Each temporary file is recorded while it exists, so that [`remove_temporaries`] (called
///   from a signal handler's thread) can delete it when the process is interrupted.
/// - A `path` that exists and is neither a regular file nor a directory (`/dev/null`,
///   `/dev/stdout`, a named pipe) is written in place instead: renaming over it would replace the
///   device.
pub fn atomic_write<F>(path: &Path, f: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let target = final_target(path).map_err(|source| Error::io(path, source))?;
    let existing = std::fs::metadata(&target).ok();
    // A target that exists and is not a regular file (`/dev/null`, `/dev/stdout`, a fifo) is
    // written in place: renaming over it would replace the device with a file.
    if let Some(meta) = &existing {
        if !meta.is_file() && !meta.is_dir() {
            let result = File::options().write(true).open(&target).and_then(|file| {
                let mut w = BufWriter::with_capacity(BUFFER_BYTES, file);
                f(&mut w)?;
                w.flush()
            });
            return result.map_err(|source| Error::io(path, source));
        }
    }
    let permissions = existing.filter(|m| m.is_file()).map(|m| m.permissions());
    remove_stale_temporaries(&target);
    let tmp = temp_path(&target)?;
    let result = write_and_rename(&tmp, &target, permissions, f);
    if result.is_err() {
        // The temporary file may or may not exist at this point; either way it must not remain.
        let _ = std::fs::remove_file(&tmp);
    }
    forget_temporary(&tmp);
    result.map_err(|source| Error::io(path, source))
}

/// Writes a file atomically through a library that opens the file by its name (the HDF5
/// library): the temporary file of [`atomic_write`] (same name, same record for
/// [`remove_temporaries`], same permission bits as the file it replaces, same removal of stale
/// temporaries) is created empty, `f` writes it by path, and it is then synced and renamed over
/// `path`. On any error the temporary file is removed and an existing file at `path` is left
/// untouched.
///
/// A `path` that exists and is neither a regular file nor a directory (`/dev/stdout`, a named
/// pipe) cannot be written this way and gives [`Error::File`].
#[cfg_attr(not(feature = "hdf5"), allow(dead_code))]
pub(crate) fn atomic_write_by_name<F>(path: &Path, f: F) -> Result<()>
where
    F: FnOnce(&Path) -> Result<()>,
{
    let target = final_target(path).map_err(|source| Error::io(path, source))?;
    let existing = std::fs::metadata(&target).ok();
    if existing
        .as_ref()
        .is_some_and(|m| !m.is_file() && !m.is_dir())
    {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "this format can only be written to a regular file, not a device or pipe"
                .to_string(),
        });
    }
    let permissions = existing.filter(|m| m.is_file()).map(|m| m.permissions());
    remove_stale_temporaries(&target);
    let tmp = temp_path(&target)?;
    let result = create_temporary(&tmp, permissions.as_ref())
        .map_err(|source| Error::io(path, source))
        .and_then(|file| {
            drop(file);
            f(&tmp)
        })
        .and_then(|()| {
            File::open(&tmp)
                .and_then(|file| file.sync_all())
                .and_then(|()| std::fs::rename(&tmp, &target))
                .map_err(|source| Error::io(path, source))
        });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    forget_temporary(&tmp);
    result
}

/// Most symbolic links followed from one output path (as Linux's `MAXSYMLINKS`).
const MAX_LINKS: usize = 40;

/// `path` with every symbolic link at its last component followed: the file a write through
/// `path` lands in (which need not exist yet: a dangling link gives the missing target).
fn final_target(path: &Path) -> std::io::Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = std::fs::read_link(&p)?;
                p = match p.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            _ => return Ok(p),
        }
    }
    Err(std::io::Error::other(format!(
        "more than {MAX_LINKS} symbolic links to follow"
    )))
}

/// The temporary files of [`atomic_write`] that exist now, and whether [`remove_temporaries`]
/// has run (after which no new temporary file is made).
struct InFlight {
    paths: Vec<PathBuf>,
    stopping: bool,
}

static IN_FLIGHT: Mutex<InFlight> = Mutex::new(InFlight {
    paths: Vec::new(),
    stopping: false,
});

fn in_flight() -> std::sync::MutexGuard<'static, InFlight> {
    // A writer that panicked leaves the list as it was, which is still right.
    IN_FLIGHT.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Creates the temporary file `tmp` (it must not exist) and records it. With `permissions`, the
/// file gets them before anything is written into it (and is created 0600 on Unix until then).
fn create_temporary(tmp: &Path, permissions: Option<&Permissions>) -> std::io::Result<File> {
    let mut list = in_flight();
    if list.stopping {
        return Err(std::io::Error::new(
            std::io::ErrorKind::Interrupted,
            "the process is stopping on a signal",
        ));
    }
    let mut options = File::options();
    options.write(true).create_new(true);
    #[cfg(unix)]
    if permissions.is_some() {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let file = options.open(tmp)?;
    list.paths.push(tmp.to_path_buf());
    drop(list);
    if let Some(p) = permissions {
        file.set_permissions(p.clone())?;
    }
    Ok(file)
}

/// Drops `tmp` from the record of temporary files (it was renamed or removed).
fn forget_temporary(tmp: &Path) {
    in_flight().paths.retain(|p| p != tmp);
}

/// Removes every temporary file that [`atomic_write`] has open in this process and makes later
/// writes fail instead of creating new ones; returns how many files it removed. Meant for a
/// process that is about to exit on SIGINT or SIGTERM (call it from an ordinary thread that
/// waits for the signal, not from inside a signal handler, as it takes a lock).
pub fn remove_temporaries() -> usize {
    let mut list = in_flight();
    list.stopping = true;
    list.paths
        .drain(..)
        .filter(|p| std::fs::remove_file(p).is_ok())
        .count()
}

/// Whether process `pid` is known not to run: on Linux, `/proc/<pid>` is missing while `/proc`
/// is mounted. Elsewhere nothing is known, and temporary files are left alone.
fn process_is_gone(pid: u32) -> bool {
    cfg!(target_os = "linux")
        && Path::new("/proc/self").exists()
        && !Path::new("/proc").join(pid.to_string()).exists()
}

/// Removes the temporary files `.<name>.tmp-<pid>-<k>` of `target` whose process no longer runs
/// (and those of this process's id that this process is not writing: they come from an earlier
/// process with the same id). Best effort: a file that cannot be removed is left.
fn remove_stale_temporaries(target: &Path) {
    let Some(name) = target.file_name().and_then(|n| n.to_str()) else {
        return;
    };
    let Ok(entries) = std::fs::read_dir(folder_of(target)) else {
        return;
    };
    let prefix = format!(".{name}.tmp-");
    let own = std::process::id();
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(pid) = file_name
            .to_str()
            .and_then(|s| s.strip_prefix(&prefix))
            .and_then(temporary_pid)
        else {
            continue;
        };
        let path = target.with_file_name(&file_name);
        let stale = if pid == own {
            !in_flight().paths.contains(&path)
        } else {
            process_is_gone(pid)
        };
        if stale && entry.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::remove_file(&path);
        }
    }
}

/// The process id in the tail `<pid>-<k>` of a temporary file's name (both decimal numbers).
fn temporary_pid(tail: &str) -> Option<u32> {
    let (pid, k) = tail.split_once('-')?;
    let decimal = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if decimal(pid) && decimal(k) {
        pid.parse().ok()
    } else {
        None
    }
}

/// `.<name>.tmp-<pid>-<k>` beside `path`; `k` keeps two threads writing the same file apart.
fn temp_path(path: &Path) -> Result<PathBuf> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static WRITES: AtomicU64 = AtomicU64::new(0);
    let name = path.file_name().ok_or_else(|| Error::File {
        path: path.to_path_buf(),
        message: "output path does not name a file".to_string(),
    })?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(
        ".tmp-{}-{}",
        std::process::id(),
        WRITES.fetch_add(1, Ordering::Relaxed)
    ));
    Ok(path.with_file_name(tmp_name))
}

fn write_and_rename<F>(
    tmp: &Path,
    path: &Path,
    permissions: Option<Permissions>,
    f: F,
) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let file = create_temporary(tmp, permissions.as_ref())?;
    let mut w = BufWriter::with_capacity(BUFFER_BYTES, file);
    f(&mut w)?;
    w.flush()?;
    let file = w.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    drop(file);
    std::fs::rename(tmp, path)
}

/// The path `p` will be known by once it exists: canonical when it exists, else its folder's
/// canonical path joined with its name (symbolic links at the end followed first). `None` when
/// the folder does not exist either.
fn canonical_output(p: &Path) -> Option<PathBuf> {
    let p = final_target(p).ok()?;
    if let Ok(c) = std::fs::canonicalize(&p) {
        return Some(c);
    }
    let name = p.file_name()?;
    Some(std::fs::canonicalize(folder_of(&p)).ok()?.join(name))
}

/// The folder a file `p` is in: its parent, or `.` for a bare name.
fn folder_of(p: &Path) -> &Path {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// Whether `a` and `b` are the same file: same canonical path, or (on Unix) the same device and
/// inode, which also catches hard links.
fn same_file(a: &Path, b: &Path) -> bool {
    if let (Some(ca), Some(cb)) = (canonical_output(a), canonical_output(b)) {
        if ca == cb {
            return true;
        }
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return ma.dev() == mb.dev() && ma.ino() == mb.ino();
        }
    }
    false
}

/// Checks that writing `output` cannot destroy one of `inputs`: that it is not the same file by
/// canonical path (symbolic links followed) nor, on Unix, by device and inode (hard links).
/// An output that exists and is not a regular file (`/dev/stdout`, a named pipe) is written in
/// place, destroys nothing, and always passes.
///
/// # Errors
/// [`Error::OutputIsInput`] naming `output` and the input it would overwrite.
pub fn check_not_input(output: &Path, inputs: &[&Path]) -> Result<()> {
    if std::fs::metadata(output).is_ok_and(|m| !m.is_file()) {
        return Ok(());
    }
    match inputs.iter().find(|input| same_file(output, input)) {
        Some(input) => Err(Error::OutputIsInput {
            output: output.to_path_buf(),
            input: input.to_path_buf(),
        }),
        None => Ok(()),
    }
}

/// The snapshot formats [`read_input`] understands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// StarSmasher `out*.sph` binary snapshot (FORMATS.md §1).
    Sph,
    /// Plain text table (FORMATS.md §3).
    Text,
}

impl Format {
    /// The format a file name implies: extension `.sph` (any case) is [`Format::Sph`], anything
    /// else [`Format::Text`].
    pub fn from_path(path: &Path) -> Format {
        match path.extension().and_then(|e| e.to_str()) {
            Some(ext) if ext.eq_ignore_ascii_case("sph") => Format::Sph,
            _ => Format::Text,
        }
    }
}

/// True when the file name ends in `.hdf5` or `.h5` (any case): an HDF5 snapshot, read by
/// [`read_input`] and [`read_snapshot`] in a build with the feature `hdf5`.
pub fn is_hdf5(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("hdf5") || e.eq_ignore_ascii_case("h5"))
}

/// Reads an HDF5 snapshot (`hdf5::read`); without the feature `hdf5`, [`Error::File`] naming the
/// file and the feature.
fn read_hdf5(path: &Path) -> Result<SphSnapshot> {
    #[cfg(feature = "hdf5")]
    {
        hdf5::read(path)
    }
    #[cfg(not(feature = "hdf5"))]
    {
        Err(Error::File {
            path: path.to_path_buf(),
            message: "HDF5 snapshots need a starsph built with the cargo feature `hdf5` \
                      (`cargo build --release --features hdf5`, which links the system's HDF5 \
                      library)"
                .to_string(),
        })
    }
}

/// Reads a snapshot with its header: an HDF5 file when [`is_hdf5`] (which needs the feature
/// `hdf5`), otherwise a `.sph` file ([`sph::read`]).
///
/// # Errors
/// Those of [`sph::read`] or `hdf5::read`; without the feature `hdf5`, [`Error::File`] naming
/// the `.hdf5`/`.h5` file and the feature.
pub fn read_snapshot(path: &Path) -> Result<SphSnapshot> {
    if is_hdf5(path) {
        read_hdf5(path)
    } else {
        sph::read(path)
    }
}

/// Particles read by [`read_input`], with what the file said about them.
#[derive(Clone, Debug, PartialEq)]
pub struct Input {
    /// The particles.
    pub particles: Particles,
    /// True when the file supplied smoothing lengths (always for `.sph`).
    pub has_h: bool,
    /// For a `.sph` or HDF5 file: its header and cooling columns, so that a snapshot can be
    /// written back without loss.
    pub sph: Option<(SphHeader, Option<Cooling>)>,
    /// For a text table: the 1-based line number of each particle.
    pub lines: Option<Vec<usize>>,
    /// True for an HDF5 snapshot (particle i is row i of its `/PartType0` datasets).
    pub hdf5: bool,
}

impl Input {
    /// Where particle `index` (0-based) came from: `line L` for a text table, `record R` for a
    /// `.sph` file (record 1 is the header), `row I of /PartType0` (0-based) for an HDF5 file.
    pub fn locate(&self, index: usize) -> String {
        if self.hdf5 {
            return format!("row {index} of /PartType0");
        }
        match &self.lines {
            Some(lines) => lines
                .get(index)
                .map_or_else(|| format!("particle {index}"), |l| format!("line {l}")),
            None => format!("record {}", index + 2),
        }
    }

    /// `e` with the place of its particle in the file `path` ([`Error::InFile`]) when it is about
    /// one particle ([`Error::InvalidParticle`], [`Error::NonFinite`]); other errors unchanged.
    pub fn in_file(&self, path: &Path, e: Error) -> Error {
        match e {
            Error::InvalidParticle { index, .. } | Error::NonFinite { index, .. } => {
                Error::InFile {
                    path: path.to_path_buf(),
                    place: self.locate(index),
                    error: Box::new(e),
                }
            }
            e => e,
        }
    }
}

/// Reads particles from `path`: an HDF5 snapshot when [`is_hdf5`] (which needs the feature
/// `hdf5`; without it [`Error::File`] naming the file and the feature), otherwise the reader of
/// [`Format::from_path`].
pub fn read_input(path: &Path) -> Result<Input> {
    if is_hdf5(path) {
        let snap = read_hdf5(path)?;
        return Ok(Input {
            particles: snap.particles,
            has_h: true,
            sph: Some((snap.header, snap.cooling)),
            lines: None,
            hdf5: true,
        });
    }
    match Format::from_path(path) {
        Format::Sph => {
            let snap = sph::read(path)?;
            Ok(Input {
                particles: snap.particles,
                has_h: true,
                sph: Some((snap.header, snap.cooling)),
                lines: None,
                hdf5: false,
            })
        }
        Format::Text => {
            let table = text::read(path)?;
            Ok(Input {
                particles: table.particles,
                has_h: table.has_h,
                sph: None,
                lines: Some(table.lines),
                hdf5: false,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_from_extension() {
        assert_eq!(Format::from_path(Path::new("out0001.sph")), Format::Sph);
        assert_eq!(Format::from_path(Path::new("dir/OUT.SPH")), Format::Sph);
        assert_eq!(Format::from_path(Path::new("table.txt")), Format::Text);
        assert_eq!(Format::from_path(Path::new("table")), Format::Text);
        assert_eq!(Format::from_path(Path::new("sph")), Format::Text);
        assert!(is_hdf5(Path::new("a/snap.hdf5")) && is_hdf5(Path::new("SNAP.H5")));
        assert!(!is_hdf5(Path::new("snap.sph")) && !is_hdf5(Path::new("hdf5")));
    }

    #[cfg(not(feature = "hdf5"))]
    #[test]
    fn hdf5_without_the_feature_is_refused_naming_the_file_and_the_feature() {
        let dir = scratch("no-feature");
        let path = dir.join("no-feature.h5");
        std::fs::write(&path, b"not read").unwrap();
        let input = read_input(&path).unwrap_err();
        let snapshot = read_snapshot(&path).unwrap_err();
        for e in [input, snapshot] {
            assert!(
                matches!(&e, Error::File { path: p, .. } if *p == path),
                "{e}"
            );
            let text = e.to_string();
            assert!(
                text.contains("no-feature.h5") && text.contains("--features hdf5"),
                "{text}"
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temp_path_is_hidden_sibling() {
        let tmp = temp_path(Path::new("/a/b/out.sph")).unwrap();
        assert_eq!(tmp.parent(), Some(Path::new("/a/b")));
        let name = tmp.file_name().unwrap().to_str().unwrap();
        assert!(name.starts_with(".out.sph.tmp-"), "{name}");
        assert!(temp_path(Path::new("/")).is_err());
    }

    /// A scratch folder for one test.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("starsph-io-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[cfg(unix)]
    #[test]
    fn atomic_write_keeps_the_mode_of_the_file_it_replaces() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("mode");
        let path = dir.join("secret.txt");
        std::fs::write(&path, "old").unwrap();
        for mode in [0o600, 0o640, 0o755] {
            std::fs::set_permissions(&path, Permissions::from_mode(mode)).unwrap();
            atomic_write(&path, |w| w.write_all(b"new")).unwrap();
            let meta = std::fs::metadata(&path).unwrap();
            assert_eq!(meta.permissions().mode() & 0o7777, mode);
            assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        }
        assert_eq!(names(&dir), ["secret.txt"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn atomic_write_through_a_symlink_keeps_the_link() {
        let dir = scratch("link");
        std::fs::create_dir(dir.join("data")).unwrap();
        let target = dir.join("data/real.txt");
        std::fs::write(&target, "old").unwrap();
        // A chain: link2 → link1 → data/real.txt (relative links).
        std::os::unix::fs::symlink("data/real.txt", dir.join("link1")).unwrap();
        std::os::unix::fs::symlink("link1", dir.join("link2")).unwrap();
        atomic_write(&dir.join("link2"), |w| w.write_all(b"new")).unwrap();
        for link in ["link1", "link2"] {
            let meta = std::fs::symlink_metadata(dir.join(link)).unwrap();
            assert!(meta.file_type().is_symlink(), "{link} is no longer a link");
        }
        assert_eq!(
            std::fs::read_link(dir.join("link2")).unwrap(),
            Path::new("link1")
        );
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(names(&dir.join("data")), ["real.txt"]);
        // A dangling link gets its target created.
        std::os::unix::fs::symlink("data/new.txt", dir.join("dangling")).unwrap();
        atomic_write(&dir.join("dangling"), |w| w.write_all(b"made")).unwrap();
        assert!(std::fs::symlink_metadata(dir.join("dangling"))
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(
            std::fs::read_to_string(dir.join("data/new.txt")).unwrap(),
            "made"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn atomic_write_error_leaves_no_temporary_and_the_old_file() {
        let dir = scratch("error");
        let path = dir.join("out.txt");
        std::fs::write(&path, "old").unwrap();
        let e = atomic_write(&path, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("out.txt") && e.to_string().contains("disk full"));
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert_eq!(names(&dir), ["out.txt"]);
        assert!(in_flight().paths.iter().all(|p| !p.starts_with(&dir)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = scratch("stale");
        let path = dir.join("out.txt");
        // Above Linux's largest pid_max (2²²), so never a running process.
        let dead = 4_194_399;
        let alive = std::os::unix::process::parent_id();
        let keep = [
            format!(".out.txt.tmp-{alive}-0"),
            format!(".other.txt.tmp-{dead}-0"),
            format!(".out.txt.tmp-{dead}-x"),
            "notes.txt".to_string(),
        ];
        for name in &keep {
            std::fs::write(dir.join(name), "keep").unwrap();
        }
        std::fs::write(dir.join(format!(".out.txt.tmp-{dead}-3")), "stale").unwrap();
        std::fs::write(dir.join(format!(".out.txt.tmp-{dead}-17")), "stale").unwrap();
        atomic_write(&path, |w| w.write_all(b"new")).unwrap();
        let mut expected: Vec<String> = keep.to_vec();
        expected.push("out.txt".to_string());
        expected.sort();
        assert_eq!(names(&dir), expected);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temporary_pid_reads_only_the_pattern() {
        assert_eq!(temporary_pid("123-4"), Some(123));
        assert_eq!(temporary_pid("123-"), None);
        assert_eq!(temporary_pid("-4"), None);
        assert_eq!(temporary_pid("12a-4"), None);
        assert_eq!(temporary_pid("123-4-5"), None);
    }

    #[test]
    fn check_not_input_finds_the_same_file_by_any_name() {
        let dir = scratch("inputs");
        let input = dir.join("in.txt");
        std::fs::write(&input, "data").unwrap();
        let other = dir.join("other.txt");
        std::fs::write(&other, "data").unwrap();
        std::fs::create_dir(dir.join("sub")).unwrap();
        let err2 = check_not_input(&dir.join("sub/../in.txt"), &[&other, &input]).unwrap_err();
        assert!(
            matches!(err2, Error::OutputIsInput { ref input, .. } if input.ends_with("in.txt"))
        );
        assert!(err2.to_string().contains("in.txt"), "{err2}");
        assert!(check_not_input(&input, &[&input]).is_err());
        check_not_input(&dir.join("new.txt"), &[&input, &other]).unwrap();
        check_not_input(&other, &[&input]).unwrap();
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink("in.txt", dir.join("alias.txt")).unwrap();
            assert!(check_not_input(&dir.join("alias.txt"), &[&input]).is_err());
            std::fs::hard_link(&input, dir.join("hard.txt")).unwrap();
            assert!(check_not_input(&dir.join("hard.txt"), &[&input]).is_err());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
