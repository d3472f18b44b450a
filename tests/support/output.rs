//! Checks on what a binary under test printed: one place that shows the
//! child's stderr when it failed, so a failing offline subcommand explains
//! itself in the test log.

#![allow(dead_code)]

use std::process::Output;

/// Assert that the command exited 0 and return its stdout as text.
pub fn stdout(out: &Output) -> &str {
    assert!(
        out.status.success(),
        "{}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    std::str::from_utf8(&out.stdout).expect("stdout is UTF-8")
}

/// Assert success and parse stdout as one JSON document.
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_str(stdout(out)).expect("stdout is one JSON document")
}

/// Assert success and parse stdout as JSON lines.
pub fn json_lines(out: &Output) -> Vec<serde_json::Value> {
    stdout(out)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each stdout line is JSON"))
        .collect()
}
