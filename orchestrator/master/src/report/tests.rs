use super::*;

#[test]
fn a_lost_trial_goes_after_the_last_complete_chunk_of_the_journal() {
    // A worker of shard 1/2 runs trials 0 and 2 of a 4-trial scenario, in that order
    // (the shard's share, crate::shard). It finished trial 0 and died while writing the
    // next chunk: the supervisor cuts the half chunk off and records trial 2 as lost.
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("t.csv");
    fs::write(&table, "name,seed,trials,iterations\na,5,4,2\n").unwrap();
    let journals = dir.path().join("j");
    fs::create_dir(&journals).unwrap();
    let file = crate::shard::journal_file(&journals, "a");
    let s = &crate::scenario::load(&table).unwrap()[0];
    let record = |t: u32, cause: &str| {
        let seed = s.trial_seed(u64::from(t));
        let offsets = crate::algorithm::draw_body_offsets(seed, &s.body_offset_sd, s.fractions);
        crate::shard::lost_trial(t, seed, offsets, cause)
    };
    let first = crate::shard::journal_chunk(None, &record(0, "x"), &TrialExtras::default());
    fs::write(&file, format!("{first}{}", &first[..first.len() / 2])).unwrap();
    let opts = RunOptions {
        scenarios: table,
        system: PathBuf::new(),
        only: vec![],
        trials: None,
        threads: 1,
        out: PathBuf::new(),
        loop_settings: LoopSettings::default(),
        progress: false,
        plots: None,
        read_surface: None,
        load: Default::default(),
        shard: Some(crate::shard::Shard { index: 1, count: 2 }),
        journal: Some(journals),
        resume: true,
        cleanup: None,
        breadcrumb: None,
        keep_records: false,
    };
    assert_eq!(
        record_lost_trial(&opts, "the worker process died").unwrap(),
        Some(("a".to_string(), 2))
    );
    let lost = crate::shard::journal_chunk(
        None,
        &record(2, "the worker process died"),
        &TrialExtras::default(),
    );
    assert_eq!(fs::read_to_string(&file).unwrap(), format!("{first}{lost}"));
    // The share is complete: nothing was running.
    assert_eq!(record_lost_trial(&opts, "again").unwrap(), None);
}
