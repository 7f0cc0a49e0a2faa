use super::*;

#[test]
fn a_slurm_array_task_is_its_shard() {
    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name: &str| {
            vars.iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        }
    }
    // --array=1-3, task 2; and --array=0-2 (Slurm's default numbering), task 0.
    let a = [
        ("SLURM_ARRAY_TASK_ID", "2"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
        ("SLURM_ARRAY_TASK_MAX", "3"),
        ("SLURM_ARRAY_TASK_COUNT", "3"),
    ];
    assert_eq!(Shard::from_slurm(env(&a)), Ok(Shard { index: 2, count: 3 }));
    let b = [
        ("SLURM_ARRAY_TASK_ID", "0"),
        ("SLURM_ARRAY_TASK_MIN", "0"),
        ("SLURM_ARRAY_TASK_MAX", "2"),
        ("SLURM_ARRAY_TASK_COUNT", "3"),
    ];
    assert_eq!(Shard::from_slurm(env(&b)), Ok(Shard { index: 1, count: 3 }));
    // --array=1-5:2 (ids 1, 3, 5): not one shard per id.
    let c = [
        ("SLURM_ARRAY_TASK_ID", "3"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
        ("SLURM_ARRAY_TASK_MAX", "5"),
        ("SLURM_ARRAY_TASK_COUNT", "3"),
    ];
    assert!(Shard::from_slurm(env(&c))
        .unwrap_err()
        .contains("not contiguous"));
    let e = Shard::from_slurm(env(&[])).unwrap_err();
    assert!(e.contains("SLURM_ARRAY_TASK_ID is not set"), "{e}");
}

#[test]
fn shards_deal_every_trial_once() {
    for n in 1..6u32 {
        for trials in [1u32, 5, 7, 100] {
            let mut all: Vec<u32> = (1..=n)
                .flat_map(|k| Shard { index: k, count: n }.trials(trials))
                .collect();
            all.sort_unstable();
            assert_eq!(all, (0..trials).collect::<Vec<_>>(), "{n} shards, {trials}");
        }
    }
    assert_eq!(Shard::parse("2/3").unwrap().trials(8), vec![1, 4, 7]);
    for bad in ["0/3", "4/3", "3", "a/b", "1/0", ""] {
        assert!(Shard::parse(bad).is_err(), "{bad}");
    }
}

fn sample() -> Records {
    // Awkward numbers: signed zero, NaN, infinities, subnormals, a value with 17
    // significant digits, the largest and smallest normal numbers.
    let odd = [
        -0.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        5e-324,
        0.1 + 0.2,
    ];
    let ok = (
        TrialRecord {
            trial: 3,
            seed: u64::MAX,
            body_offsets: vec![odd, [1.0, -2.5, f64::MAX, f64::MIN_POSITIVE, 1e-300, 7.0]],
            iterations: vec![
                IterationRecord {
                    fraction: 0,
                    iteration: 0,
                    rois: vec![
                        RoiRecord {
                            roi: Roi::Body,
                            truth: odd,
                            measured: [0.25; 6],
                            valid: true,
                        },
                        RoiRecord {
                            roi: Roi::Skull,
                            truth: [std::f64::consts::PI; 6],
                            measured: [f64::NAN; 6],
                            valid: false,
                        },
                    ],
                    forces: vec![15.000000000000002, 0.0],
                    loop_iterations: 4,
                    status: Some(-2),
                    stability_margin: Some(-0.0),
                },
                IterationRecord {
                    fraction: 1,
                    iteration: 2,
                    rois: vec![],
                    forces: vec![],
                    loop_iterations: 0,
                    status: None,
                    stability_margin: None,
                },
            ],
            outcome: TrialOutcome::Ok,
        },
        TrialExtras {
            fixation: vec![FixationRecord {
                fraction: 1,
                moment: FixationMoment::LateralBending,
                sense: -1,
                vector: [0.0, 0.0, -0.64],
                skull_base: odd,
                skull_loaded: [1e-17; 6],
                body: [f64::NAN; 6],
                forces: vec![1.0; 8],
                loop_iterations: 9,
            }],
            estimates: vec![EstimateRecord {
                fraction: 0,
                values: vec![1.1, 4.36],
            }],
            failed_fractions: vec![(
                2,
                "anatomy: the equilibrium lies  beyond ".into(),
                Some(Failure {
                    phase: crate::outcome::Phase::Step,
                    component: Some("anatomy".into()),
                    cause: crate::outcome::Cause::HeadOffDevice,
                }),
            )],
            failure: None,
        },
    );
    let failed = (
        TrialRecord {
            trial: 8,
            seed: 0,
            body_offsets: vec![[0.0; 6]],
            iterations: vec![],
            outcome: TrialOutcome::Failed("couch: fmi2DoStep returned fmi2Error:  x".into()),
        },
        TrialExtras {
            failure: Some(Failure {
                phase: crate::outcome::Phase::Initialisation,
                component: Some("couch".into()),
                cause: crate::outcome::Cause::Fmi {
                    model: crate::outcome::ModelKind::Other,
                    status: None,
                },
            }),
            ..TrialExtras::default()
        },
    );
    let reference = Some((
        ReferenceSource::Planned,
        [odd, [2.0; 6], [-1e-9; 6], [0.0; 6]],
    ));
    (reference, vec![ok, failed])
}

/// Bit-for-bit equality (NaN equal to NaN), which PartialEq on the records is not.
fn bits(r: &Records) -> String {
    format!("{r:?}")
        + &r.1
            .iter()
            .flat_map(|(t, e)| {
                let mut v: Vec<f64> = t.body_offsets.concat();
                for it in &t.iterations {
                    v.extend(&it.forces);
                    for roi in &it.rois {
                        v.extend(roi.truth);
                        v.extend(roi.measured);
                    }
                }
                for f in &e.fixation {
                    v.extend(f.vector);
                    v.extend(f.skull_base);
                    v.extend(f.skull_loaded);
                    v.extend(f.body);
                    v.extend(&f.forces);
                }
                v.into_iter().map(|x| format!("{:016x}", x.to_bits()))
            })
            .collect::<String>()
}

fn split(r: &[(TrialRecord, TrialExtras)]) -> (Vec<TrialRecord>, Vec<TrialExtras>) {
    r.iter().cloned().unzip()
}

#[test]
fn records_read_back_bit_for_bit() {
    let r = sample();
    let text = write_records(r.0.as_ref(), &split(&r.1).0, &split(&r.1).1);
    let back = read_records(&text, Path::new("r.txt")).unwrap();
    // NaN's payload is not kept (Rust prints every NaN as "NaN"); the sample's are the
    // standard quiet NaN, which is what parsing gives.
    assert_eq!(bits(&back), bits(&r));
    // And again: the text is a fixed point.
    assert_eq!(
        write_records(back.0.as_ref(), &split(&back.1).0, &split(&back.1).1),
        text
    );
    let none = read_records(&write_records(None, &[], &[]), Path::new("e.txt")).unwrap();
    assert!(none.0.is_none() && none.1.is_empty());
}

/// Every trial of a record file through [`RecordsReader`], one at a time.
fn stream(text: &str, file: &str) -> Result<Records, RecordsError> {
    let mut r = RecordsReader::new(std::io::Cursor::new(text.as_bytes()), Path::new(file))?;
    let mut trials = Vec::new();
    while let Some(t) = r.next_trial()? {
        trials.push(t);
    }
    Ok((r.reference, trials))
}

#[test]
fn a_record_file_read_a_trial_at_a_time_is_the_file_read_whole() {
    let r = sample();
    let text = write_records(r.0.as_ref(), &split(&r.1).0, &split(&r.1).1);
    // read_records (the whole text at once) is the reference.
    assert_eq!(bits(&stream(&text, "r.txt").unwrap()), bits(&r));
    assert_eq!(
        bits(&stream(&(text.clone() + "\n\n"), "r.txt").unwrap()),
        bits(&r)
    );
    let none = stream(&write_records(None, &[], &[]), "e.txt").unwrap();
    assert!(none.0.is_none() && none.1.is_empty());
    // The same messages, at the same lines.
    let cut: String = text
        .lines()
        .take(text.lines().count() - 1)
        .map(|l| l.to_string() + "\n")
        .collect();
    for bad in [
        cut,
        text.replacen("roi skull 0", "roi skull 2", 1),
        text.replacen("offset -0 NaN", "offset -0 x", 1),
        text.replacen("outcome failed", "outcome maybe", 1),
    ] {
        let whole = read_records(&bad, Path::new("a/records.txt")).unwrap_err();
        let streamed = stream(&bad, "a/records.txt").unwrap_err();
        assert_eq!(streamed.to_string(), whole.to_string());
    }
}

#[test]
fn a_journal_index_finds_the_last_complete_chunk_of_each_trial() {
    // A fingerprint; trial 8 (no reference yet), trial 3 (with the reference), trial 8
    // again (a resumed worker ran it once more: the last one wins); then half a chunk,
    // cut by a kill.
    let r = sample();
    let (ok, failed) = (&r.1[0], &r.1[1]);
    let mut again = failed.clone();
    again.0.outcome = TrialOutcome::Failed("the second time".into());
    let fingerprint = journal_header("# fmu a: x sha256=1 guid=2\n", "trials=9");
    let chunks = [
        journal_chunk(None, &failed.0, &failed.1),
        journal_chunk(r.0.as_ref(), &ok.0, &ok.1),
        journal_chunk(r.0.as_ref(), &again.0, &again.1),
    ];
    let complete = format!("{fingerprint}{}", chunks.concat());
    let text = format!("{complete}{}", &chunks[1][..chunks[1].len() / 2]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.journal");
    std::fs::write(&path, &text).unwrap();
    let index = JournalIndex::scan(&path).unwrap();
    assert_eq!(index.fingerprint, fingerprint);
    assert_eq!(index.complete_len, complete.len() as u64);
    assert_eq!(index.len, text.len() as u64);
    assert_eq!(index.chunks, 3);
    assert_eq!(index.trials().collect::<Vec<_>>(), vec![3, 8]);
    assert!(index.contains(3) && index.contains(8) && !index.contains(0));
    let mut file = None;
    let three = index.read(&path, &mut file, 3).unwrap().unwrap();
    let eight = index.read(&path, &mut file, 8).unwrap().unwrap();
    assert_eq!(
        bits(&(r.0, vec![three, eight])),
        bits(&(r.0, vec![ok.clone(), again]))
    );
    assert!(index.read(&path, &mut file, 0).unwrap().is_none());
    assert_eq!(
        format!("{:?}", index.reference(&path).unwrap()),
        format!("{:?}", r.0)
    );
    // A fingerprint alone: nothing complete beyond it.
    std::fs::write(&path, format!("{fingerprint}trial 1")).unwrap();
    let index = JournalIndex::scan(&path).unwrap();
    assert_eq!(index.complete_len, fingerprint.len() as u64);
    assert_eq!(index.trials().count(), 0);
    // A damaged chunk is named by its line when it is read.
    let bad = complete.replacen("roi skull 0", "roi skull 2", 1);
    std::fs::write(&path, &bad).unwrap();
    let index = JournalIndex::scan(&path).unwrap();
    let e = index.read(&path, &mut None, 3).unwrap_err().to_string();
    let line = bad
        .lines()
        .position(|l| l.starts_with("roi skull 2"))
        .unwrap()
        + 1;
    assert!(
        e.contains(&format!("a.journal:{line}: `2` is not 0 or 1")),
        "{e}"
    );
}

#[test]
fn a_damaged_record_file_is_reported_by_line() {
    let r = sample();
    let text = write_records(r.0.as_ref(), &split(&r.1).0, &split(&r.1).1);
    // Cut inside the second trial: its outcome line is missing.
    let cut: String = text
        .lines()
        .take(text.lines().count() - 1)
        .map(|l| l.to_string() + "\n")
        .collect();
    let e = read_records(&cut, Path::new("a/records.txt")).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!(
            "a/records.txt:{}: the file ends where a `outcome` line was expected",
            text.lines().count()
        )
    );
    let bad = text.replacen("roi skull 0", "roi skull 2", 1);
    let e = read_records(&bad, Path::new("b.txt")).unwrap_err();
    assert!(
        e.to_string().starts_with("b.txt:7: `2` is not 0 or 1"),
        "{e}"
    );
    let bad = text.replacen("offset -0 NaN", "offset -0 x", 1);
    let e = read_records(&bad, Path::new("c.txt")).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("c.txt:3: `x` is not a valid number"),
        "{e}"
    );
}
