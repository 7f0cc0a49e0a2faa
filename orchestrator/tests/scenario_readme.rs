//! `scenarios/README.md` documents exactly the columns the code knows: the table between its
//! markers is `columns_markdown()`, generated from `COLUMNS`; `scenarios/columns.json`, what
//! tests/fmpy/master.py reads, is `columns_json()`. `UPDATE_SCENARIO_README=1` rewrites both.

use std::path::PathBuf;

use master::scenario::{columns_json, columns_markdown, COLUMNS};

const BEGIN: &str = "<!-- columns:begin -->\n";
const END: &str = "<!-- columns:end -->";

fn readme() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/README.md")
}

#[test]
fn readme_lists_exactly_the_known_columns() {
    let path = readme();
    let text = std::fs::read_to_string(&path).unwrap();
    let start = text.find(BEGIN).expect("README has the begin marker") + BEGIN.len();
    let stop = text.find(END).expect("README has the end marker");
    let generated = columns_markdown();
    if std::env::var_os("UPDATE_SCENARIO_README").is_some() {
        let updated = format!("{}{}{}", &text[..start], generated, &text[stop..]);
        std::fs::write(&path, updated).unwrap();
        return;
    }
    let documented = &text[start..stop];
    // The column names in the README's table, in order, against the code's.
    let names: Vec<&str> = documented
        .lines()
        .skip(2)
        .map(|l| l.trim_start_matches("| `").split('`').next().unwrap())
        .collect();
    let known: Vec<&str> = COLUMNS.iter().map(|c| c.name).collect();
    assert_eq!(
        names, known,
        "README columns differ from COLUMNS; run with UPDATE_SCENARIO_README=1"
    );
    assert_eq!(
        documented, generated,
        "README column table is stale; run with UPDATE_SCENARIO_README=1"
    );
}

#[test]
fn columns_json_is_the_table() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/columns.json");
    let generated = columns_json();
    if std::env::var_os("UPDATE_SCENARIO_README").is_some() {
        std::fs::write(&path, &generated).unwrap();
        return;
    }
    let written = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        written == generated,
        "scenarios/columns.json is stale; run with UPDATE_SCENARIO_README=1"
    );
}
