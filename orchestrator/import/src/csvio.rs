//! CSV files in the FMI cross-check format, read and written the way FMPy 0.3.32 does
//! (`fmpy/util.py`: `read_csv`, `write_csv`).
//!
//! Reading: the first line holds the column names (surrounding double quotes stripped); every
//! other line holds numbers, the first column being time. FMPy splits on `,` and converts each
//! cell with Python's `float()`; we do the same, but where FMPy would raise a bare
//! `ValueError` (or silently accept decreasing time) we name the line and column.
//!
//! Writing: a quoted header `"time","x",...`, then one line per row. FMPy writes each cell with
//! `str()` of its NumPy scalar: shortest round-trip decimal for reals, plain integers, and
//! `True`/`False` for Booleans. Reals are written with [`py_repr`], which spells the shortest
//! round-trip digits exactly as Python does (`0.1`, `1.0`, `1e-05`, `1e+16`), so the files are
//! byte-for-byte those FMPy writes; readers should still compare numbers numerically.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::simulate::{SimulationResult, Value};

/// An input CSV that cannot be used, naming the line and column at fault.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    #[error("cannot read '{}': {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("'{}' is empty: expected a header line and at least one row", path.display())]
    Empty { path: PathBuf },
    #[error("'{}' line {line}: column {column} ('{name}') holds '{text}', which is not a number", path.display())]
    NonNumeric {
        path: PathBuf,
        line: usize,
        column: usize,
        name: String,
        text: String,
    },
    #[error("'{}' line {line}: {found} cells, but the header has {expected} columns", path.display())]
    Ragged {
        path: PathBuf,
        line: usize,
        expected: usize,
        found: usize,
    },
    #[error("'{}' line {line}: time {time} is before the previous row's time {previous}; time must not decrease", path.display())]
    DecreasingTime {
        path: PathBuf,
        line: usize,
        time: f64,
        previous: f64,
    },
    #[error("'{}' line {line}: the time must be a finite number", path.display())]
    NonFiniteTime { path: PathBuf, line: usize },
    #[error("'{}': column {column} has an empty name", path.display())]
    EmptyName { path: PathBuf, column: usize },
    #[error("'{}': column '{name}' appears twice in the header", path.display())]
    DuplicateName { path: PathBuf, name: String },
}

/// Input signals: a time column and named value columns, as FMPy's structured array.
#[derive(Debug, Clone, PartialEq)]
pub struct Signals {
    /// Name of the first (time) column as written in the file.
    pub time_name: String,
    pub time: Vec<f64>,
    /// (column name, values), in file order, without the time column.
    pub columns: Vec<(String, Vec<f64>)>,
}

/// Python's `float()` on a cell: surrounding whitespace allowed; `inf`, `nan` in any case.
fn parse_float(cell: &str) -> Option<f64> {
    let s = cell.trim();
    if s.is_empty() {
        return None;
    }
    let lower = s.to_ascii_lowercase();
    let body = lower.trim_start_matches(['+', '-']);
    if body == "infinity" || body == "inf" || body == "nan" {
        let v = if body == "nan" {
            f64::NAN
        } else {
            f64::INFINITY
        };
        return Some(if lower.starts_with('-') { -v } else { v });
    }
    s.parse::<f64>().ok()
}

/// Reads an input CSV (FMPy `read_csv` semantics plus checks, see the module doc).
pub fn read_signals(path: &Path) -> Result<Signals, CsvError> {
    let text = std::fs::read_to_string(path).map_err(|source| CsvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end()));
    let Some((_, header)) = lines.next() else {
        return Err(CsvError::Empty {
            path: path.to_path_buf(),
        });
    };
    let names: Vec<String> = header
        .split(',')
        .map(|n| n.trim().trim_matches('"').to_string())
        .collect();
    for (i, n) in names.iter().enumerate() {
        if n.is_empty() {
            return Err(CsvError::EmptyName {
                path: path.to_path_buf(),
                column: i + 1,
            });
        }
        if names[..i].contains(n) {
            return Err(CsvError::DuplicateName {
                path: path.to_path_buf(),
                name: n.clone(),
            });
        }
    }
    let mut time = Vec::new();
    let mut columns: Vec<Vec<f64>> = vec![Vec::new(); names.len() - 1];
    for (line, row) in lines {
        if row.trim().is_empty() {
            continue; // a trailing blank line
        }
        let cells: Vec<&str> = row.split(',').collect();
        if cells.len() != names.len() {
            return Err(CsvError::Ragged {
                path: path.to_path_buf(),
                line,
                expected: names.len(),
                found: cells.len(),
            });
        }
        for (c, cell) in cells.iter().enumerate() {
            let v = parse_float(cell).ok_or_else(|| CsvError::NonNumeric {
                path: path.to_path_buf(),
                line,
                column: c + 1,
                name: names[c].clone(),
                text: cell.trim().to_string(),
            })?;
            if c == 0 {
                if !v.is_finite() {
                    return Err(CsvError::NonFiniteTime {
                        path: path.to_path_buf(),
                        line,
                    });
                }
                if let Some(&previous) = time.last() {
                    if v < previous {
                        return Err(CsvError::DecreasingTime {
                            path: path.to_path_buf(),
                            line,
                            time: v,
                            previous,
                        });
                    }
                }
                time.push(v);
            } else {
                columns[c - 1].push(v);
            }
        }
    }
    if time.is_empty() {
        return Err(CsvError::Empty {
            path: path.to_path_buf(),
        });
    }
    let mut names = names.into_iter();
    let time_name = names.next().expect("header has at least one name");
    Ok(Signals {
        time_name,
        time,
        columns: names.zip(columns).collect(),
    })
}

/// Python's `repr()` of a float (= NumPy's `str()` of a float64): the shortest digits that
/// round-trip, positional for exponents -4..=15 (with `.0` on whole numbers), otherwise
/// scientific with a signed, at least two-digit exponent.
pub fn py_repr(x: f64) -> String {
    if x.is_nan() {
        return "nan".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf".into() } else { "-inf".into() };
    }
    if x == 0.0 {
        return if x.is_sign_negative() {
            "-0.0".into()
        } else {
            "0.0".into()
        };
    }
    let sci = format!("{x:e}"); // shortest round-trip digits, e.g. "3.329116117646134e-5"
    let (mantissa, exp) = sci
        .split_once('e')
        .expect("LowerExp always has an exponent");
    let exp: i32 = exp.parse().expect("integer exponent");
    if (-4..16).contains(&exp) {
        let pos = format!("{x}"); // shortest round-trip digits, positional
        if pos.contains('.') {
            pos
        } else {
            pos + ".0"
        }
    } else {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{mantissa}e{sign}{:02}", exp.abs())
    }
}

/// Writes a result as FMPy's `write_csv` does (see the module doc).
pub fn write_result(out: &mut impl Write, result: &SimulationResult) -> std::io::Result<()> {
    let header: Vec<String> = std::iter::once("time")
        .chain(result.names.iter().map(String::as_str))
        .map(|n| format!("\"{n}\""))
        .collect();
    writeln!(out, "{}", header.join(","))?;
    for row in &result.rows {
        write!(out, "{}", py_repr(row.time))?;
        for v in &row.values {
            match v {
                Value::Real(x) => write!(out, ",{}", py_repr(*x))?,
                Value::Integer(i) => write!(out, ",{i}")?,
                Value::Boolean(b) => write!(out, ",{}", if *b { "True" } else { "False" })?,
            }
        }
        writeln!(out)?;
    }
    Ok(())
}

/// Writes `result` to `path` atomically: into a temporary file in the same directory, renamed
/// over `path` only when complete, so a failure never leaves a partial file.
pub fn write_result_file(path: &Path, result: &SimulationResult) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".cradle-out-")
        .suffix(".csv")
        .tempfile_in(&dir)?;
    {
        let mut w = std::io::BufWriter::new(tmp.as_file_mut());
        write_result(&mut w, result)?;
        w.flush()?;
    }
    tmp.as_file().sync_all()?;
    persist_readable(tmp, path)
}

/// Moves a finished temporary file to `path` (an atomic rename), readable by everyone as the
/// other result files are (tempfile creates it private, 0600).
pub fn persist_readable(tmp: tempfile::NamedTempFile, path: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o644))?;
    }
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_float_spellings_parse() {
        // Python: float(' 1.5 ') == 1.5, float('1e-3') == 0.001, float('-inf'), float('NaN').
        assert_eq!(parse_float(" 1.5 "), Some(1.5));
        assert_eq!(parse_float("1e-3"), Some(0.001));
        assert_eq!(parse_float("-inf"), Some(f64::NEG_INFINITY));
        assert!(parse_float("NaN").unwrap().is_nan());
        assert_eq!(parse_float("abc"), None);
        assert_eq!(parse_float(""), None);
    }

    #[test]
    fn reals_are_spelled_as_python_repr_spells_them() {
        // Each expected string is Python 3.11's repr() of the same float.
        for (x, py) in [
            (0.1, "0.1"),
            (1.0, "1.0"),
            (-2.5, "-2.5"),
            (0.0001, "0.0001"),
            (0.00001, "1e-05"),
            (3.329116117646134e-5, "3.329116117646134e-05"),
            (1e15, "1000000000000000.0"),
            (1e16, "1e+16"),
            (1.2345678901234568e17, "1.2345678901234568e+17"),
            (1e-300, "1e-300"),
            (0.30000000000000004, "0.30000000000000004"),
            (-0.0, "-0.0"),
            (f64::NAN, "nan"),
            (f64::NEG_INFINITY, "-inf"),
        ] {
            assert_eq!(py_repr(x), py, "{x:e}");
        }
    }

    #[test]
    fn python_spelling_round_trips() {
        for x in [
            0.1f64,
            1.0 / 3.0,
            0.30000000000000004,
            1e-300,
            6.02214076e23,
            -0.0,
        ] {
            let s = py_repr(x);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{s}");
        }
    }
}
