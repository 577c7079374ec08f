//! Small file-I/O helpers every writer and reader uses: whole-file reads whose errors
//! name the file, atomic writes (nothing half-written on any error), output
//! directories, the lower-cased file extensions that pick a format, and the image files
//! of a directory.

use crate::error::{Error, Result};
use std::path::Path;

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
pub fn image_files(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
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

/// Reads a whole file, mapping the I/O error to one that names it.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory,
/// then a rename. On any error the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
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
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// Creates the output directory `dir` and its parents if missing (what `--out DIR`
/// means). An existing file of that name is an error saying it is not a directory.
pub fn create_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::invalid(
            "output directory",
            format!("{} exists and is not a directory", dir.display()),
        ));
    }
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
