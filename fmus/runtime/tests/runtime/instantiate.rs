//! fmi2Instantiate's checks and resource URIs, strings and the debug-logging categories.

use super::*;

// ---------------------------------------------------------------- instantiate

#[test]
fn instantiate_refuses_wrong_guid_type_or_callbacks() {
    let m = Master::new();
    let c = m.instantiate_with(
        "a",
        1,
        Some("{00000000-0000-0000-0000-000000000000}"),
        None,
        false,
    );
    assert!(c.is_null());
    let e = m.last();
    assert_eq!(e.instance, "a");
    assert!(
        e.message.contains(
            "fmuGUID {00000000-0000-0000-0000-000000000000} does not match this binary's"
        ),
        "{}",
        e.message
    );
    let c = m.instantiate_with("b", 0, None, None, false);
    assert!(c.is_null());
    m.assert_logged(&["fmuType = 0", "Co-Simulation"]);
    // No callbacks / no logger: NULL without a crash.
    let name = CString::new("x").unwrap();
    let guid = CString::new(Master::guid()).unwrap();
    let c = unsafe {
        ffi::instantiate::<Lag>(
            name.as_ptr(),
            1,
            guid.as_ptr(),
            std::ptr::null(),
            std::ptr::null(),
            0,
            0,
        )
    };
    assert!(c.is_null());
    let mut cb = m.callbacks;
    cb.logger = None;
    let c = unsafe {
        ffi::instantiate::<Lag>(name.as_ptr(), 1, guid.as_ptr(), std::ptr::null(), &cb, 0, 0)
    };
    assert!(c.is_null());
}

#[test]
fn resource_location_uris_are_decoded() {
    use std::path::PathBuf;
    assert_eq!(
        ffi::resource_path("file:///tmp/a%20b/resources"),
        Some(PathBuf::from("/tmp/a b/resources"))
    );
    assert_eq!(
        ffi::resource_path("file:/tmp/x"),
        Some(PathBuf::from("/tmp/x"))
    );
    assert_eq!(
        ffi::resource_path("file://localhost/tmp/x/"),
        Some(PathBuf::from("/tmp/x/"))
    );
    assert_eq!(ffi::resource_path("file://otherhost/tmp/x"), None);
    assert_eq!(ffi::resource_path("http://example.invalid/x"), None);
    assert_eq!(ffi::resource_path("file:///bad%zz"), None);
    assert_eq!(ffi::resource_path("file:///trunc%2"), None);
    let m = Master::new();
    let c = m.instantiate_with("a", 1, None, Some("file:///opt/fmu%2Dx/resources"), false);
    assert_eq!(
        inst(c).model().resources.as_deref(),
        Some(std::path::Path::new("/opt/fmu-x/resources"))
    );
    free(c);
    let c = m.instantiate_with("b", 1, None, Some("ftp://x/y"), false);
    assert!(!c.is_null());
    assert_eq!(inst(c).model().resources, None);
    m.assert_logged(&["not a file: URI"]);
    free(c);
}

// ---------------------------------------------------------------- strings and logging

#[test]
fn returned_strings_live_until_the_next_get_string() {
    let m = Master::new();
    let c = m.ready("a");
    let vrs = [LABEL, ECHO];
    let mut p: [fmi2String; 2] = [std::ptr::null(); 2];
    assert_eq!(
        unsafe { ffi::get_string::<Lag>(c, vrs.as_ptr(), 2, p.as_mut_ptr()) },
        fmi2OK
    );
    // Other calls in between do not invalidate them.
    step(c, 0.0, 0.1);
    real(c, Y);
    set_r(c, U, 1.0);
    let read = |q: fmi2String| unsafe { CStr::from_ptr(q) }.to_str().unwrap().to_string();
    assert_eq!(read(p[0]), "lag");
    assert_eq!(read(p[1]), "LAG");
    let mut q: [fmi2String; 2] = [std::ptr::null(); 2];
    assert_eq!(
        unsafe { ffi::get_string::<Lag>(c, vrs.as_ptr(), 2, q.as_mut_ptr()) },
        fmi2OK
    );
    assert_eq!(
        (read(q[0]), read(q[1])),
        ("lag".to_string(), "LAG".to_string())
    );
    free(c);
}

#[test]
fn set_string_before_initialization_is_used() {
    let m = Master::new();
    let c = m.instantiate("a");
    let s = CString::new("grüße").unwrap();
    let p = s.as_ptr();
    assert_eq!(unsafe { ffi::set_string::<Lag>(c, &LABEL, 1, &p) }, fmi2OK);
    let null: fmi2String = std::ptr::null();
    assert_eq!(
        unsafe { ffi::set_string::<Lag>(c, &LABEL, 1, &null) },
        fmi2Error
    );
    m.assert_logged(&["`label` (vr 10) = NULL"]);
    free(c);
}

#[test]
fn debug_logging_categories() {
    let m = Master::new();
    let c = m.ready("a");
    // logCalls is off by default.
    step(c, 0.0, 0.1);
    assert!(m.entries().iter().all(|e| e.category != "logCalls"));
    let cats = [CString::new("logCalls").unwrap()];
    let ptrs: Vec<fmi2String> = cats.iter().map(|s| s.as_ptr()).collect();
    assert_eq!(
        unsafe { ffi::set_debug_logging::<Lag>(c, 1, 1, ptrs.as_ptr()) },
        fmi2OK
    );
    step(c, 0.1, 0.1);
    let e = m.last();
    assert_eq!(e.category, "logCalls");
    assert!(
        e.message
            .starts_with("fmi2DoStep(currentCommunicationPoint=0.1, communicationStepSize=0.1"),
        "{}",
        e.message
    );
    // All off: errors still get through.
    assert_eq!(
        unsafe { ffi::set_debug_logging::<Lag>(c, 0, 0, std::ptr::null()) },
        fmi2OK
    );
    m.clear();
    step(c, 0.2, 0.1);
    assert!(m.entries().is_empty(), "{:?}", m.entries());
    assert_eq!(step(c, 5.0, 0.1), fmi2Error);
    assert_eq!(m.last().category, "logStatusError");
    free(c);
    // An unknown category is an error; its name (with printf directives) is logged verbatim,
    // which shows the logger gets "%s" as its format.
    let c = m.ready("b");
    let bad = [CString::new("log%s%n%d").unwrap()];
    let ptrs: Vec<fmi2String> = bad.iter().map(|s| s.as_ptr()).collect();
    assert_eq!(
        unsafe { ffi::set_debug_logging::<Lag>(c, 1, 1, ptrs.as_ptr()) },
        fmi2Error
    );
    m.assert_logged(&[
        "fmi2SetDebugLogging: unknown log category `log%s%n%d`",
        "logEvents",
    ]);
    free(c);
    // loggingOn at instantiation switches everything on, including logCalls and logEvents.
    let c = m.instantiate_with("c", 1, None, None, true);
    unsafe { ffi::enter_initialization_mode::<Lag>(c) };
    assert!(m
        .entries()
        .iter()
        .any(|e| e.category == "logCalls" && e.message == "fmi2EnterInitializationMode()"));
    assert!(m
        .entries()
        .iter()
        .any(|e| e.category == "logEvents" && e.message == "entered initialization mode"));
    free(c);
}
