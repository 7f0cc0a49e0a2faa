//! Acceptance tests of the membrane issue that need the closed system and the tables.
//!
//! Tests marked `needs --release` generate the full default tables (a few seconds optimised,
//! minutes unoptimised) and are ignored in debug builds; run them with
//! `cargo test -p membrane --release` (or `-- --include-ignored` in debug).
//! The other tests use a coarse table grid that is cheap to generate in debug builds.

use std::sync::{Arc, OnceLock};

use membrane::pneumatic::{AIR_DENSITY_ATM, P_ATM};
use membrane::{
    design, direct, table_file, Actuator, ActuatorParams, Contact, MechanicsTables, MembraneError,
    PneumaticActuator, TableSpec,
};

fn coarse(contact: Contact) -> Arc<MechanicsTables> {
    static FR: OnceLock<Arc<MechanicsTables>> = OnceLock::new();
    static NS: OnceLock<Arc<MechanicsTables>> = OnceLock::new();
    let cell = match contact {
        Contact::Frictionless => &FR,
        Contact::NoSlip => &NS,
    };
    cell.get_or_init(|| Arc::new(MechanicsTables::generate(contact, &TableSpec::coarse()).unwrap()))
        .clone()
}

fn full(contact: Contact) -> Arc<MechanicsTables> {
    static FR: OnceLock<Arc<MechanicsTables>> = OnceLock::new();
    static NS: OnceLock<Arc<MechanicsTables>> = OnceLock::new();
    let cell = match contact {
        Contact::Frictionless => &FR,
        Contact::NoSlip => &NS,
    };
    cell.get_or_init(|| {
        Arc::new(MechanicsTables::generate(contact, &TableSpec::default()).unwrap())
    })
    .clone()
}

/// All three models for one parameter set, on the coarse tables.
fn coarse_actuators(prm: &ActuatorParams) -> Vec<Actuator> {
    vec![
        Actuator::geometric(prm.clone()).unwrap(),
        Actuator::physical(prm.clone(), coarse(Contact::NoSlip)).unwrap(),
        Actuator::physical(prm.clone(), coarse(Contact::Frictionless)).unwrap(),
    ]
}

#[test]
fn boyle_product_is_constant_along_inflation() {
    // Issue acceptance item: (P + P_atm) V_total is constant (= P_atm V_atm, Eq. 5-12) along any
    // inflation path: here u from 0.2 to 1 against a plate 12 mm from the clamp plane.
    let prm = ActuatorParams::side_optimal();
    let c = P_ATM * prm.atmospheric_volume();
    for act in coarse_actuators(&prm) {
        for i in 0..=8 {
            let u = 0.2 + 0.1 * i as f64;
            let st = act.state_at_gap(u, 12e-3, act.nominal_gas()).unwrap();
            let prod = (st.pressure + P_ATM) * st.total_volume;
            assert!(
                (prod / c - 1.0).abs() < 1e-12,
                "{:?} u {u}: {prod} vs {c}",
                act.model()
            );
        }
    }
    // The direct (table-free) solver too, with its own tolerance.
    let d = direct::closed_state(&prm, Contact::NoSlip, 0.8, 5e-3, 0.02).unwrap();
    let vt = d.membrane_volume + 0.2 * prm.piston_volume + prm.tube_volume;
    assert!(((d.pressure + P_ATM) * vt / c - 1.0).abs() < 1e-9);
}

#[test]
fn analytic_stiffness_matches_finite_difference_of_force() {
    // Issue acceptance item: k of Eq. (5-14), computed from the model's derivatives, equals a
    // central finite difference of F(x) at fixed u to 1e-5 relative, over the working range.
    let prm = ActuatorParams::side_optimal();
    for act in coarse_actuators(&prm) {
        // Points around the 15 N preload of Fig. 5-7 (u at 15 N: ~0.41, 0.64, 0.88).
        for &(gap, us) in &[
            (6e-3, [0.37, 0.41, 0.45]),
            (10e-3, [0.60, 0.64, 0.68]),
            (14e-3, [0.84, 0.88, 0.92]),
        ] {
            for &u in &us {
                let delta = act.free_deflection(u).unwrap();
                let x = delta - gap;
                let st = act.state(u, x).unwrap();
                let h = 1e-7;
                let fd = (act.state(u, x + h).unwrap().force - act.state(u, x - h).unwrap().force)
                    / (2.0 * h);
                let rel = (st.stiffness - fd) / fd;
                assert!(
                    rel.abs() < 1e-5,
                    "{:?} u {u} gap {gap}: k {} fd {fd} ({rel:e})",
                    act.model(),
                    st.stiffness
                );
            }
        }
    }
}

#[test]
fn gap_estimate_inverts_the_pressure() {
    // Section 5-7-4: from (u, P) the gap is recovered; free inflation gives delta(u) (never more).
    let prm = ActuatorParams::side_optimal();
    for act in coarse_actuators(&prm) {
        for &(u, gap) in &[(0.6, 8e-3), (0.9, 13e-3)] {
            let st = act.state_at_gap(u, gap, act.nominal_gas()).unwrap();
            let est = act.estimate_gap(u, st.pressure).unwrap();
            assert!(
                (est - gap).abs() < 1e-8,
                "{:?}: {est} vs {gap}",
                act.model()
            );
        }
        let u = 0.4;
        let free = act.free_pressure(u).unwrap();
        let delta = act.free_deflection(u).unwrap();
        assert_eq!(act.estimate_gap(u, free).unwrap(), delta);
        assert_eq!(act.estimate_gap(u, 0.5 * free).unwrap(), delta);
    }
}

#[test]
fn relief_valve_holds_the_threshold_and_vents() {
    // Section 5-4-4: above the opening pressure the valve vents; the pressure is held there and
    // Boyle's law holds with the reduced charge.
    let mut prm = ActuatorParams::side_optimal();
    prm.relief_pressure = Some(5e3);
    for act in coarse_actuators(&prm) {
        let model = act.model();
        let mut pa = PneumaticActuator::new(act);
        let unvalved = {
            let mut p = prm.clone();
            p.relief_pressure = None;
            match model {
                membrane::Model::Geometric => Actuator::geometric(p).unwrap(),
                membrane::Model::PhysicalNoSlip => {
                    Actuator::physical(p, coarse(Contact::NoSlip)).unwrap()
                }
                membrane::Model::PhysicalFrictionless => {
                    Actuator::physical(p, coarse(Contact::Frictionless)).unwrap()
                }
            }
        };
        let gap = 8e-3;
        let open = unvalved
            .state_at_gap(0.6, gap, unvalved.nominal_gas())
            .unwrap();
        assert!(
            open.pressure > 5e3,
            "{model:?}: test point must exceed the threshold"
        );
        let st = pa.update(0.6, gap).unwrap();
        assert!(st.relief_open);
        assert_eq!(st.pressure, 5e3);
        assert!(pa.vented > 0.0);
        assert!(
            ((st.pressure + P_ATM) * st.total_volume / (P_ATM * pa.gas_volume) - 1.0).abs() < 1e-12
        );
        // Back at a lower input the vented actuator presses less than a tight one would.
        let later = pa.update(0.5, gap).unwrap();
        let tight = unvalved
            .state_at_gap(0.5, gap, unvalved.nominal_gas())
            .unwrap();
        assert!(!later.relief_open);
        assert!(later.pressure < tight.pressure, "{model:?}");
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs --release: generates the full tables"
)]
fn relief_opening_pressure_bounds_the_force_and_holds_the_far_end_force() {
    // Section 5-4-4 with Eq. (5-13): the opening pressure chosen for F_max = 40 N and each
    // set's hold force at 15 mm (side 25 N, back 21.4 N). Checked on another path than the
    // design's own (the contact table solved at a given pressure): the closed system without a
    // valve (Boyle, Eq. 5-12) pressing with 1.05 times the hold force at the far end of the
    // working range (15 mm) must hold the opening pressure there, to the solves' accuracy;
    // the valved actuator still presses with the hold force at 15 mm with the valve shut; and,
    // driven far into contact at every gap from where the design's bound starts to 15 mm, it
    // never presses with more than 40 N.
    for (prm, hold) in [
        (ActuatorParams::side_optimal(), 25.0),
        (ActuatorParams::back_optimal(), 21.4),
    ] {
        // The full tables: the back set's 5 mm is D/R = 0.086, below the coarse grid.
        let tables = full(Contact::NoSlip);
        let tight = Actuator::physical(prm.clone(), tables.clone()).unwrap();
        let d = design::relief_design(&tight, 40.0, hold).unwrap();
        let pr = d.pressure;
        assert!(
            d.flat < pr && pr < d.working_range,
            "R {}: {d:?}",
            prm.radius
        );
        // The Table 5-7 piston reaches about the hold force at 15 mm with u = 1 (the back
        // set: 21.4 N at u = 0.993); the contact state at a given force and gap depends on the
        // membrane alone, so a piston of twice the volume shows the pressure there.
        let long = Actuator::physical(
            ActuatorParams {
                piston_volume: 2.0 * prm.piston_volume,
                ..prm.clone()
            },
            tables.clone(),
        )
        .unwrap();
        let (_, at_hold) = design::preload_state(&long, 15e-3, 1.05 * hold).unwrap();
        assert!(
            (at_hold.pressure / pr - 1.0).abs() < 1e-6,
            "R {}: closed system at 1.05 x {hold} N, 15 mm holds {} Pa, opening pressure {pr} Pa",
            prm.radius,
            at_hold.pressure
        );
        let mut valved = prm.clone();
        valved.relief_pressure = Some(pr);
        let valved = Actuator::physical(valved, tables.clone()).unwrap();
        let mut long_valved = long.params().clone();
        long_valved.relief_pressure = Some(pr);
        let long_valved = Actuator::physical(long_valved, tables).unwrap();
        let (_, held) = design::preload_state(&long_valved, 15e-3, hold).unwrap();
        assert!(
            !held.relief_open,
            "R {}: the valve opens at the hold force",
            prm.radius
        );
        // From the bound's gap (the side set: 2.7 mm; the back set: below the tables' 2.92 mm,
        // so from there) to 15 mm.
        let near = design::relief_bound_gap(&tight, 40.0, pr)
            .unwrap()
            .unwrap_or(0.05 * prm.radius * (1.0 + 1e-9));
        assert!(near < 5e-3, "R {}: bound from {near} m", prm.radius);
        let mut opened = 0;
        for j in 0..=20 {
            let g = near + (15e-3 - near) * j as f64 / 20.0;
            for u in [0.6, 0.8, 1.0] {
                let Ok(st) = valved.state_at_gap(u, g, valved.nominal_gas()) else {
                    continue; // beyond the limit point or the table: not this check's
                };
                opened += usize::from(st.relief_open);
                assert!(
                    st.force <= 40.0 * (1.0 + 1e-9),
                    "R {} gap {g} u {u}: {} N",
                    prm.radius,
                    st.force
                );
            }
        }
        assert!(opened > 0, "R {}: the valve never opened", prm.radius);
    }
}

#[test]
fn leak_removes_the_given_mass() {
    let mut prm = ActuatorParams::side_optimal();
    prm.leak_rate = 1e-7; // kg/s
    let mut pa = PneumaticActuator::new(Actuator::geometric(prm).unwrap());
    let before = pa.update(0.8, 10e-3).unwrap();
    pa.leak(10.0).unwrap();
    let expected = 1e-7 * 10.0 / AIR_DENSITY_ATM;
    assert!((pa.leaked - expected).abs() < 1e-18);
    let after = pa.update(0.8, 10e-3).unwrap();
    assert!(after.pressure < before.pressure);
}

#[test]
fn bad_parameters_are_named() {
    // Issue acceptance item: bad parameters return an error naming the parameter, never NaN.
    let name_of = |e: MembraneError| match e {
        MembraneError::InvalidParameter { name, .. } => name,
        other => panic!("unexpected error {other}"),
    };
    let base = ActuatorParams::side_optimal();
    let mut p = base.clone();
    p.thickness = 0.0;
    assert!(name_of(Actuator::geometric(p).unwrap_err()).starts_with("h0"));
    let mut p = base.clone();
    p.radius = -1.0;
    assert!(name_of(Actuator::geometric(p).unwrap_err()).starts_with("R "));
    let mut p = base.clone();
    p.piston_volume = -1e-6;
    assert!(name_of(Actuator::geometric(p).unwrap_err()).starts_with("V_piston"));
    let mut p = base.clone();
    p.tube_volume = f64::NAN;
    assert!(name_of(Actuator::geometric(p).unwrap_err()).starts_with("V_tube"));
    let act = Actuator::geometric(base).unwrap();
    assert_eq!(name_of(act.state(1.2, 0.0).unwrap_err()), "u");
    assert_eq!(name_of(act.state(-0.1, 0.0).unwrap_err()), "u");
    assert_eq!(name_of(act.state(f64::NAN, 0.0).unwrap_err()), "u");
    assert!(name_of(act.state(0.5, -1e-3).unwrap_err()).starts_with("x"));
    assert!(name_of(act.state(0.5, f64::NAN).unwrap_err()).starts_with("x"));
    assert!(name_of(act.state(0.5, 1.0).unwrap_err()).starts_with("x"));
}

#[test]
fn table_file_round_trip() {
    let tab = coarse(Contact::NoSlip);
    let mut buf = Vec::new();
    table_file::write_tables(&tab, &mut buf).unwrap();
    let back = table_file::read_tables(buf.as_slice()).unwrap();
    assert_eq!(*tab, back);
    assert!(table_file::read_tables(&b"membrane-tables 3\n"[..]).is_err());
    // A version-1 file (before the tangential stiffness K) is refused with what to do.
    let err = table_file::read_tables(&b"membrane-tables 1\n"[..]).unwrap_err();
    assert!(err.to_string().contains("regenerate"), "{err}");
}

#[test]
fn binary_table_file_holds_the_same_tables() {
    // The binary form carries the same bits as the text: both read back to the generated
    // tables (PartialEq on every sample and node derivative), for both contact models.
    for contact in [Contact::NoSlip, Contact::Frictionless] {
        let tab = coarse(contact);
        let (mut text, mut bin) = (Vec::new(), Vec::new());
        table_file::write_tables(&tab, &mut text).unwrap();
        table_file::write_tables_binary(&tab, &mut bin).unwrap();
        assert_eq!(table_file::read_tables_binary(&bin).unwrap(), *tab);
        assert_eq!(table_file::read_tables(text.as_slice()).unwrap(), *tab);
        assert!(
            bin.len() * 2 < text.len(),
            "{} vs {} bytes",
            bin.len(),
            text.len()
        );
        // Truncated, extended or foreign bytes are refused, never misread.
        assert!(table_file::read_tables_binary(&bin[..bin.len() - 1]).is_err());
        let mut longer = bin.clone();
        longer.push(0);
        assert!(table_file::read_tables_binary(&longer).is_err());
        assert!(table_file::read_tables_binary(&text).is_err());
        assert!(table_file::read_tables_binary(&bin[..30]).is_err());
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs --release: generates the full tables"
)]
fn tables_agree_with_direct_solves() {
    // Issue acceptance item: interpolated tables vs direct shooting solves of the closed system,
    // max relative error <= 1e-4 for F and P over the working range (gap 5-15 mm, F up to ~40 N).
    let mut worst: f64 = 0.0;
    for contact in [Contact::NoSlip, Contact::Frictionless] {
        for prm in [
            ActuatorParams::side_optimal(),
            ActuatorParams::back_optimal(),
        ] {
            let act = Actuator::physical(prm.clone(), full(contact)).unwrap();
            // Working range: gaps 5-15 mm, forces 3-40 N (u found by bisection on the table).
            for &gap in &[5.5e-3, 9.3e-3, 12.1e-3, 14.7e-3] {
                for &force in &[3.0, 15.0, 40.0] {
                    let Ok((u, st)) = design::preload_state(&act, gap, force) else {
                        println!(
                            "{contact:?} R {} gap {gap}: {force} N not reachable",
                            prm.radius
                        );
                        continue;
                    };
                    let x = st.compression;
                    let d = direct::closed_state(&prm, contact, u, x, 0.01).unwrap();
                    let ep = (st.pressure / d.pressure - 1.0).abs();
                    let ef = (st.force / d.force - 1.0).abs();
                    println!(
                        "{contact:?} R {:.1} mm u {u:.4} gap {:.1} mm: P {:.2} Pa F {:.4} N  rel err P {ep:.1e} F {ef:.1e}",
                        prm.radius * 1e3,
                        gap * 1e3,
                        st.pressure,
                        st.force
                    );
                    worst = worst.max(ep).max(ef);
                }
            }
        }
    }
    println!("worst relative error {worst:.2e}");
    assert!(worst <= 1e-4, "worst relative error {worst:e}");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs --release: generates the full tables"
)]
fn stiffness_at_preload_meets_table_5_4() {
    // Issue acceptance item (Fig. 5-7): Table 5-7 actuators, no-slip physical model (the model
    // of Section 5-4-2), at the nominal preload (15 N side, 21.4 N back) over gaps 5-15 mm:
    // k_side >= 5.9 kN/m and k_back >= 11.4 kN/m.
    let gaps: Vec<f64> = (0..=20).map(|i| 5e-3 + 0.5e-3 * i as f64).collect();
    for (prm, force, k_min, name) in [
        (ActuatorParams::side_optimal(), 15.0, 5.9e3, "side"),
        (ActuatorParams::back_optimal(), 21.4, 11.4e3, "back"),
    ] {
        let act = Actuator::physical(prm, full(Contact::NoSlip)).unwrap();
        let curve = design::stiffness_at_preload(&act, force, &gaps).unwrap();
        for (g, u, k) in &curve {
            println!("{name}: gap {:.1} mm u {u:.3} k {:.0} N/m", g * 1e3, k);
        }
        let k_low = curve.iter().map(|c| c.2).fold(f64::INFINITY, f64::min);
        println!("{name}: minimum k {k_low:.0} N/m (required {k_min:.0})");
        assert!(
            k_low >= k_min,
            "{name}: minimum stiffness {k_low} < {k_min}"
        );
    }
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "needs --release: generates the full tables"
)]
fn optimisation_of_section_5_6() {
    // Section 5-6, Eq. (5-32). Check that can fail: the thesis' optimum (Table 5-7) satisfies
    // the constraints in this model (stiffness_at_preload_meets_table_5_4), so at its thickness
    // h0 = 0.23 mm the smallest feasible radii found here must not exceed 39.3 / 58.4 mm.
    // The full optimum over h0 is printed for the report.
    let tab = full(Contact::NoSlip);
    let make = |p: ActuatorParams| Actuator::physical(p, tab.clone());
    let side = design::Requirement {
        preload: 15.0,
        min_stiffness: 5.9e3,
        max_radius: 40e-3,
    };
    let back = design::Requirement {
        preload: 21.4,
        min_stiffness: 11.4e3,
        max_radius: 60e-3,
    };
    let base = ActuatorParams::side_optimal();
    let s = design::smallest_design(&base, 0.23e-3, &side, &make).expect("side feasible");
    let b = design::smallest_design(&base, 0.23e-3, &back, &make).expect("back feasible");
    println!(
        "h0 0.23 mm: side R {:.2} mm V {:.2} mL k_min {:.0}; back R {:.2} mm V {:.2} mL k_min {:.0}",
        s.radius * 1e3,
        s.piston_volume * 1e6,
        s.min_stiffness,
        b.radius * 1e3,
        b.piston_volume * 1e6,
        b.min_stiffness
    );
    assert!(s.radius <= 39.3e-3 + 1e-5 && b.radius <= 58.4e-3 + 1e-5);
    let hs: Vec<f64> = (0..=14).map(|i| 0.18e-3 + 0.01e-3 * i as f64).collect();
    let (h0, s, b, j) = design::optimise(&base, &side, &back, &hs, &make).expect("feasible");
    println!(
        "optimum: h0 {:.3} mm, R_side {:.2} mm, R_back {:.2} mm, V_side {:.2} mL, V_back {:.2} mL, objective {j:.5} (Table 5-7: 0.23, 39.3, 58.4, 73.1, 144.5; objective {:.5})",
        h0 * 1e3,
        s.radius * 1e3,
        b.radius * 1e3,
        s.piston_volume * 1e6,
        b.piston_volume * 1e6,
        design::objective(0.23e-3, 39.3e-3, 58.4e-3)
    );
    assert!(j <= design::objective(0.23e-3, 39.3e-3, 58.4e-3) + 1e-9);
}

#[test]
fn input_offset_starts_the_membrane_inflated() {
    // Section 5-7-2: with the fitted u_off (Table 5-8) "the membrane starts already slightly
    // inflated": at u = 0 the effective input is u_off > 0. Without offset u = 0 is flat at
    // atmospheric pressure (V = V_atm, Eq. 5-12).
    for contact in [None, Some(Contact::NoSlip)] {
        let make = |p: ActuatorParams| match contact {
            None => Actuator::geometric(p).unwrap(),
            Some(c) => Actuator::physical(p, coarse(c)).unwrap(),
        };
        let fitted = make(ActuatorParams::tested_side_fitted());
        assert!(fitted.free_deflection(0.0).unwrap() > 0.0);
        assert!(fitted.free_pressure(0.0).unwrap() > 0.0);
        let initial = make(ActuatorParams::tested_side_initial());
        assert_eq!(initial.free_deflection(0.0).unwrap(), 0.0);
        assert_eq!(initial.free_pressure(0.0).unwrap(), 0.0);
    }
}

/// Compressions over the whole stroke at inputs from 0.1 to 0.9, for both Table 5-7 sizes.
fn grid(act: &Actuator) -> Vec<(f64, f64)> {
    let mut pts = Vec::new();
    for i in 1..=9 {
        let u = 0.1 * i as f64;
        let Ok(delta) = act.free_deflection(u) else {
            continue;
        };
        for j in 0..=12 {
            pts.push((u, delta * j as f64 / 12.0));
        }
    }
    pts
}

#[test]
fn inflated_membrane_equals_state_bit_for_bit() {
    // Actuator::at_input solves free inflation once; its states must be exactly those of the
    // one-shot Actuator::state (the reference path), values and errors alike.
    for prm in [
        ActuatorParams::side_optimal(),
        ActuatorParams::back_optimal(),
    ] {
        for act in coarse_actuators(&prm) {
            let gas = 0.97 * act.nominal_gas();
            let mut compared = 0;
            for (u, x) in grid(&act) {
                let m = act.at_input(u).unwrap();
                assert_eq!(m.input(), u);
                assert_eq!(m.free_deflection(), act.free_deflection(u).unwrap());
                assert_eq!(m.free_pressure(), act.free_pressure(u).unwrap());
                let one_shot = act.state(u, x);
                assert_eq!(m.state(x), one_shot, "{:?} u {u} x {x}", act.model());
                if let Ok(st) = one_shot {
                    assert_eq!(m.sphere_curvature(), st.sphere_curvature);
                    compared += 1;
                }
                let gap = 0.5 * x;
                assert_eq!(
                    m.state_at_gap(gap),
                    act.state_at_gap(u, gap, act.nominal_gas())
                );
                // A reduced air charge (after venting) goes through the same path.
                let mg = act.at_input_with_gas(u, gas).unwrap();
                assert_eq!(mg.state_at_gap(gap), act.state_at_gap(u, gap, gas));
            }
            assert!(compared >= 30, "{:?}: only {compared} states", act.model());
            // Inputs outside [0, 1] and compressions beyond delta(u) are refused as before.
            assert!(act.at_input(1.5).is_err());
            let m = act.at_input(0.5).unwrap();
            assert!(m.state(-1e-3).is_err());
            assert!(m.state(m.free_deflection() * 1.01).is_err());
        }
    }
}

#[test]
fn closed_system_is_solved_to_round_off() {
    // Every state is a root of Boyle's law, Eq. (5-12): the membrane's pressure (the model's
    // p(eta) in free inflation, the tables' p(D, a) in contact) equals the closed system's
    // P_atm (V_atm / V - 1) at the state's total volume. Newton converges quadratically, so
    // the residual must sit at the round-off of that difference, a few ulps of P_atm
    // (64 eps P_atm = 1.4e-9 Pa), not at the iteration tolerance: a root returned 1e-13 off in
    // a (contact radius / R) misses by G_a 1e-13 ~ 1e-8..1e-7 Pa.
    use membrane::pneumatic::boyle_pressure;
    let bound = 64.0 * f64::EPSILON * P_ATM;
    for prm in [
        ActuatorParams::side_optimal(),
        ActuatorParams::back_optimal(),
    ] {
        for act in coarse_actuators(&prm) {
            let mut worst = 0.0f64;
            for (u, x) in grid(&act) {
                let Ok(st) = act.state(u, x) else { continue };
                let model_pressure = if x == 0.0 || act.model() == membrane::Model::Geometric {
                    // Free inflation: the model's own free-inflation pressure at delta(u).
                    act.free_pressure(u).unwrap()
                } else {
                    st.pressure
                };
                let r = if x == 0.0 || act.model() != membrane::Model::Geometric {
                    model_pressure - boyle_pressure(st.gas_volume, st.total_volume)
                } else {
                    // Geometric contact: P is Boyle's by construction (Eq. 5-17); the root
                    // solved is free inflation, checked at x = 0.
                    0.0
                };
                worst = worst.max(r.abs());
            }
            assert!(
                worst < bound,
                "{:?} R {}: residual {worst:e} Pa (bound {bound:e})",
                act.model(),
                prm.radius
            );
        }
    }
}
