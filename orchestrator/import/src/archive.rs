//! Safe extraction of an `.fmu` (a zip archive) into a fresh temporary directory.
//!
//! Every entry name is checked before anything is written: no `..` component, no absolute
//! path or drive prefix, no symlink entry. The bytes actually written are counted (the sizes
//! in the zip headers are not trusted), so a zip bomb stops at the cap.

use std::fs::File;
use std::io::{Cursor, Read, Seek, Write};
use std::path::{Component, Path, PathBuf};

use super::ImportError;

/// Limits applied while unzipping.
#[derive(Debug, Clone, Copy)]
pub struct ExtractLimits {
    /// Cap on the total uncompressed bytes written (default 1 GiB).
    pub max_total_bytes: u64,
    /// Cap on the number of entries (default 100 000).
    pub max_entries: usize,
}

impl Default for ExtractLimits {
    fn default() -> Self {
        ExtractLimits {
            max_total_bytes: 1 << 30,
            max_entries: 100_000,
        }
    }
}

/// Checks one entry name and returns the relative path it may be written to.
pub(crate) fn safe_relative_path(name: &str) -> Result<PathBuf, String> {
    if name.starts_with('/') || name.starts_with('\\') {
        return Err("absolute path".into());
    }
    if name.len() >= 2 && name.as_bytes()[1] == b':' {
        return Err("drive-letter path".into());
    }
    if name.contains('\0') {
        return Err("NUL byte in name".into());
    }
    let mut out = PathBuf::new();
    // Backslashes are separators on Windows-made zips; treat them as such so `..\x` is caught.
    for part in name.split(['/', '\\']) {
        match part {
            "" | "." => {}
            ".." => return Err("path escapes the extraction folder ('..')".into()),
            p => {
                let c = Path::new(p).components().next();
                if !matches!(c, Some(Component::Normal(_))) {
                    return Err(format!("illegal path component '{p}'"));
                }
                out.push(p)
            }
        }
    }
    Ok(out)
}

/// Unzips `fmu` into `dest` (an empty directory).
pub fn extract(fmu: &Path, dest: &Path, limits: ExtractLimits) -> Result<(), ImportError> {
    let bytes = std::fs::read(fmu).map_err(|source| ImportError::Io {
        path: fmu.to_path_buf(),
        source,
    })?;
    extract_bytes(fmu, &bytes, dest, limits)
}

/// Opens the archive `bytes` (the content of `fmu`, named in errors).
fn open<'a>(fmu: &Path, bytes: &'a [u8]) -> Result<zip::ZipArchive<Cursor<&'a [u8]>>, ImportError> {
    zip::ZipArchive::new(Cursor::new(bytes)).map_err(|source| ImportError::NotAZip {
        path: fmu.to_path_buf(),
        reason: source.to_string(),
    })
}

/// Whether `dir` holds what the archive `fmu` unpacks to (see [`matches`]); reads only the
/// archive's central directory.
pub(crate) fn matches_file(fmu: &Path, dir: &Path) -> Result<bool, ImportError> {
    let file = File::open(fmu).map_err(|source| ImportError::Io {
        path: fmu.to_path_buf(),
        source,
    })?;
    matches(fmu, std::io::BufReader::new(file), dir)
}

/// Whether `dir` holds what the archive `reader` (the content of `fmu`, named in errors)
/// unpacks to: every file entry present as a regular file of the size and the CRC-32 the
/// archive's central directory gives, so that a cached file changed in place, even to the
/// same size (a library, the modelDescription.xml, a resource), is not used under the
/// `.fmu`'s SHA-256 (see `Unpack::Cache`). CRC-32 finds accidental damage, not a
/// deliberate change: the cache folder is private (0700).
pub(crate) fn matches<R: Read + Seek>(
    fmu: &Path,
    reader: R,
    dir: &Path,
) -> Result<bool, ImportError> {
    let mut zip = zip::ZipArchive::new(reader).map_err(|source| ImportError::NotAZip {
        path: fmu.to_path_buf(),
        reason: source.to_string(),
    })?;
    for i in 0..zip.len() {
        let entry = zip.by_index_raw(i).map_err(|source| ImportError::NotAZip {
            path: fmu.to_path_buf(),
            reason: source.to_string(),
        })?;
        let name = entry.name().to_string();
        if entry.is_dir() || name.ends_with('/') {
            continue;
        }
        let Ok(rel) = safe_relative_path(&name) else {
            return Ok(false);
        };
        let path = dir.join(rel);
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.is_file() && m.len() == entry.size() => {}
            _ => return Ok(false),
        }
        if crc32_of(&path).ok() != Some(entry.crc32()) {
            return Ok(false);
        }
    }
    Ok(true)
}

/// CRC-32 (IEEE, as zip uses) of a file's content.
fn crc32_of(path: &Path) -> std::io::Result<u32> {
    let mut file = File::open(path)?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            return Ok(hasher.finalize());
        }
        hasher.update(&buf[..n]);
    }
}

/// Unzips the archive `bytes` (the content of `fmu`, named in errors) into `dest` (an empty
/// directory).
pub(crate) fn extract_bytes(
    fmu: &Path,
    bytes: &[u8],
    dest: &Path,
    limits: ExtractLimits,
) -> Result<(), ImportError> {
    let mut zip = open(fmu, bytes)?;
    if zip.len() > limits.max_entries {
        return Err(ImportError::TooManyEntries {
            count: zip.len(),
            limit: limits.max_entries,
        });
    }
    let mut written: u64 = 0;
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(|source| ImportError::NotAZip {
            path: fmu.to_path_buf(),
            reason: source.to_string(),
        })?;
        let name = entry.name().to_string();
        let rel = safe_relative_path(&name).map_err(|reason| ImportError::UnsafeEntry {
            entry: name.clone(),
            reason,
        })?;
        if entry.is_symlink() {
            return Err(ImportError::UnsafeEntry {
                entry: name,
                reason: "symlink entry".into(),
            });
        }
        let target = dest.join(&rel);
        let io_err = |source| ImportError::Io {
            path: target.clone(),
            source,
        };
        if entry.is_dir() || name.ends_with('/') {
            std::fs::create_dir_all(&target).map_err(io_err)?;
            continue;
        }
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent).map_err(io_err)?;
        }
        let mut out = File::create(&target).map_err(io_err)?;
        // Copy at most one byte more than the remaining budget, to detect an overrun.
        let budget = limits.max_total_bytes - written;
        let mut limited = (&mut entry).take(budget + 1);
        let mut buf = [0u8; 64 * 1024];
        loop {
            let n = limited.read(&mut buf).map_err(|e| ImportError::NotAZip {
                path: fmu.to_path_buf(),
                reason: format!("entry '{name}' cannot be decompressed: {e}"),
            })?;
            if n == 0 {
                break;
            }
            written += n as u64;
            if written > limits.max_total_bytes {
                return Err(ImportError::TooLarge {
                    limit: limits.max_total_bytes,
                });
            }
            out.write_all(&buf[..n]).map_err(io_err)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::safe_relative_path;

    #[test]
    fn traversal_and_absolute_names_are_refused() {
        assert!(safe_relative_path("../evil.so").is_err());
        assert!(safe_relative_path("binaries/../../evil").is_err());
        assert!(safe_relative_path("resources\\..\\..\\x").is_err());
        assert!(safe_relative_path("/etc/passwd").is_err());
        assert!(safe_relative_path("C:/x").is_err());
    }

    #[test]
    fn ordinary_names_map_to_relative_paths() {
        assert_eq!(
            safe_relative_path("binaries/linux64/a.so").unwrap(),
            std::path::PathBuf::from("binaries/linux64/a.so")
        );
        assert_eq!(
            safe_relative_path("./modelDescription.xml").unwrap(),
            std::path::PathBuf::from("modelDescription.xml")
        );
    }
}
