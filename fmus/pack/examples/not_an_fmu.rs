//! A shared library that is not an FMU (packager test fixture).
#[unsafe(no_mangle)]
pub extern "C" fn something_else() -> i32 {
    42
}
