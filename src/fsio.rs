//! Small file-I/O helpers every writer and reader uses: whole-file reads whose errors
//! name the file, the one output writer ([`write_atomic`]), the checks every command
//! makes on its output paths before any work starts ([`check_output_file`],
//! [`check_output_dir`], [`check_distinct`]), output directories, the lower-cased file
//! extensions that pick a format, and the image files of a directory.
//!
//! # What an output path may be
//!
//! | the path is                         | what [`write_atomic`] does                              |
//! |-------------------------------------|---------------------------------------------------------|
//! | `-`                                 | writes to stdout                                        |
//! | new, or a regular file              | a temporary file in the same directory, then a rename: nothing half-written |
//! | a symlink (chains followed, ≤ 40)   | the same for the file it points to: the link stays      |
//! | a FIFO or a character device        | written through (what the shell's `>` does), never replaced |
//! | a directory, block device or socket | refused, naming what it is                              |
//!
//! Renaming over a special file would replace it with a regular file (run as root,
//! `--out /dev/null` would destroy `/dev/null`); writing a file image over a block
//! device would overwrite a disk.
//!
//! Inputs are read whole, so [`read_bytes`] refuses anything that is not a regular
//! file (after following symlinks): a FIFO would block until a writer comes, perhaps
//! forever.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// How many symlinks [`resolve_links`] follows before giving up (Linux's limit).
const MAX_LINKS: usize = 40;

/// The extensions of the image files the camera commands read and write (lower case):
/// PNG, JPEG and TIFF.
pub const IMAGE_EXTENSIONS: [&str; 5] = ["png", "jpg", "jpeg", "tif", "tiff"];

/// The extension of `path` in lower case (ASCII), which picks a file's format; empty
/// when there is none or it is not UTF-8.
pub fn lowercase_extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default()
}

/// The image files ([`IMAGE_EXTENSIONS`], any case) directly in `dir`, in file-name
/// order; an unreadable directory is an error naming it.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out = Vec::new();
    for e in rd {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.is_file() && IMAGE_EXTENSIONS.contains(&lowercase_extension(&p).as_str()) {
            out.push(p);
        }
    }
    out.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    Ok(out)
}

/// What a path names, symlinks followed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathKind {
    /// Nothing (a new output).
    Missing,
    Regular,
    Directory,
    Fifo,
    CharDevice,
    BlockDevice,
    Socket,
}

impl PathKind {
    /// What `path` names (symlinks followed); an error other than "not found" names it.
    pub fn of(path: &Path) -> Result<PathKind> {
        use std::os::unix::fs::FileTypeExt;
        let t = match std::fs::metadata(path) {
            Ok(m) => m.file_type(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(PathKind::Missing),
            Err(e) => return Err(Error::io(path, e)),
        };
        Ok(if t.is_file() {
            PathKind::Regular
        } else if t.is_dir() {
            PathKind::Directory
        } else if t.is_fifo() {
            PathKind::Fifo
        } else if t.is_char_device() {
            PathKind::CharDevice
        } else if t.is_block_device() {
            PathKind::BlockDevice
        } else {
            PathKind::Socket
        })
    }

    /// The noun of the kind, for messages.
    pub fn name(self) -> &'static str {
        match self {
            PathKind::Missing => "missing",
            PathKind::Regular => "a regular file",
            PathKind::Directory => "a directory",
            PathKind::Fifo => "a FIFO",
            PathKind::CharDevice => "a character device",
            PathKind::BlockDevice => "a block device",
            PathKind::Socket => "a socket",
        }
    }
}

/// The file `path` names after following its symlinks (up to [`MAX_LINKS`]; a
/// relative link target is relative to the link's directory). A path that is not a
/// link, or does not exist, is returned as it is.
pub fn resolve_links(path: &Path) -> Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let target = std::fs::read_link(&p).map_err(|e| Error::io(&p, e))?;
                p = match p.parent() {
                    Some(dir) if target.is_relative() => dir.join(target),
                    _ => target,
                };
            }
            _ => return Ok(p),
        }
    }
    Err(Error::invalid(
        "output",
        format!(
            "{}: more than {MAX_LINKS} levels of symbolic links",
            path.display()
        ),
    ))
}

/// Whether `path` is the `-` that means stdout.
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// The refusal of an output that is `kind`, or `None` for a kind [`write_atomic`]
/// writes (see the module docs).
fn refused_output(path: &Path, kind: PathKind) -> Option<Error> {
    let why = match kind {
        PathKind::Directory => "an output file cannot replace a directory",
        PathKind::BlockDevice => "vtrn does not write over a disk",
        PathKind::Socket => "vtrn writes files, not sockets",
        _ => return None,
    };
    Some(Error::invalid(
        "output",
        format!("{} is {}: {why}", path.display(), kind.name()),
    ))
}

/// Writes `bytes` to the output `path` as the module docs' table says: stdout for
/// `-`; a new or regular file (a symlink's target included) atomically, by a
/// temporary file in its directory and a rename, so that on any error the temporary
/// file is removed and the file is untouched; a FIFO or character device written
/// through; a directory, block device or socket refused.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    if is_stdout(path) {
        let mut out = std::io::stdout().lock();
        return out
            .write_all(bytes)
            .and_then(|_| out.flush())
            .map_err(|e| Error::io(Path::new("stdout"), e));
    }
    let target = resolve_links(path)?;
    let kind = PathKind::of(&target)?;
    if let Some(e) = refused_output(path, kind) {
        return Err(e);
    }
    match kind {
        PathKind::Fifo | PathKind::CharDevice => std::fs::OpenOptions::new()
            .write(true)
            .open(&target)
            .and_then(|mut f| f.write_all(bytes).and_then(|_| f.flush()))
            .map_err(|e| Error::io(path, e)),
        _ => replace_atomic(path, &target, bytes),
    }
}

/// [`write_atomic`] of CSV text after the check every CSV writer makes
/// ([`check_csv_finite`]): no NaN or infinite number is written.
pub fn write_csv(path: &Path, csv: &str) -> Result<()> {
    check_csv_finite(path, csv)?;
    write_atomic(path, csv.as_bytes())
}

/// Refuses CSV text (a header line, then records) with a field that reads as a
/// non-finite number (`NaN`, `inf`, `-inf`, any case), naming the output, the line and
/// the column: a writer must never emit one (an empty field says "no value").
pub fn check_csv_finite(path: &Path, csv: &str) -> Result<()> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .from_reader(csv.as_bytes());
    let header = rdr.headers().cloned().unwrap_or_default();
    for (k, rec) in rdr.records().enumerate() {
        let Ok(rec) = rec else { continue };
        for (c, field) in rec.iter().enumerate() {
            if field.parse::<f64>().is_ok_and(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    "output",
                    format!(
                        "{}: line {}, column `{}` would be `{field}`: a non-finite value, not written",
                        path.display(),
                        k + 2,
                        header.get(c).unwrap_or("?")
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The temporary file and rename of [`write_atomic`] for the regular (or new) file
/// `target` that `path` names.
fn replace_atomic(path: &Path, target: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = target
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    if !dir.is_dir() {
        return Err(Error::invalid(
            "output",
            format!(
                "{}: the output directory {} does not exist",
                path.display(),
                dir.display()
            ),
        ));
    }
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, target)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Checks, before any work starts, that [`write_atomic`] can write the output file
/// `path`: not a directory, block device or socket, and no existing non-directory
/// where its directory should be. Nothing is created.
pub fn check_output_file(path: &Path) -> Result<()> {
    if is_stdout(path) {
        return Ok(());
    }
    let target = resolve_links(path)?;
    if let Some(e) = refused_output(path, PathKind::of(&target)?) {
        return Err(e);
    }
    let mut dir = target.parent();
    while let Some(d) = dir.filter(|d| !d.as_os_str().is_empty()) {
        match PathKind::of(d)? {
            PathKind::Missing => dir = d.parent(),
            PathKind::Directory => return Ok(()),
            k => {
                return Err(Error::invalid(
                    "output",
                    format!(
                        "{}: {} is {}, not a directory",
                        path.display(),
                        d.display(),
                        k.name()
                    ),
                ))
            }
        }
    }
    Ok(())
}

/// Checks, before any work starts, that the output directory `dir` is a directory or
/// can be created (nothing of that name exists). Nothing is created.
pub fn check_output_dir(dir: &Path) -> Result<()> {
    match PathKind::of(dir)? {
        PathKind::Missing | PathKind::Directory => Ok(()),
        k => Err(Error::invalid(
            "output directory",
            format!(
                "{} exists and is not a directory ({})",
                dir.display(),
                k.name()
            ),
        )),
    }
}

/// The checks a command makes on its output files before any work starts:
/// [`check_output_file`] of each, then [`check_distinct`] against its inputs.
pub fn check_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    for (_, p) in outputs {
        check_output_file(p)?;
    }
    check_distinct(inputs, outputs)
}

/// The identity of a file for [`check_distinct`]: `-` for stdout; `None` for a FIFO or
/// device (written through, so two uses do not replace anything); else the canonical
/// path (of the directory, for a file not yet there) and, for an existing file, its
/// device and inode (which also catches hard links).
fn identity(path: &Path) -> Option<(PathBuf, Option<(u64, u64)>)> {
    use std::os::unix::fs::MetadataExt;
    if is_stdout(path) {
        return Some((PathBuf::from("-"), None));
    }
    let target = resolve_links(path).ok()?;
    match PathKind::of(&target).ok()? {
        PathKind::Regular | PathKind::Directory => {
            let m = std::fs::metadata(&target).ok()?;
            let c = std::fs::canonicalize(&target).ok()?;
            Some((c, Some((m.dev(), m.ino()))))
        }
        PathKind::Missing => {
            let dir = target.parent().filter(|p| !p.as_os_str().is_empty());
            let dir = std::fs::canonicalize(dir.unwrap_or(Path::new("."))).ok();
            let name = target.file_name()?;
            Some((dir.map_or_else(|| target.clone(), |d| d.join(name)), None))
        }
        _ => None,
    }
}

/// Refuses, before any work starts, an output that is one of the command's inputs or
/// another of its outputs (the same canonical path, or the same file through a hard
/// link). Each path comes with the option that named it, for the message; FIFOs and
/// devices are not compared (they are written through, nothing is replaced).
pub fn check_distinct(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    let same = |a: &(PathBuf, Option<(u64, u64)>), b: &(PathBuf, Option<(u64, u64)>)| {
        a.0 == b.0 || (a.1.is_some() && a.1 == b.1)
    };
    let ins: Vec<_> = inputs.iter().map(|(n, p)| (n, p, identity(p))).collect();
    let outs: Vec<_> = outputs.iter().map(|(n, p)| (n, p, identity(p))).collect();
    for (k, (name, p, id)) in outs.iter().enumerate() {
        let Some(id) = id else { continue };
        let clash = ins
            .iter()
            .map(|x| (x, "an input"))
            .chain(outs[..k].iter().map(|x| (x, "another output")))
            .find(|((_, _, other), _)| other.as_ref().is_some_and(|o| same(id, o)));
        if let Some(((other_name, other_p, _), what)) = clash {
            return Err(Error::invalid(
                "output",
                format!(
                    "{name} {} is the same file as {other_name} {} ({what}): writing it would replace that",
                    p.display(),
                    other_p.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Reads a whole file, mapping the I/O error to one that names it. Anything but a
/// regular file (symlinks followed) is refused: a FIFO would block until a writer
/// comes, and a device may never end.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    check_regular_input(path)?;
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// [`read_bytes`] as UTF-8 text; invalid UTF-8 is an I/O error naming the file.
pub fn read_text(path: &Path) -> Result<String> {
    String::from_utf8(read_bytes(path)?).map_err(|e| {
        let e = std::io::Error::new(std::io::ErrorKind::InvalidData, e.utf8_error());
        Error::io(path, e)
    })
}

/// Refuses an input that is not a regular file (symlinks followed); a missing one is
/// the I/O error naming it.
pub fn check_regular_input(path: &Path) -> Result<()> {
    match PathKind::of(path)? {
        PathKind::Regular => Ok(()),
        PathKind::Missing => Err(Error::io(
            path,
            std::io::Error::from(std::io::ErrorKind::NotFound),
        )),
        k => Err(Error::invalid(
            "input",
            format!(
                "{} is {}, not a regular file (inputs are read whole)",
                path.display(),
                k.name()
            ),
        )),
    }
}

/// Creates the output directory `dir` and its parents if missing (what `--out DIR`
/// means). An existing file of that name is an error saying it is not a directory.
pub fn create_dir(dir: &Path) -> Result<()> {
    check_output_dir(dir)?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Creates the directory an output file `path` goes into, if missing (what
/// `--out DIR/FILE` means).
pub fn create_parent_dir(path: &Path) -> Result<()> {
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) => create_dir(dir),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_directories() {
        let base = std::env::temp_dir().join(format!("vtrn-fsio-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        // A missing directory is named, nothing is written.
        let f = base.join("a/b/out.csv");
        let e = write_atomic(&f, b"x").unwrap_err().to_string();
        assert!(e.contains("does not exist") && e.contains("a/b"), "{e}");
        // Created on request, then written.
        create_parent_dir(&f).unwrap();
        write_atomic(&f, b"x").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"x");
        // A file where a directory should be.
        let e = create_dir(&f).unwrap_err().to_string();
        assert!(e.contains("is not a directory"), "{e}");
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn extensions_lower_case() {
        assert_eq!(lowercase_extension(Path::new("a/B.TiF")), "tif");
        assert_eq!(lowercase_extension(Path::new("a/b")), "");
        assert!(IMAGE_EXTENSIONS.contains(&lowercase_extension(Path::new("x.JPEG")).as_str()));
    }
}
