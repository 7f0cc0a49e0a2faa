//! Compiles the C test logger, only for the crate's own tests (feature `c-test-logger`,
//! switched on by the self dev-dependency in Cargo.toml). FMU builds compile no C.
fn main() {
    println!("cargo:rerun-if-changed=tests/c/test_logger.c");
    if std::env::var_os("CARGO_FEATURE_C_TEST_LOGGER").is_some() {
        cc::Build::new()
            .file("tests/c/test_logger.c")
            .warnings(true)
            .compile("cradle_test_logger");
    }
}
