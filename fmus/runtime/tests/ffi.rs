mod model;
use model::Lag;

fmu_runtime::export_fmu!(Lag);

extern "C" {
    fn fmi2GetVersion() -> *const std::ffi::c_char;
}

#[test]
fn exports_compile() {
    let v = unsafe { std::ffi::CStr::from_ptr(fmi2GetVersion()) };
    assert_eq!(v.to_str().unwrap(), "2.0");
}
