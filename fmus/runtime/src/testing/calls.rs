//! The random call sequences of [`fuzz_calls`]: every FMI call in any state, with random
//! arguments and mutated states, must return fmi2OK, fmi2Warning, fmi2Discard or fmi2Error.
//! A [`Sequence`] holds one instance and the states it got; each call is drawn by its share
//! and made by one method of it.

use super::states::{mutate, EXTREME};
use super::*;
use crate::Kind;
use fmi2Status::*;

/// What [`fuzz_calls`] saw.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Called {
    /// FMI calls made.
    pub calls: usize,
    /// Of those, by returned status: fmi2OK, fmi2Warning, fmi2Discard, fmi2Error.
    pub ok: usize,
    pub warning: usize,
    pub discard: usize,
    pub error: usize,
    /// fmi2DoStep calls that returned fmi2OK.
    pub steps: usize,
    /// Mutated serialized states ([`mutate`]) given to fmi2DeSerializeFMUstate, and of
    /// those accepted (a mutation that left a valid state; later set into the instance).
    pub mutated: usize,
    pub mutated_accepted: usize,
    /// Unmutated serialized states refused by fmi2DeSerializeFMUstate (must be 0: every
    /// state the model serialized, in any FMI state, is one it accepts).
    pub own_refused: usize,
    /// Instances in Error or Terminated restored to their initialized state.
    pub restarts: usize,
    /// The fmi2Error returns by function.
    pub errors_by_call: std::collections::BTreeMap<&'static str, usize>,
    /// Calls that returned fmi2Fatal (or a status that is not one of fmi2Status), and
    /// calls after which the instance was in the Fatal state: a panic of the FMU or a
    /// fatal error, each printed with its log.
    pub fatal: usize,
}

/// Robustness check 3: `sequences` random sequences of `len` FMI calls each, from
/// the random words of `next`, on one instance per sequence (initialized by `run.ready`, a
/// third of them reset to before initialization): fmi2SetReal/Integer/Boolean of a random
/// variable, mostly an input (or a value reference that does not exist), to a random value
/// (mostly its start value, scaled a little or not; else its min or max, one beyond them,
/// the numbers of [`EXTREME`], a random integer), fmi2GetReal/Integer/
/// Boolean of random variables, fmi2DoStep at the current or another time by the run's step,
/// a fraction of it, 0, a negative, NaN or infinite size (after the run's inputs), the
/// calls of the state machine (fmi2SetupExperiment with random times, fmi2Enter/
/// ExitInitializationMode, fmi2Terminate, fmi2Reset), fmi2Get/Set/FreeFMUstate, the
/// serialization of a state and the deserialization of a mutated one ([`mutate`]; an
/// accepted one is kept and may be set later), fmi2CancelStep, fmi2Get*Status of a random
/// kind and fmi2SetDebugLogging. Every call in any state must return fmi2OK, fmi2Warning,
/// fmi2Discard or fmi2Error, never fmi2Fatal: the runtime turns a panic of the model into
/// fmi2Fatal, so this counts the panics that reach the caller. Counted in [`Called::fatal`]
/// (each printed with the log); the instance is then freed and the sequence ends. An
/// instance in Error or Terminated is mostly restored (fmi2SetFMUstate) to the state it had
/// after `run.ready` ([`Called::restarts`]).
pub fn fuzz_calls<M: Model>(
    run: &Run<'_, M>,
    sequences: usize,
    len: usize,
    next: &mut dyn FnMut() -> u64,
) -> Called {
    let vars = Drawn::of(M::Vars::decls());
    let mut report = Called::default();
    for seq in 0..sequences {
        let mut below = |k: usize| (next() % k.max(1) as u64) as usize;
        let mut s = Sequence::start(run, &mut below);
        for call in 0..len {
            s.restart_if_stopped(run, &mut below, &mut report, seq);
            let (name, st) = s.call(run, &vars, &mut below, &mut report, seq, call);
            if !s.count(&mut report, name, st, seq, call) {
                break;
            }
        }
        s.end(seq);
    }
    report
}

/// The random draws of a sequence: `below(k)` is a number in `0..k`.
type Below<'b> = &'b mut dyn FnMut(usize) -> usize;

/// The variables [`fuzz_calls`] draws from, by kind, and a value reference that does not exist.
struct Drawn {
    decls: Vec<crate::VarDecl>,
    reals: Vec<usize>,
    ints: Vec<usize>,
    bools: Vec<usize>,
    bogus_vr: u32,
}

impl Drawn {
    fn of(decls: Vec<crate::VarDecl>) -> Self {
        let of = |k: Kind| (0..decls.len()).filter(|&i| decls[i].kind == k).collect();
        let (reals, ints, bools) = (of(Kind::Real), of(Kind::Integer), of(Kind::Boolean));
        let bogus_vr = decls.len() as u32 + 1000;
        Drawn {
            decls,
            reals,
            ints,
            bools,
            bogus_vr,
        }
    }

    /// Mostly (3 in 4) one of the inputs among `of` (settable in every state but Error and
    /// Terminated), else any of them.
    fn pick(&self, of: &[usize], below: Below<'_>) -> &crate::VarDecl {
        let inputs: Vec<_> = of
            .iter()
            .filter(|&&i| self.decls[i].spec.causality == modeldesc::Causality::Input)
            .collect();
        if !inputs.is_empty() && below(4) != 0 {
            &self.decls[*inputs[below(inputs.len())]]
        } else {
            &self.decls[of[below(of.len())]]
        }
    }
}

/// A Real value for `d`: mostly its start value (scaled a little or not), else its bounds,
/// just beyond them, or an extreme number.
fn real_for(d: &crate::VarDecl, below: Below<'_>) -> f64 {
    let start: f64 = d.start.parse().unwrap_or(0.0);
    match below(10) {
        0..=5 => start * [1.0, 0.99, 1.01, 0.5, 2.0, 0.0][below(6)],
        6 => d.spec.min.unwrap_or(-1.0),
        7 => d.spec.max.unwrap_or(1.0),
        8 => d.spec.min.map_or(-1e6, |x| x - 1e-3) * [1.0, -1.0][below(2)],
        _ => EXTREME[below(EXTREME.len())],
    }
}

fn next_i32(below: Below<'_>) -> i32 {
    (below(1 << 16) as u32 | (below(1 << 16) as u32) << 16) as i32
}

/// One FMI call of a sequence: the function's name and what it returned.
type Call = (&'static str, fmi2Status);

/// One sequence of [`fuzz_calls`]: its master and instance, the state to restart from, the
/// states got or deserialized (live until freed at the end) and the bytes serialized from
/// them, and the step `k` whose inputs come next.
struct Sequence<M: Model> {
    m: Master<M>,
    c: fmi2Component,
    initial: fmi2FMUstate,
    held: Vec<fmi2FMUstate>,
    saved: Vec<Vec<u8>>,
    k: usize,
}

impl<M: Model> Sequence<M> {
    fn start(run: &Run<'_, M>, below: Below<'_>) -> Self {
        let m = Master::<M>::new();
        let c = (run.ready)(&m, "fuzz");
        // The initialized instance's state, to restart from (fmi2SetFMUstate is allowed in
        // every state but Fatal; much cheaper than a new instance of the heavier models).
        let mut initial: fmi2FMUstate = std::ptr::null_mut();
        assert_eq!(unsafe { ffi::get_fmu_state::<M>(c, &mut initial) }, fmi2OK);
        if below(3) == 0 {
            // A third of the sequences start before initialization.
            assert_eq!(unsafe { ffi::reset::<M>(c) }, fmi2OK, "{}", m.last());
        }
        Sequence {
            m,
            c,
            initial,
            held: Vec::new(),
            saved: Vec::new(),
            k: run.warmup,
        }
    }

    /// An instance in Error or Terminated can only be reset or restored: most of the time it
    /// is restored to its initialized state, so that the sequence goes on stepping.
    fn restart_if_stopped(
        &mut self,
        run: &Run<'_, M>,
        below: Below<'_>,
        report: &mut Called,
        seq: usize,
    ) {
        if matches!(state::<M>(self.c), State::Error | State::Terminated) && below(3) != 0 {
            let st = unsafe { ffi::set_fmu_state::<M>(self.c, self.initial) };
            assert_eq!(st, fmi2OK, "sequence {seq}: restart: {}", self.m.last());
            self.k = run.warmup;
            report.restarts += 1;
        }
    }

    /// A random call, by the shares of [`fuzz_calls`].
    fn call(
        &mut self,
        run: &Run<'_, M>,
        vars: &Drawn,
        below: Below<'_>,
        report: &mut Called,
        seq: usize,
        call: usize,
    ) -> Call {
        unsafe {
            match below(40) {
                0..=5 => self.set_real(vars, below),
                6 => self.set_integer(vars, below),
                7 => self.set_boolean(vars, below),
                8..=10 => self.get_values(vars, below),
                11..=20 => self.step(run, below, report),
                21 => self.setup_experiment(below),
                22 => self.state_machine(below),
                23..=26 => self.fmu_state(below),
                27..=32 if self.saved.is_empty() || below(3) == 0 => self.serialize(below),
                27..=32 => self.deserialize(below, report, seq, call),
                33 => ("fmi2CancelStep", ffi::cancel_step::<M>(self.c)),
                34..=36 => self.status(below),
                _ => self.debug_logging(below),
            }
        }
    }

    fn set_real(&self, vars: &Drawn, below: Below<'_>) -> Call {
        let (vr, v) = if below(20) == 0 || vars.reals.is_empty() {
            (vars.bogus_vr, 1.0)
        } else {
            let d = vars.pick(&vars.reals, below);
            (d.value_reference, real_for(d, below))
        };
        ("fmi2SetReal", unsafe {
            ffi::set_real::<M>(self.c, &vr, 1, &v)
        })
    }

    fn set_integer(&self, vars: &Drawn, below: Below<'_>) -> Call {
        let (vr, v) = if below(20) == 0 || vars.ints.is_empty() {
            (vars.bogus_vr, 0)
        } else {
            let d = vars.pick(&vars.ints, below);
            let start: i32 = d.start.parse().unwrap_or(0);
            let lo = d.spec.min.unwrap_or(-10.0) as i32;
            let hi = d.spec.max.unwrap_or(10.0) as i32;
            let v = match below(8) {
                0..=3 => start,
                4 => lo + below((hi - lo).max(0) as usize + 1) as i32,
                5 => lo.saturating_sub(1),
                6 => hi.saturating_add(1),
                _ => next_i32(below),
            };
            (d.value_reference, v)
        };
        ("fmi2SetInteger", unsafe {
            ffi::set_integer::<M>(self.c, &vr, 1, &v)
        })
    }

    fn set_boolean(&self, vars: &Drawn, below: Below<'_>) -> Call {
        let vr = if below(20) == 0 || vars.bools.is_empty() {
            vars.bogus_vr
        } else {
            vars.pick(&vars.bools, below).value_reference
        };
        let v = [fmi2False, fmi2True, fmi2False, fmi2True, 7][below(5)];
        ("fmi2SetBoolean", unsafe {
            ffi::set_boolean::<M>(self.c, &vr, 1, &v)
        })
    }

    /// fmi2Get* of 1 to 4 random variables, by the kind of the first one (a mixed list is an
    /// error by name).
    fn get_values(&self, vars: &Drawn, below: Below<'_>) -> Call {
        let decls = &vars.decls;
        let n = 1 + below(4);
        let vrs: Vec<u32> = (0..n)
            .map(|_| match below(20) {
                0 => vars.bogus_vr,
                _ => decls[below(decls.len())].value_reference,
            })
            .collect();
        let kind = decls
            .iter()
            .find(|d| d.value_reference == vrs[0])
            .map_or(Kind::Real, |d| d.kind);
        let (c, vr) = (self.c, vrs.as_ptr());
        unsafe {
            match kind {
                Kind::Integer => {
                    let mut out = vec![0; n];
                    let st = ffi::get_integer::<M>(c, vr, n, out.as_mut_ptr());
                    ("fmi2GetInteger", st)
                }
                Kind::Boolean => {
                    let mut out = vec![0; n];
                    let st = ffi::get_boolean::<M>(c, vr, n, out.as_mut_ptr());
                    ("fmi2GetBoolean", st)
                }
                _ => {
                    let mut out = vec![0.0; n];
                    let st = ffi::get_real::<M>(c, vr, n, out.as_mut_ptr());
                    ("fmi2GetReal", st)
                }
            }
        }
    }

    /// fmi2DoStep (half the time after the run's inputs of the next step) at the current or
    /// another time, by the run's step or a wrong one.
    fn step(&mut self, run: &Run<'_, M>, below: Below<'_>, report: &mut Called) -> Call {
        let c = self.c;
        if below(2) == 0 {
            (run.inputs)(&self.m, c, self.k);
            self.k += 1;
        }
        let now = instance::<M>(c).time();
        let t = if below(20) == 0 { now + run.h } else { now };
        let h = match below(20) {
            0 => 0.5 * run.h,
            1 => 0.0,
            2 => -run.h,
            3 => f64::NAN,
            4 => f64::INFINITY,
            _ => run.h,
        };
        let st = unsafe { ffi::do_step::<M>(c, t, h, fmi2True) };
        if st == fmi2OK {
            report.steps += 1;
        }
        ("fmi2DoStep", st)
    }

    fn setup_experiment(&self, below: Below<'_>) -> Call {
        let start = [0.0, 1.0, -1.0, f64::NAN][below(4)];
        let stop = [10.0, 0.5, -5.0, f64::INFINITY][below(4)];
        let st = unsafe {
            ffi::setup_experiment::<M>(
                self.c,
                below(2) as fmi2Boolean,
                [1e-6, -1.0, f64::NAN][below(3)],
                start,
                below(2) as fmi2Boolean,
                stop,
            )
        };
        ("fmi2SetupExperiment", st)
    }

    fn state_machine(&self, below: Below<'_>) -> Call {
        let c = self.c;
        unsafe {
            match below(4) {
                0 => (
                    "fmi2EnterInitializationMode",
                    ffi::enter_initialization_mode::<M>(c),
                ),
                1 => (
                    "fmi2ExitInitializationMode",
                    ffi::exit_initialization_mode::<M>(c),
                ),
                2 => ("fmi2Terminate", ffi::terminate::<M>(c)),
                _ => ("fmi2Reset", ffi::reset::<M>(c)),
            }
        }
    }

    /// fmi2SetFMUstate (NULL or a held state), fmi2FreeFMUstate of a held state, or
    /// fmi2GetFMUstate into a new one.
    fn fmu_state(&mut self, below: Below<'_>) -> Call {
        let c = self.c;
        unsafe {
            match below(16) {
                0 => (
                    "fmi2SetFMUstate",
                    ffi::set_fmu_state::<M>(c, std::ptr::null_mut()),
                ),
                1..=5 if !self.held.is_empty() => {
                    let s = self.held[below(self.held.len())];
                    ("fmi2SetFMUstate", ffi::set_fmu_state::<M>(c, s))
                }
                6..=9 if !self.held.is_empty() => {
                    let mut s = self.held.swap_remove(below(self.held.len()));
                    ("fmi2FreeFMUstate", ffi::free_fmu_state::<M>(c, &mut s))
                }
                _ => self.get_state(),
            }
        }
    }

    /// fmi2GetFMUstate into a new state, held when the call made one.
    fn get_state(&mut self) -> Call {
        let mut s: fmi2FMUstate = std::ptr::null_mut();
        let st = unsafe { ffi::get_fmu_state::<M>(self.c, &mut s) };
        if !s.is_null() {
            self.held.push(s);
        }
        ("fmi2GetFMUstate", st)
    }

    /// Serializes a held state, or the instance's (got and held first); sometimes into a
    /// buffer too small.
    fn serialize(&mut self, below: Below<'_>) -> Call {
        if self.held.is_empty() || below(2) == 0 {
            let got = self.get_state();
            if got.1 != fmi2OK {
                return got;
            }
        }
        let (c, s) = (self.c, self.held[below(self.held.len())]);
        let mut size = 0usize;
        let st = unsafe { ffi::serialized_fmu_state_size::<M>(c, s, &mut size) };
        if st != fmi2OK {
            return ("fmi2SerializedFMUstateSize", st);
        }
        let n = if below(8) == 0 { size / 2 } else { size };
        let mut buf = vec![0u8; n];
        let p = buf.as_mut_ptr() as *mut fmi2Byte;
        let st = unsafe { ffi::serialize_fmu_state::<M>(c, s, p, n) };
        if st == fmi2OK {
            self.saved.push(buf);
        }
        ("fmi2SerializeFMUstate", st)
    }

    /// Deserializes a serialized state, mutated 3 times in 4 ([`mutate`]); an accepted one is
    /// held (and may be set later). A state this model serialized must be accepted, in any
    /// state.
    fn deserialize(
        &mut self,
        below: Below<'_>,
        report: &mut Called,
        seq: usize,
        call: usize,
    ) -> Call {
        let good = &self.saved[below(self.saved.len())];
        let bytes = if below(4) == 0 {
            good.clone()
        } else {
            report.mutated += 1;
            mutate(good, &mut || below(usize::MAX) as u64).1
        };
        let mutated = &bytes != good;
        let (st, s) = self.m.deserialize(self.c, &bytes);
        if !mutated && st != fmi2OK {
            eprintln!(
                "sequence {seq}, call {call}: own state refused: {}",
                self.m.last()
            );
            report.own_refused += 1;
        }
        if !s.is_null() {
            if mutated {
                report.mutated_accepted += 1;
            }
            self.held.push(s);
        }
        ("fmi2DeSerializeFMUstate", st)
    }

    /// fmi2GetStatus, fmi2GetRealStatus or fmi2GetBooleanStatus of a random kind (one below
    /// and one above the defined ones included).
    fn status(&self, below: Below<'_>) -> Call {
        let c = self.c;
        let kind = below(6) as c_int - 1;
        unsafe {
            match below(3) {
                0 => {
                    let mut v = 0;
                    ("fmi2GetStatus", ffi::get_status::<M>(c, kind, &mut v))
                }
                1 => {
                    let mut v = 0.0;
                    let st = ffi::get_real_status::<M>(c, kind, &mut v);
                    ("fmi2GetRealStatus", st)
                }
                _ => {
                    let mut v = 0;
                    let st = ffi::get_boolean_status::<M>(c, kind, &mut v);
                    ("fmi2GetBooleanStatus", st)
                }
            }
        }
    }

    fn debug_logging(&self, below: Below<'_>) -> Call {
        let on = below(2) as fmi2Boolean;
        let cat =
            CString::new(["logStatusError", "logCalls", "logEvents", "noSuchCategory"][below(4)])
                .unwrap();
        let cats = [cat.as_ptr()];
        let n = below(2);
        let st = unsafe { ffi::set_debug_logging::<M>(self.c, on, n, cats.as_ptr()) };
        ("fmi2SetDebugLogging", st)
    }

    /// Counts the call's status; false (the sequence ends) after a fatal one, printed with
    /// the log.
    fn count(
        &self,
        report: &mut Called,
        name: &'static str,
        st: fmi2Status,
        seq: usize,
        call: usize,
    ) -> bool {
        report.calls += 1;
        match st {
            fmi2OK => report.ok += 1,
            fmi2Warning => report.warning += 1,
            fmi2Discard => report.discard += 1,
            fmi2Error => {
                report.error += 1;
                *report.errors_by_call.entry(name).or_default() += 1;
            }
            _ => {}
        }
        if !matches!(st, fmi2OK | fmi2Warning | fmi2Discard | fmi2Error)
            || state::<M>(self.c) == State::Fatal
        {
            eprintln!(
                "sequence {seq}, call {call}: {name} returned {st:?}, instance {:?}: {:#?}",
                state::<M>(self.c),
                self.m.messages()
            );
            report.fatal += 1;
            return false;
        }
        // The log is kept short (the recent part of it is printed on a fatal).
        if self.m.logger.log.borrow().len() > 200 {
            self.m.clear();
        }
        true
    }

    /// Frees the held states and the instance. (In Fatal the held states leak:
    /// fmi2FreeFMUstate is not allowed there.)
    fn end(mut self, seq: usize) {
        let c = self.c;
        if state::<M>(c) != State::Fatal {
            self.held.push(self.initial);
            for mut s in self.held {
                let st = unsafe { ffi::free_fmu_state::<M>(c, &mut s) };
                assert_eq!(
                    st,
                    fmi2OK,
                    "sequence {seq}: fmi2FreeFMUstate: {}",
                    self.m.last()
                );
            }
        }
        self.m.free(c);
    }
}
