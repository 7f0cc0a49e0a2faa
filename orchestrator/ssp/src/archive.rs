//! SSP archives (SSP 1.0, section 4: an `.ssp` is a zip with `SystemStructure.ssd` at its
//! root and the files it names, FMUs and parameter sets, under `resources/`): the form in which
//! FMI toolchains exchange a system.
//!
//! [`open`] unpacks one (with the FMU importer's checks: no entry outside the archive's folder,
//! no symlink, bounded size) into a private temporary folder and reads its
//! `SystemStructure.ssd` there, so that its components' sources resolve inside it.
//! [`rewrite_sources`] gives an `.ssd`'s text with its components' sources replaced, as an
//! archive writer needs.

use std::path::{Path, PathBuf};

use crate::SystemStructure;

/// The system structure's name inside an archive (SSP 1.0 section 4.2).
pub const SSD_NAME: &str = "SystemStructure.ssd";

/// Whether `path` names an SSP archive (by its extension, `.ssp`).
pub fn is_archive(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("ssp"))
}

/// An unpacked archive: its system structure (component sources resolving inside the
/// unpacked folder, which is removed when this is dropped).
pub struct Opened {
    pub structure: SystemStructure,
    dir: tempfile::TempDir,
}

impl Opened {
    /// The folder the archive is unpacked into.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }
}

/// A system archive that cannot be used: one line naming it.
#[derive(Debug, thiserror::Error)]
pub enum SspError {
    #[error("{}: {message}", path.display())]
    Archive { path: PathBuf, message: String },
    #[error(transparent)]
    Ssd(#[from] crate::SsdError),
    #[error("cannot write {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Unpacks the archive `path` and reads its `SystemStructure.ssd`.
pub fn open(path: &Path) -> Result<Opened, SspError> {
    let bad = |message: String| SspError::Archive {
        path: path.to_path_buf(),
        message,
    };
    let dir = tempfile::Builder::new()
        .prefix(".cradle-ssp-")
        .tempdir()
        .map_err(|e| bad(format!("cannot unpack it: {e}")))?;
    fmi_import::archive::extract(path, dir.path(), Default::default())
        .map_err(|e| bad(format!("not a usable SSP archive: {e}")))?;
    let ssd = dir.path().join(SSD_NAME);
    if !ssd.is_file() {
        return Err(bad(format!(
            "no {SSD_NAME} at the root of the archive (SSP 1.0 section 4.2)"
        )));
    }
    let text = std::fs::read_to_string(&ssd).map_err(|e| bad(format!("{SSD_NAME}: {e}")))?;
    // Messages name the files inside the archive.
    let mut structure = SystemStructure::parse_in(&text, &path.join(SSD_NAME), dir.path(), path)?;
    structure.file = path.to_path_buf();
    Ok(Opened { structure, dir })
}

/// The `.ssd` text with the `source` of every `ssd:Component` replaced by `sources[name]`.
pub fn rewrite_sources(
    text: &str,
    file: &Path,
    sources: &[(String, String)],
) -> Result<String, SspError> {
    use quick_xml::events::{BytesStart, Event};
    let bad = |message: String| SspError::Archive {
        path: file.to_path_buf(),
        message,
    };
    let mut reader = quick_xml::Reader::from_str(text);
    let mut writer = quick_xml::Writer::new(Vec::new());
    loop {
        let event = reader.read_event().map_err(|e| bad(format!("XML: {e}")))?;
        let rewrite = |e: &BytesStart<'_>| -> Result<Option<BytesStart<'static>>, SspError> {
            if e.local_name().as_ref() != b"Component" {
                return Ok(None);
            }
            let mut name = None;
            for a in e.attributes() {
                let a = a.map_err(|x| bad(format!("XML: {x}")))?;
                if a.key.as_ref() == b"name" {
                    name = Some(String::from_utf8_lossy(&a.value).into_owned());
                }
            }
            let Some(new) = name.and_then(|n| sources.iter().find(|(c, _)| *c == n)) else {
                return Ok(None);
            };
            let tag = String::from_utf8_lossy(e.name().as_ref()).into_owned();
            let mut out = BytesStart::new(tag);
            for a in e.attributes() {
                let a = a.map_err(|x| bad(format!("XML: {x}")))?;
                if a.key.as_ref() == b"source" {
                    out.push_attribute(("source", new.1.as_str()));
                } else {
                    out.push_attribute(a);
                }
            }
            Ok(Some(out))
        };
        let written = match &event {
            Event::Eof => break,
            Event::Start(e) => rewrite(e)?.map(Event::Start),
            Event::Empty(e) => rewrite(e)?.map(Event::Empty),
            _ => None,
        };
        writer
            .write_event(written.unwrap_or(event))
            .map_err(|e| bad(format!("XML: {e}")))?;
    }
    String::from_utf8(writer.into_inner()).map_err(|_| bad("not UTF-8".into()))
}

/// Escapes text for an XML attribute value.
pub(crate) fn attr(s: &str) -> String {
    quick_xml::escape::escape(s).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn component_sources_are_rewritten_and_the_rest_kept() {
        let text = "<?xml version=\"1.0\"?>\n<!-- a system -->\n<ssd:SystemStructureDescription xmlns:ssd=\"x\">\n  <ssd:Component name=\"a\" source=\"../a.fmu\" type=\"application/x-fmu-sharedlibrary\">\n    <ssd:Connectors/>\n  </ssd:Component>\n  <ssd:Component source='b.fmu' name=\"b\"/>\n</ssd:SystemStructureDescription>\n";
        let out = rewrite_sources(
            text,
            Path::new("s.ssd"),
            &[
                ("a".into(), "resources/a.fmu".into()),
                ("b".into(), "resources/b&c.fmu".into()),
            ],
        )
        .unwrap();
        assert_eq!(
            out,
            text.replace("source=\"../a.fmu\"", "source=\"resources/a.fmu\"")
                .replace("source='b.fmu'", "source=\"resources/b&amp;c.fmu\"")
        );
    }
}
