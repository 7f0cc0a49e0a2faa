//! The damaged-state checks: a serialized state damaged systematically ([`damage`],
//! [`damaged_states_are_refused`]), forged inside a valid envelope ([`forged_state_is_refused`])
//! or mutated at random ([`mutate`], [`fuzz_states`]) must be refused by
//! fmi2DeSerializeFMUstate, or accepted only as a state the model can continue from.

use super::*;

/// The message part that names each damage of [`damage`]: which check of
/// [`ffi::open_state`] a change of each part of the envelope must fail.
fn named_for(byte: usize) -> &'static str {
    let magic = ffi::SERIAL_MAGIC.len();
    if byte < magic - 1 {
        "wrong magic"
    } else if byte == magic - 1 {
        "format version"
    } else if byte < magic + 8 {
        "truncated or extended"
    } else {
        // The CRC field or the payload it covers.
        "CRC-32"
    }
}

/// The damage a serialized state gets in [`damaged_states_are_refused`], each with the part
/// of the message that must name it: every bit of the header flipped (magic, format version,
/// length, CRC-32), `payload_bits` single bits spread over the payload flipped (a CRC detects
/// every single-bit error), truncations to 0, 1, the header less one byte, the header, half
/// and all but one byte, and extensions by 1 and 16 bytes.
pub fn damage(good: &[u8], payload_bits: usize) -> Vec<(String, Vec<u8>, &'static str)> {
    let mut out = Vec::new();
    let header_bits = 8 * ffi::SERIAL_HEADER.min(good.len());
    let total = 8 * good.len();
    let stride = ((total - header_bits) / payload_bits.max(1)).max(1);
    let bits = (0..header_bits).chain((header_bits..total).step_by(stride));
    for bit in bits {
        let mut v = good.to_vec();
        v[bit / 8] ^= 1 << (bit % 8);
        out.push((format!("bit {bit} flipped"), v, named_for(bit / 8)));
    }
    for n in [
        0,
        1,
        ffi::SERIAL_HEADER - 1,
        ffi::SERIAL_HEADER,
        good.len() / 2,
        good.len() - 1,
    ] {
        let named = if n < ffi::SERIAL_HEADER {
            "too few"
        } else {
            "truncated or extended"
        };
        out.push((format!("truncated to {n} bytes"), good[..n].to_vec(), named));
    }
    let mut one = good.to_vec();
    one.push(0);
    out.push(("extended by 1 byte".into(), one, "truncated or extended"));
    let mut more = good.to_vec();
    more.extend((0..16u8).map(|b| b.wrapping_mul(37)));
    out.push(("extended by 16 bytes".into(), more, "truncated or extended"));
    out
}

/// `good` (a serialized state of `M`) with its GUID replaced by another one in a valid
/// envelope: the state of another model (or another build of this one).
pub fn foreign<M: Model>(good: &[u8]) -> Vec<u8> {
    let payload = ffi::open_state(good).expect("own state");
    let (guid, rest): (String, &[u8]) = postcard::take_from_bytes(payload).expect("own GUID");
    assert_eq!(guid, crate::guid::<M>());
    let other: String = guid
        .chars()
        .map(|c| if c == '0' { '1' } else { '0' })
        .collect();
    let mut p = postcard::to_stdvec(&other).unwrap();
    p.extend_from_slice(rest);
    ffi::seal_state(&p)
}

/// Robustness check 1: a state serialized mid-run, damaged ([`damage`], and the
/// state of a model with another GUID, [`foreign`]) and deserialized into the running
/// instance `a`, is refused every time with fmi2Error and a logged error that names the
/// call and the damage, and never accepted: `a` keeps its state and FMI state and afterwards
/// steps bit for bit as an instance `b` that never saw a damaged state, and as an instance
/// `c` restored from the undamaged bytes. Returns the number of damaged states tried.
pub fn damaged_states_are_refused<M: Model>(run: &Run<'_, M>, payload_bits: usize) -> usize {
    let m = Master::<M>::new();
    let a = (run.ready)(&m, "a");
    let b = (run.ready)(&m, "b");
    for k in 0..run.warmup {
        let (sa, sb) = (run.advance(&m, a, k), run.advance(&m, b, k));
        assert_eq!(sa, sb, "warm-up step {k}");
        assert_ne!(
            sa.0,
            fmi2Status::fmi2Fatal,
            "warm-up step {k}: {:#?}",
            m.messages()
        );
    }
    let good = m.serialize(a);
    let (st, s) = m.deserialize(a, &good);
    assert_eq!(
        st,
        fmi2Status::fmi2OK,
        "the undamaged state: {:#?}",
        m.messages()
    );
    let c = m.instantiate("c", None);
    assert_eq!(m.restore(c, s), fmi2Status::fmi2OK, "{:#?}", m.messages());
    let before = state::<M>(a);
    let mut cases = damage(&good, payload_bits);
    cases.push(("another model's GUID".into(), foreign::<M>(&good), "GUID"));
    for (what, bytes, named) in &cases {
        m.clear();
        let (st, s) = m.deserialize(a, bytes);
        assert_eq!(st, fmi2Status::fmi2Error, "{what}: accepted");
        assert!(s.is_null(), "{what}");
        let e = m.entries();
        let e = e.last().unwrap_or_else(|| panic!("{what}: nothing logged"));
        assert_eq!(e.status, fmi2Status::fmi2Error as i32, "{what}");
        assert!(
            e.message.starts_with("fmi2DeSerializeFMUstate: ")
                && e.message.contains(named)
                && e.message.contains("state refused")
                && !e.message.contains("panic"),
            "{what} (must name `{named}`): {}",
            e.message
        );
        assert_eq!(
            state::<M>(a),
            before,
            "{what}: the instance's state changed"
        );
    }
    for k in run.warmup..run.warmup + 2 {
        let (sa, sb, sc) = (
            run.advance(&m, a, k),
            run.advance(&m, b, k),
            run.advance(&m, c, k),
        );
        assert_eq!(sa, sb, "step {k} after the damaged states");
        assert_eq!(
            sa, sc,
            "step {k} of the instance restored from the undamaged state"
        );
        assert_ne!(sa.0, fmi2Status::fmi2Fatal, "{:#?}", m.messages());
    }
    for x in [a, b, c] {
        m.free(x);
    }
    cases.len()
}

/// `payload` (of a serialized state) with the last 8 bytes that are `old` (little endian)
/// replaced by `new`: a number of the model, which is serialized after the variables (the
/// field order of [`crate::instance::Core`]), forged. Panics if `old` is not there.
pub fn replace_last(payload: &mut [u8], old: f64, new: f64) {
    let at = payload
        .windows(8)
        .rposition(|w| w == old.to_le_bytes())
        .unwrap_or_else(|| panic!("{old} is not in the serialized state"));
    payload[at..at + 8].copy_from_slice(&new.to_le_bytes());
}

/// The test of one specific damage: the state of `a` serialized after
/// the warm-up, its payload changed by `forge` inside a valid envelope (length and CRC-32
/// recomputed, so only the FMU's own checks can refuse it), is refused by
/// fmi2DeSerializeFMUstate with fmi2Error and a logged error naming `named`; `a` keeps its
/// state and then steps bit for bit as an instance `b` that never saw the forged state
/// (no fmi2Fatal). Returns the message.
pub fn forged_state_is_refused<M: Model>(
    run: &Run<'_, M>,
    forge: &dyn Fn(&mut Vec<u8>),
    named: &str,
) -> String {
    let m = Master::<M>::new();
    let a = (run.ready)(&m, "a");
    let b = (run.ready)(&m, "b");
    for k in 0..run.warmup {
        assert_eq!(
            run.advance(&m, a, k),
            run.advance(&m, b, k),
            "warm-up step {k}"
        );
    }
    let good = m.serialize(a);
    let mut payload = ffi::open_state(&good).expect("own state").to_vec();
    forge(&mut payload);
    let before = state::<M>(a);
    m.clear();
    let (st, s) = m.deserialize(a, &ffi::seal_state(&payload));
    let msg = m.last();
    assert_eq!(
        st,
        fmi2Status::fmi2Error,
        "the forged state was not refused: {msg}"
    );
    assert!(s.is_null());
    assert!(
        msg.starts_with("fmi2DeSerializeFMUstate: ")
            && msg.contains(named)
            && msg.contains("state refused")
            && !msg.contains("panic"),
        "must name `{named}`: {msg}"
    );
    assert_eq!(state::<M>(a), before, "the instance's state changed");
    for k in run.warmup..run.warmup + 2 {
        let (sa, sb) = (run.advance(&m, a, k), run.advance(&m, b, k));
        assert_eq!(sa, sb, "step {k} after the forged state");
        assert_ne!(sa.0, fmi2Status::fmi2Fatal, "{:#?}", m.messages());
    }
    m.free(a);
    m.free(b);
    msg
}

/// What [`fuzz_states`] saw.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Fuzzed {
    /// Mutated states tried.
    pub tried: usize,
    /// Of those, damaged envelopes (kinds 0-2: a burst of flipped bits, a truncation, an
    /// extension), each of which must be refused.
    pub envelope: usize,
    /// Refused with fmi2Error (and a log message).
    pub refused: usize,
    /// Of those, refused past the envelope (decoding or semantic checks).
    pub refused_inside: usize,
    /// Accepted (a mutation that left a valid state), restored, re-serialized and stepped.
    pub accepted: usize,
    /// fmi2Fatal (or another status than OK/Error) from a deserialization, a restore, a step
    /// or a read after an accepted one.
    pub fatal: usize,
    /// Refusals by the panic guard of fmi2DeSerializeFMUstate (a gap in the checks).
    pub panics: usize,
}

/// Values written over 8-byte words of a payload by [`mutate`] (kind 5 and 6), and given to
/// Real variables by [`fuzz_calls`]: the numbers a model's checks must expect.
pub(super) const EXTREME: [f64; 10] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    -1.0,
    0.0,
    -0.0,
    1e300,
    -1e300,
    f64::MIN_POSITIVE,
    1e-300,
];

/// One random mutation of the serialized state `good` from the random words of `next`, and
/// its kind, one of nine. Kinds 0-2 damage the envelope and must always be refused: 0 XORs a
/// random nonzero pattern into one header field, or into a burst of at most 32 consecutive
/// payload bits (a 32-bit CRC detects every burst error of at most 32 bits); 1 truncates to
/// a random shorter length; 2 appends 1-32 random bytes. Kinds 3-8 put a valid envelope
/// around a changed payload (so the decoding and the semantic checks are what must refuse
/// it): bit flips, random bytes, extreme numbers ([`EXTREME`]) written over 8-byte words,
/// truncation or extension of the payload, and random payloads.
pub fn mutate(good: &[u8], next: &mut dyn FnMut() -> u64) -> (usize, Vec<u8>) {
    let mut below = |k: usize| (next() % k.max(1) as u64) as usize;
    let payload = ffi::open_state(good).expect("own state");
    // The header fields as byte ranges: magic and version, length, CRC-32.
    let magic = ffi::SERIAL_MAGIC.len();
    let fields = [
        (0, magic),
        (magic, magic + 8),
        (magic + 8, ffi::SERIAL_HEADER),
    ];
    let kind = below(9);
    let mut p = payload.to_vec();
    let bytes = match kind {
        0 => {
            let mut v = good.to_vec();
            if below(2) == 0 || payload.is_empty() {
                let (lo, hi) = fields[below(fields.len())];
                let at = lo + below(hi - lo);
                v[at] ^= 1 + below(255) as u8;
                // Maybe more bytes of the same field (`at` keeps its nonzero change).
                for j in (lo..hi).filter(|&j| j != at) {
                    if below(2) == 0 {
                        v[j] ^= below(256) as u8;
                    }
                }
            } else {
                // A burst: bits `start` and `start + len - 1` flipped, any in between.
                let payload_bits = 8 * payload.len();
                let start = 8 * ffi::SERIAL_HEADER + below(payload_bits);
                let len = (1 + below(32)).min(8 * v.len() - start);
                for bit in start..start + len {
                    if bit == start || bit == start + len - 1 || below(2) == 0 {
                        v[bit / 8] ^= 1 << (bit % 8);
                    }
                }
            }
            v
        }
        1 => good[..below(good.len())].to_vec(),
        2 => {
            let mut v = good.to_vec();
            for _ in 0..1 + below(32) {
                v.push(below(256) as u8);
            }
            v
        }
        3 => {
            for _ in 0..1 + below(3) {
                let bit = below(8 * p.len());
                p[bit / 8] ^= 1 << (bit % 8);
            }
            ffi::seal_state(&p)
        }
        4 => {
            let at = below(p.len());
            let end = (at + 1 + below(8)).min(p.len());
            for b in &mut p[at..end] {
                *b = below(256) as u8;
            }
            ffi::seal_state(&p)
        }
        5 | 6 if p.len() >= 8 => {
            let at = below(p.len() - 7);
            let x = EXTREME[below(EXTREME.len())];
            p[at..at + 8].copy_from_slice(&x.to_le_bytes());
            ffi::seal_state(&p)
        }
        5..=7 => {
            if below(2) == 0 {
                p.truncate(below(p.len()));
            } else {
                for _ in 0..1 + below(16) {
                    p.push(below(256) as u8);
                }
            }
            ffi::seal_state(&p)
        }
        _ => {
            let len = below(2 * p.len());
            ffi::seal_state(&(0..len).map(|_| below(256) as u8).collect::<Vec<_>>())
        }
    };
    (kind, bytes)
}

/// Robustness check 2: `n` random mutations ([`mutate`]) of a state serialized
/// mid-run, from the random words of `next`. Each is deserialized into the running instance
/// `a` and must return fmi2Error (with an error message naming the call) or fmi2OK, a
/// damaged envelope (kinds 0-2) always fmi2Error, and `a` must be untouched. An accepted one
/// is restored into a scratch instance, which is serialized again (those bytes must
/// deserialize again), then steps and is read three times (any status but fmi2Fatal).
/// Afterwards `a` steps bit for bit as an instance that saw no mutation.
pub fn fuzz_states<M: Model>(run: &Run<'_, M>, n: usize, next: &mut dyn FnMut() -> u64) -> Fuzzed {
    use fmi2Status::{fmi2Error, fmi2Fatal, fmi2OK};
    let m = Master::<M>::new();
    let a = (run.ready)(&m, "a");
    let b = (run.ready)(&m, "b");
    for k in 0..run.warmup {
        assert_eq!(
            run.advance(&m, a, k),
            run.advance(&m, b, k),
            "warm-up step {k}"
        );
    }
    let good = m.serialize(a);
    let before = state::<M>(a);
    let mut report = Fuzzed::default();
    for i in 0..n {
        let (kind, bytes) = mutate(&good, next);
        report.tried += 1;
        if kind <= 2 {
            report.envelope += 1;
            assert_ne!(bytes, good, "mutation {i} (kind {kind}) changed nothing");
        }
        m.clear();
        let (st, s) = m.deserialize(a, &bytes);
        let msg = m.last();
        match st {
            fmi2Error => {
                report.refused += 1;
                if kind >= 3 {
                    report.refused_inside += 1;
                }
                assert!(s.is_null(), "mutation {i}");
                assert!(
                    msg.starts_with("fmi2DeSerializeFMUstate: ") && msg.contains("state refused"),
                    "mutation {i} (kind {kind}) refused without a message: {:#?}",
                    m.messages()
                );
                if msg.contains("panic") {
                    eprintln!("mutation {i} (kind {kind}): {msg}");
                    report.panics += 1;
                }
            }
            fmi2OK => {
                assert!(
                    kind > 2,
                    "mutation {i} (kind {kind}): a damaged envelope was accepted"
                );
                assert!(!s.is_null(), "mutation {i}: fmi2OK without a state");
                report.accepted += 1;
                let x = m.instantiate("scratch", None);
                let r = m.restore(x, s);
                match r {
                    fmi2OK => {
                        // The restored instance serializes to bytes that are accepted again.
                        let again = m.serialize(x);
                        let (st2, s2) = m.deserialize(a, &again);
                        assert_eq!(
                            st2,
                            fmi2OK,
                            "mutation {i} (kind {kind}): the re-serialized state is refused: {}",
                            m.last()
                        );
                        let mut s2 = s2;
                        assert_eq!(unsafe { ffi::free_fmu_state::<M>(a, &mut s2) }, fmi2OK);
                    }
                    fmi2Error => {}
                    _ => {
                        eprintln!("mutation {i} (kind {kind}): restore {r:?}: {}", m.last());
                        report.fatal += 1;
                    }
                }
                for k in 0..3 {
                    (run.inputs)(&m, x, run.warmup + k);
                    let (step, reads) = (m.step(x, run.h), m.outputs(x).0);
                    if step == fmi2Fatal || reads.contains(&fmi2Fatal) {
                        eprintln!(
                            "mutation {i} (kind {kind}): fatal after an accepted state: {:#?}",
                            m.messages()
                        );
                        report.fatal += 1;
                        break;
                    }
                }
                m.free(x);
            }
            other => {
                eprintln!("mutation {i} (kind {kind}): {other:?}: {msg}");
                report.fatal += 1;
            }
        }
        assert_eq!(
            state::<M>(a),
            before,
            "mutation {i} changed the instance's state"
        );
    }
    for k in run.warmup..run.warmup + 2 {
        let (sa, sb) = (run.advance(&m, a, k), run.advance(&m, b, k));
        assert_eq!(sa, sb, "step {k} after the mutated states");
    }
    m.free(a);
    m.free(b);
    report
}
