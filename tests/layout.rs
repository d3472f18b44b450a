//! The daemon's layering, checked on its source: the tasks and the
//! wiring reach the simulator only through its sources
//! (`src/sim/source.rs`), so the simulator's models can change, or the
//! tasks run on a robot, without one knowing the other.

use std::path::{Path, PathBuf};

/// Every `.rs` file under `dir` (or `dir` itself if it is one).
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    if dir.extension().is_some_and(|e| e == "rs") {
        out.push(dir.to_path_buf());
        return;
    }
    let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    for e in entries {
        let p = e.expect("a directory entry").path();
        if p.is_dir() || p.extension().is_some_and(|e| e == "rs") {
            sources(&p, out);
        }
    }
}

/// The lines of `text` that name a path into the simulator other than
/// its sources (comments aside).
fn into_sim(text: &str) -> Vec<(usize, String)> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with("//"))
        .filter(|(_, l)| {
            l.match_indices("sim::")
                .any(|(i, _)| !l[i + "sim::".len()..].starts_with("source"))
        })
        .map(|(n, l)| (n + 1, l.trim().to_string()))
        .collect()
}

#[test]
fn the_tasks_reach_the_simulator_only_through_its_sources() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for part in [
        "src/tasks",
        "src/monitors",
        "src/feed",
        "src/daemon.rs",
        "src/supervisor.rs",
        "src/hub.rs",
    ] {
        sources(&root.join(part), &mut files);
    }
    assert!(files.len() > 10, "found only {files:?}");
    let found: Vec<String> = files
        .iter()
        .flat_map(|f| {
            let text = std::fs::read_to_string(f).expect("a source file");
            into_sim(&text)
                .into_iter()
                .map(move |(n, l)| format!("{}:{n}: {l}", f.display()))
        })
        .collect();
    assert!(
        found.is_empty(),
        "reaches into src/sim past sim::source:\n{}",
        found.join("\n")
    );
}

/// The check itself: it sees a path into the simulator's models, and
/// lets the sources' through.
#[test]
fn a_path_past_the_sources_is_seen() {
    let text = "use crate::sim::source::Scenario;\n\
                // crate::sim::sensors in a comment\n\
                let s = crate::sim::sensors::pose_at(&s, t);\n";
    let found = into_sim(text);
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0].0, 3);
}
