//! FMU states and their tables: a serialized state names its tables and restores bit-identically
//! in another instance from that instance's folder; discarded steps, the gap estimate and the
//! memo of the last evaluation change nothing.

use super::*;

#[test]
fn serialized_state_names_its_tables_and_restores_bit_identically_in_another_instance() {
    // Instance A on the shared coarse tables, stepped with a leak.
    let mut va = MembraneVars {
        leak_rate: 1e-8,
        piston: 0.7,
        ..Default::default()
    };
    let mut a = initialized(&mut va).unwrap();
    va.compression = va.free_deflection - 10e-3;
    a.do_step(0.0, 1.0, &mut va).unwrap();
    let bytes = serialized(&a, &va);
    // The tables are a resource: the state holds a reference (file name and fingerprint).
    let table_bytes = std::fs::read(resources().join(NO_SLIP_TABLES_BINARY))
        .unwrap()
        .len();
    println!(
        "serialized state {} bytes, table file {table_bytes} bytes",
        bytes.len()
    );
    assert!(bytes.len() < 1024, "{} bytes", bytes.len());
    // Instance B: another resource folder holding copies of the same files, initialized,
    // then the state restored into it (what fmi2DeSerializeFMUstate + fmi2SetFMUstate do).
    let copy = tempfile::tempdir().unwrap();
    for f in [NO_SLIP_TABLES_BINARY, FRICTIONLESS_TABLES_BINARY] {
        std::fs::copy(resources().join(f), copy.path().join(f)).unwrap();
    }
    let mut vb = MembraneVars::default();
    let mut instance = MembraneFmu::new(&vb, Some(copy.path())).unwrap();
    instance.exit_initialization(&mut vb).unwrap();
    let mut b: MembraneFmu;
    (b, vb) = postcard::from_bytes(&bytes).unwrap();
    assert_eq!(vb, va);
    b.deserialized(&instance, Some(copy.path())).unwrap();
    // The restored state shares the tables of the instance it went into (no file read, no
    // registry): the same allocation.
    let tables = |m: &MembraneFmu| {
        m.core
            .as_ref()
            .unwrap()
            .tables
            .as_ref()
            .unwrap()
            .data
            .clone()
    };
    assert!(Arc::ptr_eq(
        &tables(&b).unwrap(),
        &tables(&instance).unwrap()
    ));
    assert_eq!(b.resources.as_deref(), Some(copy.path()));
    // Both continue identically, bit for bit (assert_eq! on f64 fields), through a change of
    // the tunable leak_rate (which rebuilds the actuator) ...
    let (ra, rb) = (run(&mut a, &mut va, 1.0), run(&mut b, &mut vb, 1.0));
    assert_eq!(ra, rb);
    assert!(ra[5].air_charge < ra[0].air_charge, "the leak acts");
    // ... and their states serialize to the same bytes, but for the resource folder each
    // belongs to.
    b.resources = a.resources.clone();
    assert_eq!(serialized(&a, &va), serialized(&b, &vb));
}

#[test]
fn restored_state_reads_its_tables_from_the_folder_of_its_instance() {
    // The state is deserialized into an instance that holds no tables (instantiated, not
    // initialized) in another folder; A and its folder are gone. The tables must be read from
    // the new instance's folder, the file having the recorded fingerprint.
    let first = tempfile::tempdir().unwrap();
    write_tables(first.path(), &TableSpec::coarse()).unwrap();
    let mut va = MembraneVars {
        leak_rate: 1e-8,
        piston: 0.7,
        ..Default::default()
    };
    let mut a = MembraneFmu::new(&va, Some(first.path())).unwrap();
    a.exit_initialization(&mut va).unwrap();
    va.compression = va.free_deflection - 10e-3;
    a.do_step(0.0, 1.0, &mut va).unwrap();
    let bytes = serialized(&a, &va);
    let expected = run(&mut a, &mut va, 1.0);
    drop(a);
    let second = tempfile::tempdir().unwrap();
    for f in [NO_SLIP_TABLES_BINARY, FRICTIONLESS_TABLES_BINARY] {
        std::fs::copy(first.path().join(f), second.path().join(f)).unwrap();
    }
    drop(first);
    let b = MembraneFmu::new(&MembraneVars::default(), Some(second.path())).unwrap();
    let (mut m, mut v): (MembraneFmu, MembraneVars) = postcard::from_bytes(&bytes).unwrap();
    let core = m.core.as_ref().unwrap();
    assert!(
        core.actuator.is_none() && core.tables.as_ref().unwrap().data.is_none(),
        "a deserialized state carries no tables"
    );
    m.deserialized(&b, Some(second.path())).unwrap();
    assert!(m
        .core
        .as_ref()
        .unwrap()
        .tables
        .as_ref()
        .unwrap()
        .data
        .is_some());
    assert_eq!(run(&mut m, &mut v, 1.0), expected);
    // Into an instance whose folder lacks the file, the deserialization is refused by name.
    let empty = tempfile::tempdir().unwrap();
    let c = MembraneFmu::new(&MembraneVars::default(), Some(empty.path())).unwrap();
    let (mut m, _): (MembraneFmu, MembraneVars) = postcard::from_bytes(&bytes).unwrap();
    match m.deserialized(&c, Some(empty.path())) {
        Err(ModelError::Error(msg)) => {
            assert!(
                msg.contains(NO_SLIP_TABLES_BINARY) && msg.contains("same Membrane.fmu"),
                "{msg}"
            )
        }
        other => panic!("expected an error, got {other:?}"),
    }
}

#[test]
fn every_instance_owns_its_tables() {
    // No process-wide state: two instances initialized from the same folder each read their
    // own tables; an FMU state saved from one (fmi2GetFMUstate keeps a clone) shares that
    // instance's tables only.
    let mut va = MembraneVars::default();
    let a = initialized(&mut va).unwrap();
    let mut vb = MembraneVars::default();
    let b = initialized(&mut vb).unwrap();
    let tables = |m: &MembraneFmu| {
        m.core
            .as_ref()
            .unwrap()
            .tables
            .as_ref()
            .unwrap()
            .data
            .clone()
            .unwrap()
    };
    assert!(!Arc::ptr_eq(&tables(&a), &tables(&b)));
    assert_eq!(*tables(&a), *tables(&b));
    let saved = a.clone();
    assert!(Arc::ptr_eq(&tables(&saved), &tables(&a)));
    assert_eq!(va, vb);
}

#[test]
fn restored_state_without_its_tables_is_an_error_naming_them() {
    let mut v = MembraneVars::default();
    let m = initialized(&mut v).unwrap();
    let (mut m, mut v): (MembraneFmu, MembraneVars) =
        postcard::from_bytes(&serialized(&m, &v)).unwrap();
    // A state of tables that exist nowhere: another fingerprint, nothing attached.
    let core = m.core.as_mut().unwrap();
    core.actuator = None;
    let t = core.tables.as_mut().unwrap();
    t.key.fingerprint ^= 1;
    t.data = None;
    match m.update_outputs(&mut v) {
        Err(ModelError::Error(msg)) => {
            assert!(
                msg.contains(NO_SLIP_TABLES_BINARY) && msg.contains("same Membrane.fmu"),
                "{msg}"
            )
        }
        other => panic!("expected an error, got {other:?}"),
    }
}

#[test]
fn discarded_step_after_a_leak_rate_change_changes_nothing() {
    let mut v = MembraneVars {
        piston: 0.7,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    v.compression = v.free_deflection - 10e-3;
    m.do_step(0.0, 1.0, &mut v).unwrap();
    let before = postcard::to_allocvec(&m).unwrap();
    // New leak rate, and an input the physics refuses: the step is discarded.
    v.leak_rate = 1e-8;
    v.compression = -1e-3;
    assert!(matches!(
        m.do_step(1.0, 1.0, &mut v),
        Err(ModelError::Discard(_))
    ));
    assert_eq!(postcard::to_allocvec(&m).unwrap(), before);
    // The next good step uses the new rate: 1e-8 m^3/s over 1 s.
    v.compression = v.free_deflection - 10e-3;
    let gas = v.air_charge;
    m.do_step(1.0, 1.0, &mut v).unwrap();
    assert!((gas - v.air_charge - 1e-8).abs() < 1e-18);
}

#[test]
fn gap_estimate_off_changes_only_estimated_gap() {
    for model in [0, 1, 2] {
        let outputs = |gap_estimate: bool| {
            let mut v = MembraneVars {
                model,
                piston: 0.7,
                leak_rate: 1e-8,
                gap_estimate,
                ..Default::default()
            };
            let mut m = initialized(&mut v).unwrap();
            v.compression = v.free_deflection - 10e-3;
            m.update_outputs(&mut v).unwrap();
            let read = v.clone();
            m.do_step(0.0, 1.0, &mut v).unwrap();
            (read, v)
        };
        let (on, off) = (outputs(true), outputs(false));
        for (a, b) in [(&on.0, &off.0), (&on.1, &off.1)] {
            assert!(
                a.estimated_gap > 0.0 && b.estimated_gap == 0.0,
                "model {model}"
            );
            let same = MembraneVars {
                estimated_gap: a.estimated_gap,
                gap_estimate: true,
                ..b.clone()
            };
            assert_eq!(&same, a, "model {model}");
        }
    }
}

#[test]
fn memo_of_the_last_evaluation_is_invisible() {
    // A step right after a read at the same inputs reuses that read's evaluation; it must
    // give what a step without the read gives (valve venting and leak change the charge).
    for model in [0, 1] {
        let start = MembraneVars {
            model,
            piston: 0.7,
            leak_rate: 1e-8,
            relief_valve: true,
            relief_force: 5.0,
            ..Default::default()
        };
        let (mut va, mut vb) = (start.clone(), start);
        let (mut a, mut b) = (initialized(&mut va).unwrap(), initialized(&mut vb).unwrap());
        for k in 0..4 {
            let x = va.free_deflection - (10e-3 - 1e-3 * k as f64);
            va.compression = x;
            vb.compression = x;
            a.update_outputs(&mut va).unwrap();
            assert!(va.relief_valve_open, "model {model}: the valve vents");
            a.do_step(k as f64, 1.0, &mut va).unwrap();
            b.do_step(k as f64, 1.0, &mut vb).unwrap();
            assert_eq!(va, vb, "model {model} step {k}");
        }
    }
}
