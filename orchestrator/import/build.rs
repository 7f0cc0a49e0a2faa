//! Compiles the C shim that turns the FMI 2.0 variadic logger into a plain call (see src/logger.c).
fn main() {
    println!("cargo:rerun-if-changed=src/logger.c");
    cc::Build::new()
        .file("src/logger.c")
        .warnings(true)
        .compile("cradle_fmi_logger");
}
