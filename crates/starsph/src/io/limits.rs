//! The limits every file reader of the crate works within, and the bounded readers that enforce
//! them, so that no input (a huge or endless file, `/dev/zero`, a pipe, a sparse file) makes a
//! reader hang, exhaust memory or take time beyond linear in what it has read.
//!
//! | limit | value | applies to |
//! |---|---|---|
//! | [`MAX_LINE_BYTES`] | 1 MiB | every line of a text file (particle tables, stellar profiles, MESA profiles) |
//! | [`MAX_COLUMNS`] | 4096 | the columns a table or profile header may name |
//! | [`MAX_PARAMETER_FILE_BYTES`] | 16 MiB | a TOML parameter file |
//! | [`MAX_PROFILE_BYTES`] | 256 MiB | a stellar profile (text table or MESA `profile*.data`) |
//!
//! A particle table has no size limit: it may hold any number of particles, one bounded line
//! each. A `.sph` snapshot is checked against its file size instead (see [`super::sph`]).
//!
//! [`LineReader`] reads a file line by line without ever holding more than one line (at most
//! [`MAX_LINE_BYTES`]) beyond the caller's data; devices and pipes are read with the same limits.
//! It also settles the line-ending rules every text reader shares: a UTF-8 byte-order mark at the
//! start of the file is skipped, LF and CRLF end lines, and a carriage return that does not end a
//! line (CR-only line endings of classic Mac OS) is an error saying so. [`read_text`] reads a
//! whole file of bounded size (the parameter files) with the same rules.
//!
//! Error messages quote at most [`MESSAGE_CHARS`] characters of a field or column name
//! ([`shorten`]) and at most [`MESSAGE_NAMES`] names of a header ([`name_list`]), so that a
//! message stays short whatever the input holds.

use std::borrow::Cow;
use std::fs::File;
use std::io::{BufRead, BufReader, ErrorKind, Read};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The longest line (in bytes, without its line ending) that a text reader accepts: 1 MiB.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// The most columns a table or profile header may name: 4096.
pub const MAX_COLUMNS: usize = 4096;

/// The largest parameter file (in bytes) that [`crate::params::RunParameters::read`] accepts:
/// 16 MiB.
pub const MAX_PARAMETER_FILE_BYTES: u64 = 16 << 20;

/// The largest stellar profile (in bytes) that the profile readers of [`crate::setup::star`]
/// accept: 256 MiB.
pub const MAX_PROFILE_BYTES: u64 = 256 << 20;

/// The most characters of a field or name that an error message quotes (more are cut to this
/// many and `…`).
pub const MESSAGE_CHARS: usize = 40;

/// The most names of a header that an error message lists.
pub const MESSAGE_NAMES: usize = 16;

/// The UTF-8 byte-order mark, skipped at the start of a file.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// Buffer size of [`LineReader::open`].
const LINE_BUFFER_BYTES: usize = 1 << 16;

/// The message of a carriage return that does not end a line.
const CR_ONLY: &str = "carriage return without a line feed: CR-only line endings (classic Mac OS) \
                       are not supported; convert the file to LF or CRLF line endings";

/// What a [`LineReader`] accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// The longest line in bytes, without its line ending.
    pub max_line_bytes: usize,
    /// The largest file in bytes (`None`: no limit).
    pub max_file_bytes: Option<u64>,
    /// What the file is, for the size error (`"a stellar profile"`).
    pub kind: &'static str,
}

impl Limits {
    /// A particle table: lines of at most [`MAX_LINE_BYTES`], any number of them.
    pub const TABLE: Limits = Limits {
        max_line_bytes: MAX_LINE_BYTES,
        max_file_bytes: None,
        kind: "a particle table",
    };

    /// A stellar profile: lines of at most [`MAX_LINE_BYTES`], at most [`MAX_PROFILE_BYTES`] in
    /// all.
    pub const PROFILE: Limits = Limits {
        max_line_bytes: MAX_LINE_BYTES,
        max_file_bytes: Some(MAX_PROFILE_BYTES),
        kind: "a stellar profile",
    };
}

/// Reads the lines of a file one at a time, within [`Limits`].
///
/// The lines are those of splitting the file's bytes at every `\n`: a file ending in `\n` has a
/// last, empty line after it, and an empty file has no lines at all (so that a reader can tell it
/// apart). Each line has its trailing `\r`s removed; line 1 has a UTF-8 byte-order mark removed.
pub struct LineReader<R> {
    path: PathBuf,
    reader: R,
    limits: Limits,
    buf: Vec<u8>,
    line: usize,
    bytes: u64,
    finished: bool,
}

impl LineReader<BufReader<File>> {
    /// Opens `path` for reading within `limits`.
    ///
    /// # Errors
    /// [`Error::Io`] naming `path` when it cannot be opened.
    pub fn open(path: &Path, limits: Limits) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        Ok(LineReader::new(
            path,
            BufReader::with_capacity(LINE_BUFFER_BYTES, file),
            limits,
        ))
    }
}

impl<R: BufRead> LineReader<R> {
    /// Reads lines from `reader`; `path` is the name errors give.
    pub fn new(path: &Path, reader: R, limits: Limits) -> Self {
        LineReader {
            path: path.to_path_buf(),
            reader,
            limits,
            buf: Vec::new(),
            line: 0,
            bytes: 0,
            finished: false,
        }
    }

    /// The next line and its 1-based number, `None` after the last one.
    ///
    /// # Errors
    /// [`Error::Io`] when reading fails; [`Error::Parse`] naming the line when it is longer than
    /// the limit, holds a carriage return that does not end it, or is not valid UTF-8;
    /// [`Error::File`] when the file is larger than the limit.
    pub fn next_line(&mut self) -> Result<Option<(usize, &str)>> {
        if self.finished {
            return Ok(None);
        }
        self.buf.clear();
        let number = self.line + 1;
        let newline = loop {
            let available = match self.reader.fill_buf() {
                Ok(bytes) => bytes,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(Error::io(&self.path, e)),
            };
            if available.is_empty() {
                break false;
            }
            let (take, newline) = match available.iter().position(|&b| b == b'\n') {
                Some(at) => (at, true),
                None => (available.len(), false),
            };
            if self.buf.len() + take > self.limits.max_line_bytes {
                let hint = if self.buf.contains(&b'\r') || available[..take].contains(&b'\r') {
                    " (it holds carriage returns but no line feed: CR-only line endings are not \
                     supported; convert the file to LF or CRLF line endings)"
                } else {
                    ""
                };
                return Err(self.parse_error(
                    number,
                    format!(
                        "the line is longer than {} bytes, the most a line may have{hint}",
                        self.limits.max_line_bytes
                    ),
                ));
            }
            self.buf.extend_from_slice(&available[..take]);
            let consumed = take + usize::from(newline);
            self.reader.consume(consumed);
            self.bytes += consumed as u64;
            if let Some(max) = self.limits.max_file_bytes {
                if self.bytes > max {
                    return Err(Error::File {
                        path: self.path.clone(),
                        message: format!(
                            "the file is larger than {max} bytes, the most {} may have",
                            self.limits.kind
                        ),
                    });
                }
            }
            if newline {
                break true;
            }
        };
        if !newline {
            self.finished = true;
            if self.bytes == 0 {
                return Ok(None);
            }
        }
        self.line = number;
        let mut bytes = self.buf.as_slice();
        if number == 1 {
            bytes = bytes.strip_prefix(BOM).unwrap_or(bytes);
        }
        while let [rest @ .., b'\r'] = bytes {
            bytes = rest;
        }
        if bytes.contains(&b'\r') {
            return Err(self.parse_error(number, CR_ONLY.to_string()));
        }
        match std::str::from_utf8(bytes) {
            Ok(text) => Ok(Some((number, text))),
            Err(_) => Err(self.parse_error(number, "not valid UTF-8 text".to_string())),
        }
    }

    fn parse_error(&self, line: usize, message: String) -> Error {
        Error::Parse {
            path: self.path.clone(),
            line,
            message,
        }
    }
}

/// Reads the whole of `path` as text, at most `max_bytes` of it; `kind` names the file in the size
/// error (`"a parameter file"`). A UTF-8 byte-order mark at the start is removed.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read or is not UTF-8 (as [`std::fs::read_to_string`]
/// says it); [`Error::File`] when it is larger than `max_bytes`; [`Error::Parse`] naming the line
/// of a carriage return that is not followed by a line feed.
pub fn read_text(path: &Path, max_bytes: u64, kind: &str) -> Result<String> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut bytes = Vec::new();
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: format!("the file is larger than {max_bytes} bytes, the most {kind} may have"),
        });
    }
    if bytes.starts_with(BOM) {
        bytes.drain(..BOM.len());
    }
    let text = String::from_utf8(bytes).map_err(|_| {
        Error::io(
            path,
            std::io::Error::new(ErrorKind::InvalidData, "stream did not contain valid UTF-8"),
        )
    })?;
    let bytes = text.as_bytes();
    if let Some(at) =
        (0..bytes.len()).find(|&k| bytes[k] == b'\r' && bytes.get(k + 1) != Some(&b'\n'))
    {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            line: bytes[..at].iter().filter(|&&b| b == b'\n').count() + 1,
            message: CR_ONLY.to_string(),
        });
    }
    Ok(text)
}

/// `s` as an error message quotes it: unchanged up to [`MESSAGE_CHARS`] characters, otherwise its
/// first [`MESSAGE_CHARS`] characters and `…`.
pub fn shorten(s: &str) -> Cow<'_, str> {
    match s.char_indices().nth(MESSAGE_CHARS) {
        None => Cow::Borrowed(s),
        Some((at, _)) => Cow::Owned(format!("{}…", &s[..at])),
    }
}

/// Header names as an error message lists them: separated by spaces, each [`shorten`]ed, at most
/// [`MESSAGE_NAMES`] of them (then `… (N names)`).
pub fn name_list<S: AsRef<str>>(names: &[S]) -> String {
    let mut out = names
        .iter()
        .take(MESSAGE_NAMES)
        .map(|n| shorten(n.as_ref()))
        .collect::<Vec<_>>()
        .join(" ");
    if names.len() > MESSAGE_NAMES {
        out.push_str(&format!(" … ({} names)", names.len()));
    }
    out
}

/// The error of a header line `line` that names more than [`MAX_COLUMNS`] columns.
pub(crate) fn too_many_columns(path: &Path, line: usize) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line,
        message: format!(
            "the header names more than {MAX_COLUMNS} columns, the most a table may have"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: Limits = Limits {
        max_line_bytes: 8,
        max_file_bytes: Some(20),
        kind: "a test file",
    };

    fn lines(input: &[u8], limits: Limits) -> Result<Vec<(usize, String)>> {
        let mut r = LineReader::new(Path::new("t.txt"), input, limits);
        let mut out = Vec::new();
        while let Some((n, text)) = r.next_line()? {
            out.push((n, text.to_string()));
        }
        Ok(out)
    }

    fn message(e: &Error) -> String {
        match e {
            Error::Parse { message, .. } | Error::File { message, .. } => message.clone(),
            other => panic!("unexpected error {other:?}"),
        }
    }

    #[test]
    fn lines_are_those_of_splitting_at_newlines() {
        let split = |input: &[u8]| -> Vec<(usize, String)> {
            input
                .split(|&b| b == b'\n')
                .enumerate()
                .map(|(k, l)| (k + 1, String::from_utf8(l.to_vec()).unwrap()))
                .collect()
        };
        for input in [&b"a\nb"[..], b"a\nb\n", b"\n", b"\n\nx\n\n", b"x"] {
            assert_eq!(
                lines(input, Limits::TABLE).unwrap(),
                split(input),
                "{input:?}"
            );
        }
        assert!(lines(b"", Limits::TABLE).unwrap().is_empty());
    }

    #[test]
    fn crlf_bom_and_cr_only() {
        let got = lines(b"\xEF\xBB\xBFa b\r\nc\r\r\nd\r", Limits::TABLE).unwrap();
        let texts: Vec<&str> = got.iter().map(|(_, t)| t.as_str()).collect();
        assert_eq!(texts, ["a b", "c", "d"]);
        // A byte-order mark is skipped on line 1 only.
        let e = lines(b"a\n\xEF\xBB\xBF\xFF\n", Limits::TABLE).unwrap_err();
        assert!(matches!(e, Error::Parse { line: 2, .. }), "{e}");
        let e = lines(b"a\nb\rc\rd\n", Limits::TABLE).unwrap_err();
        assert!(matches!(e, Error::Parse { line: 2, .. }), "{e}");
        assert!(message(&e).contains("CR-only line endings"), "{e}");
    }

    #[test]
    fn line_and_file_limits() {
        assert_eq!(lines(b"12345678\n", SMALL).unwrap().len(), 2);
        let e = lines(b"ab\n123456789\n", SMALL).unwrap_err();
        assert!(matches!(e, Error::Parse { line: 2, .. }), "{e}");
        assert_eq!(
            message(&e),
            "the line is longer than 8 bytes, the most a line may have"
        );
        let e = lines(b"1\r2\r3\r4\r5\r", SMALL).unwrap_err();
        assert!(message(&e).contains("CR-only"), "{e}");
        let e = lines(b"1234\n1234\n1234\n1234\n1234\n", SMALL).unwrap_err();
        assert!(matches!(e, Error::File { .. }), "{e}");
        assert!(message(&e).contains("larger than 20 bytes"), "{e}");
        // An endless input ends at the line limit.
        let e = lines_from(std::io::repeat(0), SMALL).unwrap_err();
        assert!(matches!(e, Error::Parse { line: 1, .. }), "{e}");
    }

    fn lines_from<R: Read>(r: R, limits: Limits) -> Result<usize> {
        let mut r = LineReader::new(Path::new("t"), BufReader::new(r), limits);
        let mut n = 0;
        while r.next_line()?.is_some() {
            n += 1;
        }
        Ok(n)
    }

    #[test]
    fn messages_are_bounded() {
        assert_eq!(shorten("abc"), "abc");
        let long = "é".repeat(100);
        let s = shorten(&long);
        assert_eq!(s.chars().count(), MESSAGE_CHARS + 1);
        assert!(s.ends_with('…'));
        let names: Vec<String> = (0..100).map(|k| format!("c{k}")).collect();
        let list = name_list(&names);
        assert!(list.starts_with("c0 c1 c2"), "{list}");
        assert!(list.ends_with("… (100 names)"), "{list}");
        assert_eq!(name_list(&["x", "y"]), "x y");
    }
}
