//! A library whose `cradle_model_description` returns malformed XML (packager test fixture).
use std::ffi::c_char;

const XML: &str =
    "<?xml version=\"1.0\"?>\n<fmiModelDescription fmiVersion=\"2.0\" modelName=\"Broken\"";

/// # Safety
/// `buf` is null or has room for `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn cradle_model_description(buf: *mut c_char, len: usize) -> usize {
    if !buf.is_null() {
        let n = XML.len().min(len);
        unsafe { std::ptr::copy_nonoverlapping(XML.as_ptr(), buf as *mut u8, n) };
    }
    XML.len()
}
