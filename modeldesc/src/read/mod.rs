//! Reading modelDescription.xml.
//!
//! Two passes: quick-xml's event reader builds a small element tree (names, unescaped
//! attributes, children, byte offset of each start tag), then the tree is converted into
//! the data model. Elements and attributes the converter does not ask for — vendor
//! extensions, `VendorAnnotations`, `Annotations`, `SourceFiles`, FMI 3 leftovers — are
//! simply never looked at, so they cannot make reading fail. Only well-formedness and
//! the attributes FMI 2.0 requires are enforced here; everything else is left to
//! [`crate::validate`]. Pass 1 is here, pass 2 in `convert`.

mod convert;
#[cfg(test)]
mod tests;

use crate::model::*;
use convert::Converter;
use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

/// A modelDescription.xml that could not be read; the message names line and column.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct ParseError {
    pub message: String,
    pub line: Option<usize>,
    pub column: Option<usize>,
}

impl ParseError {
    /// An error at byte `offset` of `xml`; `what` is prefixed to "at line L, column C: ".
    fn at(xml: &str, offset: usize, what: &str, detail: impl std::fmt::Display) -> ParseError {
        let (line, column) = line_column(xml, offset);
        ParseError {
            message: format!("{what} at line {line}, column {column}: {detail}"),
            line: Some(line),
            column: Some(column),
        }
    }
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

impl ModelDescription {
    /// Parses an FMI 2.0 modelDescription.xml.
    ///
    /// Absent optional attributes take their FMI 2.0 defaults (causality="local",
    /// variability="continuous", capability flags false, ...). Fails on malformed XML
    /// (with line and column), on a missing required attribute (naming the element and,
    /// when known, the variable) and on attribute values that do not parse (naming the
    /// variable and the attribute). Does not check the spec's consistency rules; run
    /// [`crate::validate`] for those.
    pub fn from_xml(xml: &str) -> Result<ModelDescription, ParseError> {
        let root = parse_tree(xml)?;
        Converter { xml }.model_description(&root)
    }
}

// ---------------------------------------------------------------------------------------
// Pass 1: XML text -> element tree.
// ---------------------------------------------------------------------------------------

/// One element: its name, unescaped attributes in document order, child elements and the
/// byte offset of its `<`. Text content is dropped: FMI 2.0 has none.
#[derive(Debug)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    children: Vec<Element>,
    offset: usize,
}

impl Element {
    fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.name == name)
    }

    fn children_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Element> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }
}

fn parse_tree(xml: &str) -> Result<Element, ParseError> {
    // quick-xml skips a byte-order mark without counting it in its positions; strip it
    // here and add its length back, so that offsets stay offsets into `xml`.
    let (body, bom) = match xml.strip_prefix('\u{FEFF}') {
        Some(body) => (body, '\u{FEFF}'.len_utf8() as u64),
        None => (xml, 0),
    };
    let malformed = |offset: u64, detail: &dyn std::fmt::Display| {
        ParseError::at(xml, offset as usize, "malformed XML", detail)
    };
    let mut reader = Reader::from_str(body);
    // Start and end tag names must match (quick-xml's default, stated because we rely on it).
    reader.config_mut().check_end_names = true;

    let mut stack: Vec<Element> = Vec::new();
    let mut root: Option<Element> = None;
    loop {
        // With text left untrimmed, the position before an event is the `<` of its markup.
        let offset = reader.buffer_position() + bom;
        let event = reader
            .read_event()
            .map_err(|e| malformed(reader.error_position() + bom, &e))?;
        match event {
            Event::Start(start) | Event::Empty(start) if root.is_some() && stack.is_empty() => {
                let name = String::from_utf8_lossy(start.name().as_ref()).into_owned();
                return Err(malformed(
                    offset,
                    &format!("element <{name}> after the end of the root element"),
                ));
            }
            Event::Start(start) => {
                stack.push(element(xml, &start, offset as usize)?);
            }
            Event::Empty(start) => {
                let el = element(xml, &start, offset as usize)?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::End(_) => {
                // quick-xml has checked that the name matches the open element.
                let el = stack.pop().expect("quick-xml reports unmatched end tags");
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::Text(text)
                if stack.is_empty() && !text.iter().all(|b| b.is_ascii_whitespace()) =>
            {
                return Err(malformed(offset, &"text outside the root element"));
            }
            Event::Eof => break,
            // Text, CDATA, comments, declarations, processing instructions, DOCTYPE,
            // entity references in text: FMI 2.0 gives them no meaning.
            _ => {}
        }
    }
    if let Some(open) = stack.last() {
        let (line, column) = line_column(xml, open.offset);
        return Err(malformed(
            xml.len() as u64,
            &format!("unexpected end of document: <{}> opened at line {line}, column {column} is not closed", open.name),
        ));
    }
    root.ok_or_else(|| malformed(xml.len() as u64, &"the document has no root element"))
}

fn element(xml: &str, start: &BytesStart, offset: usize) -> Result<Element, ParseError> {
    let name = String::from_utf8_lossy(start.name().as_ref()).into_owned();
    let mut attrs = Vec::new();
    for attr in start.attributes() {
        let attr = attr.map_err(|e| {
            ParseError::at(
                xml,
                offset,
                "malformed XML",
                format_args!("in <{name}>: {e}"),
            )
        })?;
        let key = String::from_utf8_lossy(attr.key.as_ref()).into_owned();
        let value = attr.unescape_value().map_err(|e| {
            ParseError::at(
                xml,
                offset,
                "malformed XML",
                format_args!("in attribute {key} of <{name}>: {e}"),
            )
        })?;
        attrs.push((key, value.into_owned()));
    }
    Ok(Element {
        name,
        attrs,
        children: Vec::new(),
        offset,
    })
}
