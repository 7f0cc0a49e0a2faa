use super::*;

#[test]
fn only_what_a_run_cannot_do_without_is_a_required_binding() {
    // fmus/couch/README.md and fmus/xray/README.md make every parameter of a drop-in
    // optional. Required: the body offset (the trial's patient) and, when the scenario
    // asks for noise-free registration, the X-ray's noise parameters.
    let table = "name,seed,trials,iterations,measurement_noise,couch_error\n\
                 a,1,1,1,false,false\nb,1,1,1,true,true\n";
    let all = crate::scenario::parse(table, std::path::Path::new("t.csv")).unwrap();
    let required = |s: &Scenario| -> Vec<String> {
        bindings(s, 1, 0, &[0.0; 6])
            .into_iter()
            .filter(|b| b.required)
            .map(|b| format!("{}.{}", b.component, b.variable))
            .collect()
    };
    let offsets: Vec<String> = AXES
        .iter()
        .map(|a| format!("anatomy.body_offset_{a}"))
        .collect();
    let mut quiet = vec![
        "xray.sigma_rotation".to_string(),
        "xray.sigma_translation".into(),
    ];
    quiet.extend(offsets.clone());
    assert_eq!(required(&all[0]), quiet);
    assert_eq!(required(&all[1]), offsets);
    // couch_error = false asks the couch for sigma_* = 0, optionally.
    let couch: Vec<(String, bool)> = bindings(&all[0], 1, 0, &[0.0; 6])
        .into_iter()
        .filter(|b| b.component == COUCH)
        .map(|b| (b.variable, b.required))
        .collect();
    assert_eq!(
        couch,
        [
            ("seed", false),
            ("sigma_rotation", false),
            ("sigma_translation", false)
        ]
        .map(|(v, r)| (v.to_string(), r))
    );
}

#[test]
fn component_seeds_are_non_negative_and_distinct() {
    // fmi2Integer seeds must be >= 0 for the couch/X-ray (their seed is cast via u32);
    // 31 bits guarantee it. Distinct salts give distinct streams (checked on 1000 seeds).
    for t in 0..1000u64 {
        let a = component_seed(t, COUCH_SALT);
        let b = component_seed(t, XRAY_SALT);
        assert!(a >= 0 && b >= 0);
        assert_ne!(a, b);
    }
}

#[test]
fn body_offsets_have_the_scenario_covariance() {
    // Eq. (7-39): sample SD of 20000 draws within 3 % of the requested SD, zero SD gives 0.
    let sd = [0.0, 0.0, 0.01745, 0.002236, 0.002236, 0.0];
    let n = 20000;
    let draws: Vec<[f64; 6]> = (0..n)
        .flat_map(|t| draw_body_offsets(crate::scenario::trial_seed(7, t), &sd, 1))
        .collect();
    for a in 0..6 {
        let mean = draws.iter().map(|d| d[a]).sum::<f64>() / n as f64;
        let var = draws.iter().map(|d| (d[a] - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        if sd[a] == 0.0 {
            assert_eq!(var, 0.0);
        } else {
            assert!(
                (var.sqrt() / sd[a] - 1.0).abs() < 0.03,
                "axis {a}: {}",
                var.sqrt()
            );
            // Standard error of the mean is sd/sqrt(n) ~ 0.7 % of sd; allow 4 of them.
            assert!(
                mean.abs() < 4.0 * sd[a] / (n as f64).sqrt(),
                "axis {a} mean {mean}"
            );
        }
    }
}

#[test]
fn chacha20_stream_matches_rand_chacha_reference() {
    // rand_chacha 0.3's ChaCha20Rng::from_seed([0; 32]) first u32 outputs are the RFC 7539
    // section 2.3.2-style zero-key block: 0xade0b876, 0x903df1a0 (RFC 7539 A.1 test vector 1,
    // first two words of the keystream, little-endian). An independent check that the
    // generator is ChaCha with 20 rounds, which master.py re-implements.
    let mut rng = ChaCha20Rng::from_seed([0u8; 32]);
    assert_eq!(rng.next_u32(), 0xade0_b876);
    assert_eq!(rng.next_u32(), 0x903d_f1a0);
}
