//! FMU states: in-memory and serialized round trips bit-identical across instances, and
//! truncated, foreign or damaged serialized states refused by name.

use super::*;

// ---------------------------------------------------------------- FMU state

fn trajectory(c: fmi2Component, t0: f64, n: usize) -> Vec<u64> {
    let mut out = Vec::new();
    for k in 0..n {
        set_r(c, U, (k as f64 * 0.7).sin());
        assert_eq!(step(c, t0 + k as f64 * 0.1, 0.1), fmi2OK);
        out.push(real(c, Y).to_bits());
        out.push(real(c, SUM).to_bits());
    }
    out
}

#[test]
fn fmu_state_round_trip_is_bit_identical_across_instances() {
    let m = Master::new();
    let a = m.ready("a");
    set_r(a, OFFSET, 0.25);
    trajectory(a, 0.0, 3);
    let mut s: fmi2FMUstate = std::ptr::null_mut();
    assert_eq!(unsafe { ffi::get_fmu_state::<Lag>(a, &mut s) }, fmi2OK);
    // Serialize the state.
    let mut size = 0usize;
    assert_eq!(
        unsafe { ffi::serialized_fmu_state_size::<Lag>(a, s, &mut size) },
        fmi2OK
    );
    let mut buf = vec![0 as fmi2Byte; size];
    assert_eq!(
        unsafe { ffi::serialize_fmu_state::<Lag>(a, s, buf.as_mut_ptr(), size) },
        fmi2OK
    );
    let reference = trajectory(a, 0.3, 5);

    // Restore in A itself.
    assert_eq!(unsafe { ffi::set_fmu_state::<Lag>(a, s) }, fmi2OK);
    assert_eq!(trajectory(a, 0.3, 5), reference);

    // Set the in-memory state into another instance B (instance independence).
    let b = m.instantiate("b");
    assert_eq!(unsafe { ffi::set_fmu_state::<Lag>(b, s) }, fmi2OK);
    assert_eq!(trajectory(b, 0.3, 5), reference);

    // Deserialize into a third instance C.
    let c = m.instantiate("c");
    let mut s2: fmi2FMUstate = std::ptr::null_mut();
    assert_eq!(
        unsafe { ffi::deserialize_fmu_state::<Lag>(c, buf.as_ptr(), size, &mut s2) },
        fmi2OK
    );
    assert_eq!(unsafe { ffi::set_fmu_state::<Lag>(c, s2) }, fmi2OK);
    assert_eq!(trajectory(c, 0.3, 5), reference);

    // Serializing again gives the same bytes.
    let mut buf2 = vec![0 as fmi2Byte; size];
    assert_eq!(
        unsafe { ffi::serialize_fmu_state::<Lag>(c, s2, buf2.as_mut_ptr(), size) },
        fmi2OK
    );
    assert_eq!(buf, buf2);

    // Overwriting an existing state in place (FMI 2.0: non-NULL *FMUstate).
    let before = s;
    assert_eq!(unsafe { ffi::get_fmu_state::<Lag>(a, &mut s) }, fmi2OK);
    assert_eq!(s, before);

    unsafe {
        assert_eq!(ffi::free_fmu_state::<Lag>(a, &mut s), fmi2OK);
        assert_eq!(ffi::free_fmu_state::<Lag>(c, &mut s2), fmi2OK);
    }
    free(a);
    free(b);
    free(c);
}

#[test]
fn truncated_or_foreign_serialized_state_is_an_error_never_a_panic() {
    let m = Master::new();
    let a = m.ready("a");
    trajectory(a, 0.0, 2);
    let mut s: fmi2FMUstate = std::ptr::null_mut();
    unsafe { ffi::get_fmu_state::<Lag>(a, &mut s) };
    let mut size = 0usize;
    unsafe { ffi::serialized_fmu_state_size::<Lag>(a, s, &mut size) };
    let mut buf = vec![0 as fmi2Byte; size];
    unsafe { ffi::serialize_fmu_state::<Lag>(a, s, buf.as_mut_ptr(), size) };
    // A buffer too small for serialization is refused.
    let b = m.ready("b");
    let mut small = vec![0 as fmi2Byte; size - 1];
    assert_eq!(
        unsafe { ffi::serialize_fmu_state::<Lag>(b, s, small.as_mut_ptr(), size - 1) },
        fmi2Error
    );
    m.assert_logged(&["too small"]);
    free(b);
    // Every truncation of the buffer.
    for n in 0..size {
        let c = m.instantiate("t");
        let mut out: fmi2FMUstate = std::ptr::null_mut();
        let st = unsafe { ffi::deserialize_fmu_state::<Lag>(c, buf.as_ptr(), n, &mut out) };
        assert_eq!(st, fmi2Error, "truncated to {n} of {size} bytes");
        assert!(out.is_null());
        free(c);
    }
    m.assert_logged(&["too few"]);
    m.assert_logged(&["truncated or extended"]);
    // Foreign bytes, a flipped version byte, trailing garbage, bad GUID.
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (b"PK\x03\x04 definitely not a state".to_vec(), "wrong magic"),
        (
            {
                let mut v: Vec<u8> = buf.iter().map(|&x| x as u8).collect();
                v[7] = 9;
                v
            },
            "format version 9",
        ),
        (
            {
                let mut v: Vec<u8> = buf.iter().map(|&x| x as u8).collect();
                v.push(0);
                v
            },
            "truncated or extended",
        ),
        (
            {
                // A flipped GUID byte inside a valid envelope (length and CRC recomputed).
                let v: Vec<u8> = buf.iter().map(|&x| x as u8).collect();
                let mut payload = ffi::open_state(&v).unwrap().to_vec();
                payload[2] ^= 0x01;
                ffi::seal_state(&payload)
            },
            "GUID",
        ),
        (
            {
                let v: Vec<u8> = buf.iter().map(|&x| x as u8).collect();
                let mut payload = ffi::open_state(&v).unwrap().to_vec();
                payload.push(0);
                ffi::seal_state(&payload)
            },
            "unexpected bytes",
        ),
    ];
    for (bytes, msg) in cases {
        let c = m.instantiate("f");
        let mut out: fmi2FMUstate = std::ptr::null_mut();
        let st = unsafe {
            ffi::deserialize_fmu_state::<Lag>(
                c,
                bytes.as_ptr() as *const fmi2Byte,
                bytes.len(),
                &mut out,
            )
        };
        assert_eq!(st, fmi2Error, "{msg}");
        m.assert_logged(&["fmi2DeSerializeFMUstate", msg]);
        free(c);
    }
    unsafe { ffi::free_fmu_state::<Lag>(a, &mut s) };
    free(a);
}

/// The serialized state of `a` (get, size, serialize, free).
fn serialized(a: fmi2Component) -> Vec<u8> {
    let mut s: fmi2FMUstate = std::ptr::null_mut();
    let mut size = 0usize;
    unsafe {
        assert_eq!(ffi::get_fmu_state::<Lag>(a, &mut s), fmi2OK);
        assert_eq!(
            ffi::serialized_fmu_state_size::<Lag>(a, s, &mut size),
            fmi2OK
        );
        let mut buf = vec![0u8; size];
        assert_eq!(
            ffi::serialize_fmu_state::<Lag>(a, s, buf.as_mut_ptr() as *mut fmi2Byte, size),
            fmi2OK
        );
        assert_eq!(ffi::free_fmu_state::<Lag>(a, &mut s), fmi2OK);
        buf
    }
}

fn deserialize(c: fmi2Component, bytes: &[u8]) -> (fmi2Status, fmi2FMUstate) {
    let mut out: fmi2FMUstate = std::ptr::null_mut();
    let st = unsafe {
        ffi::deserialize_fmu_state::<Lag>(
            c,
            bytes.as_ptr() as *const fmi2Byte,
            bytes.len(),
            &mut out,
        )
    };
    (st, out)
}

#[test]
fn damaged_serialized_state_is_refused_by_name_and_the_instance_stays_usable() {
    let m = Master::new();
    let a = m.ready("a");
    let b = m.ready("b");
    trajectory(a, 0.0, 3);
    trajectory(b, 0.0, 3);
    let good = serialized(a);
    let mut damaged: Vec<(Vec<u8>, &str)> = Vec::new();
    // Every bit of the header and a spread of bits of the payload.
    for bit in (0..8 * good.len()).filter(|&k| k < 8 * ffi::SERIAL_HEADER || k % 7 == 0) {
        let mut v = good.clone();
        v[bit / 8] ^= 1 << (bit % 8);
        damaged.push((v, ""));
    }
    damaged.push((good[..good.len() - 1].to_vec(), "truncated or extended"));
    damaged.push((good[..ffi::SERIAL_HEADER].to_vec(), "truncated or extended"));
    damaged.push((
        [good.as_slice(), &[0, 1, 2]].concat(),
        "truncated or extended",
    ));
    // Decoded values a model relies on, in valid envelopes (CRC recomputed).
    type Payload = (String, fmu_runtime::instance::Core<Lag>);
    let payload: Payload = postcard::from_bytes(ffi::open_state(&good).unwrap()).unwrap();
    let forged = |f: &dyn Fn(&mut Payload)| {
        let mut p = payload.clone();
        f(&mut p);
        ffi::seal_state(&postcard::to_stdvec(&p).unwrap())
    };
    damaged.push((forged(&|p| p.1.time = f64::NAN), "time = NaN is not finite"));
    damaged.push((forged(&|p| p.1.stop_time = Some(-1.0)), "stop time -1"));
    damaged.push((
        forged(&|p| p.1.last_step_status = 7),
        "last fmi2DoStep status 7",
    ));
    damaged.push((
        forged(&|p| p.1.state = State::Fatal),
        "instance state Fatal",
    ));
    damaged.push((
        forged(&|p| p.1.vars.tau = 0.0),
        "`tau` (vr 1) = 0 is outside",
    ));
    damaged.push((
        forged(&|p| p.1.vars.u = f64::INFINITY),
        "`u` (vr 0) = inf is not a finite",
    ));
    damaged.push((
        forged(&|p| p.1.vars.mode = 9),
        "`mode` (vr 7) = 9 is outside",
    ));
    for (i, (bytes, msg)) in damaged.iter().enumerate() {
        m.clear();
        let (st, out) = deserialize(a, bytes);
        assert_eq!(st, fmi2Error, "case {i} ({msg})");
        assert!(out.is_null());
        let e = m.last();
        assert_eq!(e.status, fmi2Error as i32);
        assert!(
            e.message.starts_with("fmi2DeSerializeFMUstate: ") && e.message.contains(msg),
            "case {i}: {}",
            e.message
        );
        assert_eq!(
            state(a),
            State::StepComplete,
            "case {i}: instance unchanged"
        );
    }
    // The instance that saw every damaged state continues exactly as one that saw none.
    assert_eq!(trajectory(a, 0.3, 4), trajectory(b, 0.3, 4));
    // The undamaged bytes are still accepted and restore bit-identically.
    let (st, s) = deserialize(a, &good);
    assert_eq!(st, fmi2OK);
    let c = m.instantiate("c");
    assert_eq!(unsafe { ffi::set_fmu_state::<Lag>(c, s) }, fmi2OK);
    let mut s = s;
    unsafe { ffi::free_fmu_state::<Lag>(a, &mut s) };
    let d = m.ready("d");
    trajectory(d, 0.0, 3);
    assert_eq!(trajectory(c, 0.3, 4), trajectory(d, 0.3, 4));
    for x in [a, b, c, d] {
        free(x);
    }
}
