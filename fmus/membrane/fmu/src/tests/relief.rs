//! The relief valve on the packaged (default-grid) tables: its default holds the far-end force
//! and keeps F_max below the working range, and it can be left out.

use super::*;

/// A resource folder with the packaged (default-grid) tables, written once per test binary.
fn full_resources() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        MembraneFmu::write_resources(d.path()).unwrap();
        d
    })
    .path()
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "generates the full default tables; run with --release"
)]
fn default_relief_valve_holds_the_far_end_force_and_keeps_f_max_below_the_working_range() {
    // Section 5-4-4: the valve is fitted by default, set for F_max = 40 N and the set's hold
    // force at 15 mm (side 25 N, back 40 N: DEFAULT_*_HOLD_FORCE). The side valve's opening
    // pressure is the pressure at which a tight (valve-less) closed system with the same
    // membrane presses with 1.05 times the hold force at the far end of the working range,
    // 15 mm (Boyle, Eq. 5-12, and the contact Newton solve: another path than the design's
    // contact-table solve at a given pressure); the back valve's is capped, at the pressure at
    // which that closed system presses with F_max at 5 mm, the near end (1.05 x 40 N at 15 mm
    // needs more). A membrane driven into contact presses with at most 40 N, the valve open, at
    // every gap from 3 mm (side) or 5 mm (back) to 15 mm.
    for (set, hold, from_mm) in [
        (1, DEFAULT_SIDE_HOLD_FORCE, 3),
        (2, DEFAULT_BACK_HOLD_FORCE, 5),
    ] {
        let mut v = MembraneVars {
            set,
            piston: 1.0,
            ..Default::default()
        };
        assert!(v.relief_valve && v.relief_force == 40.0);
        assert_eq!(
            (v.side_hold_force, v.back_hold_force),
            (DEFAULT_SIDE_HOLD_FORCE, DEFAULT_BACK_HOLD_FORCE)
        );
        let mut m = MembraneFmu::new(&v, Some(full_resources())).unwrap();
        m.exit_initialization(&mut v).unwrap();
        let prm = if set == 1 {
            ActuatorParams::side_optimal()
        } else {
            ActuatorParams::back_optimal()
        };
        let tables = table_file::load(&full_resources().join(NO_SLIP_TABLES)).unwrap();
        // A piston of twice the volume (the Table 5-7 piston reaches about the hold force at
        // 15 mm with u = 1): the contact state at a given force and gap is the membrane's.
        let long = ActuatorParams {
            piston_volume: 2.0 * prm.piston_volume,
            ..prm
        };
        let tight = Actuator::physical(long, Arc::new(tables)).unwrap();
        let (_, at_hold) = membrane::design::preload_state(&tight, 15e-3, 1.05 * hold).unwrap();
        let (_, at_cap) = membrane::design::preload_state(&tight, 5e-3, 40.0).unwrap();
        let expected = at_hold.pressure.min(at_cap.pressure);
        assert_eq!(
            expected == at_cap.pressure,
            set == 2,
            "the back valve is the capped one"
        );
        assert!(
            (v.relief_pressure / expected - 1.0).abs() < 1e-6,
            "set {set}: {} Pa against {} Pa",
            v.relief_pressure,
            expected
        );
        let (mut opened, mut evaluated) = (0, 0);
        for u in [0.6, 0.8, 1.0] {
            v.piston = u;
            v.compression = 0.0;
            m.update_outputs(&mut v).unwrap();
            for gap_mm in from_mm..=15 {
                v.compression = v.free_deflection - gap_mm as f64 * 1e-3;
                // Refused: the tight state (solved before the valve) beyond the tables.
                if m.update_outputs(&mut v).is_err() {
                    continue;
                }
                evaluated += 1;
                opened += usize::from(v.relief_valve_open);
                assert!(
                    v.force <= 40.0 * (1.0 + 1e-9),
                    "set {set} u {u} gap {gap_mm} mm: {} N",
                    v.force
                );
            }
        }
        assert!(
            evaluated > 20 && opened > 0,
            "set {set}: {evaluated} states, {opened} open"
        );
    }
}

#[test]
fn relief_valve_can_be_left_out() {
    // relief_valve = false is the thesis' simulated system: no opening pressure, and at full
    // input a membrane presses on a 5 mm surface with more than F_max (the tight closed system).
    let mut v = MembraneVars {
        relief_valve: false,
        piston: 0.8,
        ..Default::default()
    };
    let mut m = initialized(&mut v).unwrap();
    assert_eq!(v.relief_pressure, 0.0);
    v.compression = v.free_deflection - 5e-3;
    m.update_outputs(&mut v).unwrap();
    assert!(!v.relief_valve_open && v.force > 40.0, "{} N", v.force);
}
