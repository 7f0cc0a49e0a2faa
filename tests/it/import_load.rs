//! Loading: the C test FMU loads, and every malformed FMU is refused with a message that
//! says what is wrong. The bad FMUs are made here from the good one by editing its XML or zip.

#[path = "import_support.rs"]
mod support;

use fmi_import::{required_symbols, ExtractLimits, Fmu, ImportError, InstanceOptions};
use support::*;

fn load_err(path: &std::path::Path) -> String {
    match Fmu::load(path) {
        Ok(_) => panic!("{} loaded but should have been refused", path.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_c_fmu_loads_and_describes_itself() {
    let lag = lag_fmu();
    let fmu = Fmu::load(&lag.fmu).unwrap();
    let md = fmu.model_description();
    assert_eq!(md.guid, LAG_GUID);
    assert_eq!(fmu.co_simulation().model_identifier, "lag");
    assert!(
        fmu.resource_uri().starts_with("file:///"),
        "{}",
        fmu.resource_uri()
    );
    assert!(
        fmu.resource_uri().ends_with("/resources"),
        "{}",
        fmu.resource_uri()
    );
    assert_eq!(fmu.variable("tau").unwrap().value_reference, 3);
    // The unit check of a lookup: x is in m (see cfmu/modelDescription.xml).
    assert_eq!(fmu.real_vr("x", Some("m")).unwrap(), 5);
    let e = fmu.real_vr("x", Some("mm")).unwrap_err().to_string();
    assert!(
        e.contains("'x'") && e.contains("'m'") && e.contains("'mm'"),
        "{e}"
    );
}

#[test]
fn the_importer_requires_all_34_fmi2_cs_functions() {
    // FMI 2.0 standard, sections 2.1 and 4.2: 25 common functions + 9 Co-Simulation ones.
    assert_eq!(required_symbols().len(), 34);
    assert!(required_symbols().contains(&"fmi2DoStep"));
    assert!(required_symbols().contains(&"fmi2GetStringStatus"));
}

#[test]
fn a_file_that_is_not_a_zip_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("text.fmu");
    std::fs::write(&p, "this is not a zip archive\n").unwrap();
    let e = load_err(&p);
    assert!(e.contains("not a valid zip archive"), "{e}");
    assert!(e.contains("text.fmu"), "{e}");
}

#[test]
fn an_fmu_without_model_description_is_refused() {
    let lag = lag_fmu();
    let mut entries = lag_entries(&lag_xml(), Some(&lag.so), vec![]);
    entries.remove(0); // modelDescription.xml
    let p = fmu_from(lag.dir.path(), "nomd.fmu", &entries);
    let e = load_err(&p);
    assert!(e.contains("no modelDescription.xml"), "{e}");
}

#[test]
fn malformed_xml_is_refused_with_line_and_column() {
    let lag = lag_fmu();
    let xml = lag_xml();
    // Break the tag that opens ModelVariables: `<ModelVariables` -> `<ModelVariables <`.
    let line = xml
        .lines()
        .position(|l| l.contains("<ModelVariables>"))
        .unwrap()
        + 1;
    let broken = xml.replacen("<ModelVariables>", "<ModelVariables <>", 1);
    let p = fmu_from(
        lag.dir.path(),
        "bad.fmu",
        &lag_entries(&broken, Some(&lag.so), vec![]),
    );
    let err = Fmu::load(&p).unwrap_err();
    let msg = err.to_string();
    match err {
        ImportError::Xml {
            line: Some(l),
            column: Some(c),
            ..
        } => {
            assert_eq!(l, line, "{msg}");
            assert!(c >= 1, "{msg}");
            assert!(msg.contains(&format!("line {l}, column {c}")), "{msg}");
        }
        other => panic!("expected an XML error with line and column, got: {other}"),
    }
}

#[test]
fn an_fmi_version_other_than_2_0_is_refused() {
    let lag = lag_fmu();
    let xml = lag_xml().replacen("fmiVersion=\"2.0\"", "fmiVersion=\"3.0\"", 1);
    let p = fmu_from(
        lag.dir.path(),
        "v3.fmu",
        &lag_entries(&xml, Some(&lag.so), vec![]),
    );
    let e = load_err(&p);
    assert!(
        e.contains("fmiVersion \"3.0\"") && e.contains("FMI 2.0"),
        "{e}"
    );
}

#[test]
fn a_model_exchange_only_fmu_is_refused() {
    let lag = lag_fmu();
    let xml = lag_xml().replacen("<CoSimulation", "<ModelExchange", 1);
    let p = fmu_from(
        lag.dir.path(),
        "me.fmu",
        &lag_entries(&xml, Some(&lag.so), vec![]),
    );
    let e = load_err(&p);
    assert!(e.contains("Model Exchange only"), "{e}");
}

#[test]
fn a_missing_linux64_binary_is_named() {
    let lag = lag_fmu();
    let p = fmu_from(
        lag.dir.path(),
        "nobin.fmu",
        &lag_entries(&lag_xml(), None, vec![]),
    );
    let e = load_err(&p);
    assert!(e.contains("binaries/linux64/lag.so"), "{e}");
}

#[test]
fn a_missing_fmi_function_is_named() {
    let lag = lag_fmu_with(&["LAG_OMIT_CANCEL_STEP"]);
    let e = load_err(&lag.fmu);
    assert!(e.contains("fmi2CancelStep"), "{e}");
}

#[test]
fn a_guid_mismatch_fails_at_instantiation_with_the_fmus_message() {
    let lag = lag_fmu();
    let other_guid = "{00000000-1111-2222-3333-444444444444}";
    let xml = lag_xml().replacen(LAG_GUID, other_guid, 1);
    let p = fmu_from(
        lag.dir.path(),
        "guid.fmu",
        &lag_entries(&xml, Some(&lag.so), vec![]),
    );
    let fmu = Fmu::load(&p).unwrap();
    let e = fmu
        .instantiate("lag1", InstanceOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("fmi2Instantiate returned NULL"), "{e}");
    assert!(e.contains("'lag1'"), "{e}");
    // The C FMU logs the mismatch (see cfmu/lag.c, fmi2Instantiate) even with logging off.
    assert!(e.contains("GUID mismatch") && e.contains(other_guid), "{e}");
}

#[test]
fn a_zip_entry_escaping_the_extraction_folder_is_refused() {
    let lag = lag_fmu();
    let extra = vec![Entry::File(
        "resources/../../escaped.txt".into(),
        b"x".to_vec(),
    )];
    let p = fmu_from(
        lag.dir.path(),
        "escape.fmu",
        &lag_entries(&lag_xml(), Some(&lag.so), extra),
    );
    let e = load_err(&p);
    assert!(
        e.contains("resources/../../escaped.txt") && e.contains(".."),
        "{e}"
    );
    assert!(!lag.dir.path().join("escaped.txt").exists());
}

#[test]
fn an_absolute_entry_name_is_refused() {
    let lag = lag_fmu();
    let extra = vec![Entry::File(
        "/tmp/cradle-absolute-entry.txt".into(),
        b"x".to_vec(),
    )];
    let p = fmu_from(
        lag.dir.path(),
        "abs.fmu",
        &lag_entries(&lag_xml(), Some(&lag.so), extra),
    );
    let e = load_err(&p);
    assert!(e.contains("absolute path"), "{e}");
}

#[test]
fn a_symlink_entry_is_refused() {
    let lag = lag_fmu();
    let extra = vec![Entry::Symlink(
        "resources/link".into(),
        "/etc/passwd".into(),
    )];
    let p = fmu_from(
        lag.dir.path(),
        "link.fmu",
        &lag_entries(&lag_xml(), Some(&lag.so), extra),
    );
    let e = load_err(&p);
    assert!(e.contains("resources/link") && e.contains("symlink"), "{e}");
}

#[test]
fn the_size_and_entry_caps_hold() {
    let lag = lag_fmu();
    // The .so alone is several kB, far above a 1000-byte cap.
    let small = ExtractLimits {
        max_total_bytes: 1000,
        ..Default::default()
    };
    let e = Fmu::load_with(&lag.fmu, small).unwrap_err();
    assert!(matches!(e, ImportError::TooLarge { limit: 1000 }), "{e}");
    // lag.fmu has 5 entries (see support::lag_entries).
    let few = ExtractLimits {
        max_entries: 4,
        ..Default::default()
    };
    let e = Fmu::load_with(&lag.fmu, few).unwrap_err().to_string();
    assert!(
        e.contains("5 zip entries") && e.contains("limit of 4"),
        "{e}"
    );
}

// --- Unpacking into a cache (fmi_import::Unpack::Cache) ---

use fmi_import::{LoadOptions, Unpack};

fn cached(root: &std::path::Path) -> LoadOptions {
    LoadOptions {
        unpack: Unpack::Cache(root.to_path_buf()),
        ..LoadOptions::default()
    }
}

/// SHA-256 of a file by coreutils' `sha256sum` (an implementation independent of ours).
fn sha256sum(path: &std::path::Path) -> String {
    let out = std::process::Command::new("sha256sum")
        .arg(path)
        .output()
        .expect("sha256sum runs");
    String::from_utf8(out.stdout).unwrap()[..64].to_string()
}

/// Steps the lag FMU once from its start values: a cached tree must run like a fresh one.
fn step_once(fmu: &Fmu) -> f64 {
    let mut i = fmu.instantiate("lag1", InstanceOptions::default()).unwrap();
    i.setup_experiment(None, 0.0, None).unwrap();
    i.enter_initialization_mode().unwrap();
    i.exit_initialization_mode().unwrap();
    i.do_step(0.0, 0.1).unwrap();
    i.get_real("x").unwrap()
}

#[test]
fn a_cached_fmu_is_unpacked_once_under_its_sha256_and_runs_like_a_fresh_one() {
    let lag = lag_fmu();
    let cache = tempfile::tempdir().unwrap();
    let root = cache.path().join("fmus");
    let sha = sha256sum(&lag.fmu);
    let fresh = Fmu::load(&lag.fmu).unwrap();
    assert_eq!(fresh.sha256(), sha);
    let a = Fmu::load_with_options(&lag.fmu, &cached(&root)).unwrap();
    assert_eq!(a.sha256(), sha);
    assert_eq!(a.unpacked_dir(), root.join(&sha));
    // Private: what is in it is loaded as code.
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(&root).unwrap().permissions().mode();
    assert_eq!(mode & 0o777, 0o700, "{mode:o}");
    let so = root.join(&sha).join("binaries/linux64/lag.so");
    let first_write = std::fs::metadata(&so).unwrap().modified().unwrap();
    let b = Fmu::load_with_options(&lag.fmu, &cached(&root)).unwrap();
    assert_eq!(b.unpacked_dir(), a.unpacked_dir());
    // Reused, not written again; nothing left over beside the entry.
    assert_eq!(
        std::fs::metadata(&so).unwrap().modified().unwrap(),
        first_write
    );
    let names: Vec<String> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec![sha.clone()]);
    assert_eq!(step_once(&b).to_bits(), step_once(&fresh).to_bits());
    // The entry outlives the Fmu (a temporary folder does not).
    let tmp = fresh.unpacked_dir().to_path_buf();
    drop((a, b, fresh));
    assert!(root.join(&sha).is_dir());
    assert!(!tmp.exists(), "{}", tmp.display());
}

#[test]
fn an_incomplete_cache_entry_is_unpacked_again() {
    let lag = lag_fmu();
    let cache = tempfile::tempdir().unwrap();
    let sha = sha256sum(&lag.fmu);
    let entry = cache.path().join(&sha);
    let so = entry.join("binaries/linux64/lag.so");
    let size = std::fs::metadata(&lag.so).unwrap().len();
    // A tree whose binary was truncated, one whose binary was deleted, and one whose binary
    // has one byte changed (same size: only its CRC-32 shows it).
    let flip = |p: &std::path::Path| {
        let mut bytes = std::fs::read(p).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0x01;
        std::fs::write(p, bytes).unwrap();
    };
    for damage in [
        &|p: &std::path::Path| std::fs::write(p, b"truncated").unwrap() as _,
        &|p: &std::path::Path| std::fs::remove_file(p).unwrap() as _,
        &flip,
    ] as [&dyn Fn(&std::path::Path); 3]
    {
        Fmu::load_with_options(&lag.fmu, &cached(cache.path())).unwrap();
        damage(&so);
        let fmu = Fmu::load_with_options(&lag.fmu, &cached(cache.path())).unwrap();
        assert_eq!(std::fs::metadata(&so).unwrap().len(), size);
        assert!(
            std::fs::read(&so).unwrap() == std::fs::read(&lag.so).unwrap(),
            "the damaged cached binary was not unpacked again"
        );
        step_once(&fmu);
    }
    // Issue #17, item 7: the modelDescription.xml changed in place at the same size (one
    // byte of the GUID's hex digits) was used, and run.json reported the pristine SHA-256.
    let md = entry.join("modelDescription.xml");
    let pristine = std::fs::read(&md).unwrap();
    let mut changed = pristine.clone();
    let at = changed.windows(6).position(|w| w == b"guid=\"").unwrap() + 7;
    changed[at] = if changed[at] == b'a' { b'b' } else { b'a' };
    std::fs::write(&md, &changed).unwrap();
    let fmu = Fmu::load_with_options(&lag.fmu, &cached(cache.path())).unwrap();
    assert!(
        std::fs::read(&md).unwrap() == pristine,
        "the changed cached modelDescription.xml was not unpacked again"
    );
    assert_eq!(fmu.sha256(), sha);
    step_once(&fmu);
    // The damaged trees were moved aside and removed.
    let names: Vec<String> = std::fs::read_dir(cache.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec![sha]);
}

#[test]
fn concurrent_loads_into_an_empty_cache_share_one_complete_entry() {
    let lag = lag_fmu();
    let cache = tempfile::tempdir().unwrap();
    let fmus: Vec<Fmu> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..8)
            .map(|_| s.spawn(|| Fmu::load_with_options(&lag.fmu, &cached(cache.path()))))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap().unwrap())
            .collect()
    });
    for f in &fmus {
        assert_eq!(f.unpacked_dir(), fmus[0].unpacked_dir());
        step_once(f);
    }
    let names: Vec<String> = std::fs::read_dir(cache.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn cache_entries_unused_for_30_days_are_removed_when_one_is_added() {
    let lag = lag_fmu();
    let cache = tempfile::tempdir().unwrap();
    let old = std::time::SystemTime::now()
        - std::time::Duration::from_secs((fmi_import::CACHE_MAX_AGE_DAYS + 1) * 86_400);
    let recent = std::time::SystemTime::now() - std::time::Duration::from_secs(86_400);
    let make = |name: &str, t: std::time::SystemTime| {
        let d = cache.path().join(name);
        std::fs::create_dir_all(d.join("resources")).unwrap();
        std::fs::File::open(&d).unwrap().set_modified(t).unwrap();
        d
    };
    let stale = make(&"a".repeat(64), old);
    let kept = make(&"b".repeat(64), recent);
    let foreign = make("not-an-entry", old);
    let leftover = make(".unpack-crashed", old);
    Fmu::load_with_options(&lag.fmu, &cached(cache.path())).unwrap();
    assert!(!stale.exists());
    assert!(!leftover.exists());
    assert!(kept.exists());
    // Only what looks like an entry (64 hex digits) or a leftover of ours is touched.
    assert!(foreign.exists());
}

#[test]
fn at_most_cache_max_entries_are_kept_the_least_recently_used_go() {
    let lag = lag_fmu();
    let cache = tempfile::tempdir().unwrap();
    let max = fmi_import::CACHE_MAX_ENTRIES;
    // `max` other entries used 1..=max hours ago (entry i, i hours): one too many with ours.
    let entry = |i: usize| cache.path().join(format!("{i:064x}"));
    for i in 1..=max {
        let d = entry(i);
        std::fs::create_dir_all(&d).unwrap();
        let t = std::time::SystemTime::now() - std::time::Duration::from_secs(3600 * i as u64);
        std::fs::File::open(&d).unwrap().set_modified(t).unwrap();
    }
    let fmu = Fmu::load_with_options(&lag.fmu, &cached(cache.path())).unwrap();
    // The least recently used (max hours ago) went; every other one and ours stay.
    assert!(!entry(max).exists());
    for i in 1..max {
        assert!(entry(i).exists(), "{i}");
    }
    assert!(fmu.unpacked_dir().is_dir());
    assert_eq!(std::fs::read_dir(cache.path()).unwrap().count(), max);
}
