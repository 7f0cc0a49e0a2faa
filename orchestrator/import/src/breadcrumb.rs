//! A breadcrumb another process can read after this one died: which FMI function of which
//! instance was called last (`cradle run --isolate`: the supervisor names it in the cause of a
//! trial whose worker crashed or hung).
//!
//! A 4 KiB file mapped shared into memory (a plain store per FMI call, no system call; the
//! kernel keeps the page when the process dies, however it dies). Layout: bytes 0..4 the
//! 1-based slot of the instance called last (little-endian u32, 0: none yet), 4..36 the FMI
//! function's name (NUL-padded), then 63 slots of 64 bytes, each an instance name
//! (NUL-padded), registered as instances are made.

use std::fs::OpenOptions;
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};

const SIZE: usize = 4096;
const FUNCTION: std::ops::Range<usize> = 4..36;
const SLOT_BYTES: usize = 64;
const SLOTS: usize = (SIZE - SLOT_BYTES) / SLOT_BYTES;

/// The breadcrumb file of a process, mapped.
pub struct Breadcrumb {
    ptr: *mut u8,
    slots: AtomicU32,
}

// SAFETY: the mapping lives as long as the Breadcrumb; writes are plain byte stores that a
// reader in another process reads only after this one ended (a torn name is possible when
// two threads call at once, and harmless: the breadcrumb is a hint for a message).
unsafe impl Send for Breadcrumb {}
unsafe impl Sync for Breadcrumb {}

impl std::fmt::Debug for Breadcrumb {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Breadcrumb")
    }
}

impl Breadcrumb {
    /// Creates (or empties) the file `path` and maps it.
    pub fn create(path: &Path) -> std::io::Result<Breadcrumb> {
        use std::os::unix::io::AsRawFd;
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)?;
        file.set_len(SIZE as u64)?;
        // SAFETY: a fresh shared read-write mapping of the whole (SIZE-byte) file; the file
        // may be closed after mmap, the mapping stays valid until munmap in Drop.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                SIZE,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        Ok(Breadcrumb {
            ptr: ptr.cast(),
            slots: AtomicU32::new(0),
        })
    }

    fn write(&self, at: usize, bytes: &[u8], width: usize) {
        let n = bytes.len().min(width);
        // SAFETY: at + width <= SIZE at every call site; the mapping is SIZE bytes.
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), self.ptr.add(at), n);
            std::ptr::write_bytes(self.ptr.add(at + n), 0, width - n);
        }
    }

    /// Registers an instance name; its slot (1-based, 0 when the table is full).
    pub fn register(&self, name: &str) -> u32 {
        let slot = self.slots.fetch_add(1, Ordering::Relaxed) as usize;
        if slot >= SLOTS {
            return 0;
        }
        self.write(SLOT_BYTES * (slot + 1), name.as_bytes(), SLOT_BYTES);
        slot as u32 + 1
    }

    /// Records that `function` of the instance in `slot` is being called.
    pub fn call(&self, slot: u32, function: &str) {
        self.write(0, &slot.to_le_bytes(), 4);
        self.write(FUNCTION.start, function.as_bytes(), FUNCTION.len());
    }
}

impl Drop for Breadcrumb {
    fn drop(&mut self) {
        // SAFETY: the mapping made in create, unmapped once.
        unsafe {
            libc::munmap(self.ptr.cast(), SIZE);
        }
    }
}

/// Reads a breadcrumb file: the FMI function called last and its instance's name, if any.
pub fn read(path: &Path) -> Option<(String, String)> {
    let bytes = std::fs::read(path).ok()?;
    if bytes.len() < SIZE {
        return None;
    }
    let text = |b: &[u8]| {
        let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
        String::from_utf8_lossy(&b[..end]).into_owned()
    };
    let slot = u32::from_le_bytes(bytes[0..4].try_into().ok()?) as usize;
    if slot == 0 || slot > SLOTS {
        return None;
    }
    let function = text(&bytes[FUNCTION]);
    let instance = text(&bytes[SLOT_BYTES * slot..SLOT_BYTES * (slot + 1)]);
    Some((function, instance))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_call_is_read_back_from_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("crumb");
        let b = Breadcrumb::create(&path).unwrap();
        assert_eq!(read(&path), None, "no call yet");
        let couch = b.register("couch");
        let xray = b.register("xray");
        b.call(couch, "fmi2DoStep");
        b.call(xray, "fmi2GetReal");
        assert_eq!(
            read(&path),
            Some(("fmi2GetReal".to_string(), "xray".to_string()))
        );
        // Still readable after the mapping is gone (as after the process died).
        drop(b);
        assert_eq!(
            read(&path),
            Some(("fmi2GetReal".to_string(), "xray".to_string()))
        );
    }
}
