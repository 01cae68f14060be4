//! docs/ARCHITECTURE.md stays true: every path its module map names
//! exists in the tree, and every top-level module of the daemon and the
//! learner is in the map.

use std::path::Path;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// The first word of each line of the "Crates and modules" block that
/// looks like a path (contains a `/`).
fn mapped_paths(doc: &str) -> Vec<String> {
    let section = doc
        .split("## Crates and modules")
        .nth(1)
        .expect("docs/ARCHITECTURE.md has a \"Crates and modules\" section");
    let block = section
        .split("```")
        .nth(1)
        .expect("the section has a code block");
    block
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|w| w.contains('/'))
        .map(str::to_owned)
        .collect()
}

#[test]
fn every_path_in_the_module_map_exists_and_every_top_level_module_is_mapped() {
    let doc = std::fs::read_to_string(root().join("docs/ARCHITECTURE.md")).unwrap();
    let paths = mapped_paths(&doc);
    assert!(paths.len() >= 30, "{paths:?}");
    let missing: Vec<&String> = paths.iter().filter(|p| !root().join(p).exists()).collect();
    assert!(
        missing.is_empty(),
        "named in docs/ARCHITECTURE.md but not in the tree: {missing:?}"
    );

    // The other way round: a new top-level module must be placed in the
    // map (the daemon's `main`/`lib` and small helpers are not modules of
    // the design).
    let not_design = ["lib.rs", "main.rs", "exact.rs", "files.rs"];
    for dir in ["daemon/src", "clients/learner/src"] {
        for e in std::fs::read_dir(root().join(dir)).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            if not_design.contains(&name.as_str()) {
                continue;
            }
            let path = format!("{dir}/{name}");
            let listed = paths
                .iter()
                .any(|p| p.trim_end_matches('/') == path.trim_end_matches('/'));
            assert!(listed, "{path} is not in docs/ARCHITECTURE.md's module map");
        }
    }
}
