//! The master knows no physics: no crate of a model of the device is among its dependencies,
//! direct or indirect, as the workspace's Cargo.lock resolves them.

use std::collections::{BTreeMap, BTreeSet};

/// The physics crates of the workspace (fmus/<name>), and their FMU faces.
const PHYSICS: [&str; 6] = [
    "couch",
    "xray",
    "membrane",
    "anatomy",
    "controller",
    "patient",
];

/// Package name -> the names of its dependencies, from Cargo.lock's `[[package]]` entries.
fn lock_graph() -> BTreeMap<String, Vec<String>> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../Cargo.lock");
    let text = std::fs::read_to_string(path).expect("the workspace's Cargo.lock");
    let mut graph = BTreeMap::new();
    for block in text.split("[[package]]").skip(1) {
        let name = block
            .lines()
            .find_map(|l| l.strip_prefix("name = "))
            .expect("a package has a name")
            .trim_matches('"')
            .to_string();
        let deps = match block.split_once("dependencies = [") {
            Some((_, rest)) => rest
                .split(']')
                .next()
                .unwrap()
                .lines()
                .map(|l| l.trim().trim_end_matches(',').trim_matches('"'))
                .filter(|l| !l.is_empty())
                // "name version" when several versions are locked.
                .map(|l| l.split(' ').next().unwrap().to_string())
                .collect(),
            None => Vec::new(),
        };
        graph.insert(name, deps);
    }
    graph
}

#[test]
fn the_master_links_no_physics_crate() {
    let graph = lock_graph();
    let mut seen = BTreeSet::new();
    let mut todo = vec!["master".to_string()];
    while let Some(p) = todo.pop() {
        if seen.insert(p.clone()) {
            todo.extend(graph.get(&p).into_iter().flatten().cloned());
        }
    }
    assert!(
        seen.contains("fmi-import") && seen.contains("ssp"),
        "{seen:?}"
    );
    let physics: Vec<&String> = seen
        .iter()
        .filter(|p| {
            PHYSICS
                .iter()
                .any(|x| p.as_str() == *x || p.starts_with(&format!("{x}-")))
        })
        .collect();
    assert!(physics.is_empty(), "the master depends on {physics:?}");
    // The crates a model needs and the master does not: a numerics or plotting crate in
    // the master's tree would say a model had crept in.
    for other in ["nalgebra", "clarabel", "plotters", "ode_solvers"] {
        assert!(!seen.contains(other), "the master depends on {other}");
    }
}

#[test]
fn the_lock_graph_sees_a_physics_dependency_where_there_is_one() {
    // The same walk from `cradle` (which runs the monolithic comparison) finds the physics.
    let graph = lock_graph();
    let deps = &graph["cradle"];
    assert!(
        deps.iter().any(|d| d == "patient") && deps.iter().any(|d| d == "master"),
        "{deps:?}"
    );
}
