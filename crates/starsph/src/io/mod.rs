//! Snapshot input and output.
//!
//! Formats (byte layouts in `docs/FORMATS.md`):
//!
//! | format | module | read | write | FORMATS.md |
//! |---|---|---|---|---|
//! | StarSmasher `out*.sph` (Fortran unformatted, little-endian) | [`sph`] | [`sph::read`] | [`sph::write`] | §1 |
//! | plain text table, first comment line names the columns | [`text`] | [`text::read`] | [`text::write_density_table`] | §3 |
//!
//! [`read_input`] picks the reader from the file name ([`Format::from_path`]). Every writer goes
//! through [`atomic_write`], so a failed or interrupted write never leaves a half-written file under
//! the final name.

pub mod sph;
pub mod text;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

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
/// A `path` that exists and is neither a regular file nor a directory (`/dev/null`, `/dev/stdout`,
/// a named pipe) is written in place instead: renaming over it would replace the device.
pub fn atomic_write<F>(path: &Path, f: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    // A target that exists and is not a regular file (`/dev/null`, `/dev/stdout`, a fifo) is
    // written in place: renaming over it would replace the device with a file.
    if let Ok(meta) = std::fs::metadata(path) {
        if !meta.is_file() && !meta.is_dir() {
            let result = File::options().write(true).open(path).and_then(|file| {
                let mut w = BufWriter::with_capacity(BUFFER_BYTES, file);
                f(&mut w)?;
                w.flush()
            });
            return result.map_err(|source| Error::io(path, source));
        }
    }
    let tmp = temp_path(path)?;
    let result = write_and_rename(&tmp, path, f);
    if result.is_err() {
        // The temporary file may or may not exist at this point; either way it must not remain.
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|source| Error::io(path, source))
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

fn write_and_rename<F>(tmp: &Path, path: &Path, f: F) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    let file = File::create(tmp)?;
    let mut w = BufWriter::with_capacity(BUFFER_BYTES, file);
    f(&mut w)?;
    w.flush()?;
    let file = w.into_inner().map_err(|e| e.into_error())?;
    file.sync_all()?;
    drop(file);
    std::fs::rename(tmp, path)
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

/// Particles read by [`read_input`], with what the file said about them.
#[derive(Clone, Debug, PartialEq)]
pub struct Input {
    /// The particles.
    pub particles: Particles,
    /// True when the file supplied smoothing lengths (always for `.sph`).
    pub has_h: bool,
    /// For a `.sph` file: its header and cooling columns, so that a snapshot can be written back
    /// without loss.
    pub sph: Option<(SphHeader, Option<Cooling>)>,
    /// For a text table: the 1-based line number of each particle.
    pub lines: Option<Vec<usize>>,
}

impl Input {
    /// Where particle `index` (0-based) came from: `line L` for a text table, `record R` for a
    /// `.sph` file (record 1 is the header).
    pub fn locate(&self, index: usize) -> String {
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

/// Reads particles from `path`, choosing the reader with [`Format::from_path`].
pub fn read_input(path: &Path) -> Result<Input> {
    match Format::from_path(path) {
        Format::Sph => {
            let snap = sph::read(path)?;
            Ok(Input {
                particles: snap.particles,
                has_h: true,
                sph: Some((snap.header, snap.cooling)),
                lines: None,
            })
        }
        Format::Text => {
            let table = text::read(path)?;
            Ok(Input {
                particles: table.particles,
                has_h: table.has_h,
                sph: None,
                lines: Some(table.lines),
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
    }

    #[test]
    fn temp_path_is_hidden_sibling() {
        let tmp = temp_path(Path::new("/a/b/out.sph")).unwrap();
        assert_eq!(tmp.parent(), Some(Path::new("/a/b")));
        let name = tmp.file_name().unwrap().to_str().unwrap();
        assert!(name.starts_with(".out.sph.tmp-"), "{name}");
        assert!(temp_path(Path::new("/")).is_err());
    }
}
