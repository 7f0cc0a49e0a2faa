//! The instance's log: `logger.c` formats each FMU message and calls [`log_sink`], which
//! cuts it to a bounded size, prints or forwards it as asked, and keeps it in the
//! instance's [`LogBuffer`] (bounded in count and in bytes).

use std::collections::VecDeque;
use std::ffi::{c_char, c_int, c_void, CStr};
use std::sync::{Arc, Mutex};

use crate::Status;

/// One message the FMU logged.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRecord {
    pub instance_name: String,
    pub status: Status,
    pub category: String,
    pub message: String,
}

/// Where an instance forwards its log records (besides its own buffer).
pub type LogSink = Arc<dyn Fn(&LogRecord) + Send + Sync>;
/// Records kept per instance; older ones are dropped beyond this (a long run may log a lot).
const MAX_RECORDS: usize = 10_000;
/// Bytes of one message kept (the rest is cut, and the record says how much): an FMU may log
/// megabytes in one call.
const MAX_MESSAGE_BYTES: usize = 64 * 1024;
/// Bytes of text kept per instance (names, categories and messages); older records are
/// dropped beyond this, so the buffer is bounded in memory, not only in count.
const MAX_BUFFER_BYTES: usize = 4 * 1024 * 1024;

/// An instance's log records, bounded by [`MAX_RECORDS`] and [`MAX_BUFFER_BYTES`].
#[derive(Debug, Default)]
pub(super) struct LogBuffer {
    pub(super) records: VecDeque<LogRecord>,
    /// Text bytes of `records`.
    bytes: usize,
}

impl LogBuffer {
    fn size(r: &LogRecord) -> usize {
        r.instance_name.len() + r.category.len() + r.message.len()
    }

    /// Keeps `record`, dropping the oldest records while either bound is exceeded.
    fn push(&mut self, record: LogRecord) {
        self.bytes += Self::size(&record);
        self.records.push_back(record);
        while self.records.len() > MAX_RECORDS
            || (self.bytes > MAX_BUFFER_BYTES && self.records.len() > 1)
        {
            if let Some(old) = self.records.pop_front() {
                self.bytes -= Self::size(&old);
            }
        }
    }

    pub(super) fn back(&self) -> Option<&LogRecord> {
        self.records.back()
    }
}

/// The text of a C string, at most `max` bytes of it (cut at a character boundary, with how
/// many bytes were cut).
fn bounded_text(bytes: &[u8], max: usize) -> String {
    if bytes.len() <= max {
        return String::from_utf8_lossy(bytes).into_owned();
    }
    let mut text = String::from_utf8_lossy(&bytes[..max]).into_owned();
    // A multi-byte character cut in two ends in U+FFFD: drop it.
    if text.ends_with('\u{FFFD}') {
        text.pop();
    }
    text.push_str(&format!(" ... [{} more bytes cut]", bytes.len() - max));
    text
}

/// The per-instance object `componentEnvironment` points to. `#[repr(C)]` with `sink` first:
/// `logger.c` reads that field to call back into Rust.
#[repr(C)]
pub(super) struct LogEnv {
    pub(super) sink:
        unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char),
    pub(super) instance_name: String,
    pub(super) verbose: bool,
    pub(super) forward: Option<LogSink>,
    pub(super) records: Mutex<LogBuffer>,
}

/// Called by `cradle_fmi2_logger` (logger.c) with the formatted message.
pub(super) unsafe extern "C" fn log_sink(
    env: *mut c_void,
    instance_name: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
) {
    let text = |p: *const c_char| {
        if p.is_null() {
            String::new()
        } else {
            // SAFETY: the FMU passes NUL-terminated strings valid during the call (FMI 2.0 2.1.5).
            bounded_text(unsafe { CStr::from_ptr(p) }.to_bytes(), MAX_MESSAGE_BYTES)
        }
    };
    // SAFETY: `env` is the `LogEnv` we boxed for this instance; it outlives the component.
    let env = unsafe { &*(env as *const LogEnv) };
    let mut record = LogRecord {
        instance_name: text(instance_name),
        status: Status::from_raw(status),
        category: text(category),
        message: text(message),
    };
    if record.instance_name.is_empty() {
        record.instance_name = env.instance_name.clone();
    }
    // Never let a panic (e.g. in the user's sink) unwind into the FMU's C frames.
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        if env.verbose {
            eprintln!(
                "[{}] {} {}: {}",
                record.instance_name, record.status, record.category, record.message
            );
        }
        if let Some(f) = &env.forward {
            f(&record);
        }
        let mut recs = env.records.lock().unwrap_or_else(|p| p.into_inner());
        recs.push(record);
    }));
}
#[cfg(test)]
mod tests {
    use super::*;

    fn record(message: String) -> LogRecord {
        LogRecord {
            instance_name: "couch".into(),
            status: Status::Ok,
            category: "logAll".into(),
            message,
        }
    }

    #[test]
    fn a_huge_message_is_cut_and_says_how_much() {
        // 20 MB in one call: 64 KiB kept, the rest counted.
        let big = vec![b'x'; 20_000_000];
        let t = bounded_text(&big, MAX_MESSAGE_BYTES);
        assert!(t.starts_with(&"x".repeat(MAX_MESSAGE_BYTES)));
        assert!(t.ends_with(&format!(
            " ... [{} more bytes cut]",
            20_000_000 - MAX_MESSAGE_BYTES
        )));
        // A cut inside a two-byte character drops the half, never panics.
        let t = bounded_text("aé".as_bytes(), 2);
        assert_eq!(t, "a ... [1 more bytes cut]");
        assert_eq!(bounded_text(b"short", 10), "short");
    }

    #[test]
    fn the_buffer_is_bounded_in_bytes_and_in_count() {
        // 50 messages of 64 KiB each hold 3.2 MiB (all kept); 200 of them would hold 12.8 MiB:
        // the oldest go, the buffer stays within 4 MiB and keeps the newest.
        let mut b = LogBuffer::default();
        for k in 0..200 {
            b.push(record(format!(
                "{k:03}{}",
                "y".repeat(MAX_MESSAGE_BYTES - 3)
            )));
            assert!(b.bytes <= MAX_BUFFER_BYTES, "{} bytes after {k}", b.bytes);
            let sum: usize = b.records.iter().map(LogBuffer::size).sum();
            assert_eq!(sum, b.bytes);
        }
        assert!(b.back().unwrap().message.starts_with("199"));
        assert!(b.records.len() < 200 && b.records.len() > 50);
        // Small records: the count bound.
        let mut b = LogBuffer::default();
        for k in 0..(MAX_RECORDS + 5) {
            b.push(record(k.to_string()));
        }
        assert_eq!(b.records.len(), MAX_RECORDS);
        assert_eq!(b.records.front().unwrap().message, "5");
    }
}
