//! The one helper through which tests find the real sensor captures in
//! `../shared/data/real/` (never copied into this repository).
//!
//! `HAZARDD_REAL_DATA` overrides the folder. Where a file is missing the
//! test skips with a visible message, unless `HAZARDD_REQUIRE_REAL_DATA=1`
//! (set by `.ci/run`), in which case it fails.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The repository root: the nearest ancestor of this crate holding
/// `rust-toolchain.toml` (works from the root package and driver crates).
pub fn repo_root() -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        if dir.join("rust-toolchain.toml").exists() {
            return dir;
        }
        if !dir.pop() {
            return PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        }
    }
}

/// The real-data folder.
pub fn real_data_dir() -> PathBuf {
    match std::env::var_os("HAZARDD_REAL_DATA") {
        Some(p) => PathBuf::from(p),
        None => repo_root().join("../shared/data/real"),
    }
}

/// Whether a missing file fails the test instead of skipping it.
pub fn required() -> bool {
    std::env::var("HAZARDD_REQUIRE_REAL_DATA").is_ok_and(|v| v == "1")
}

/// The path of `rel` inside the real-data folder, or `None` (after a
/// visible skip message) when it is absent and not required.
pub fn real_file(rel: &str) -> Option<PathBuf> {
    let p = real_data_dir().join(rel);
    if p.exists() {
        return Some(p);
    }
    if required() {
        panic!(
            "real data file {} is missing and HAZARDD_REQUIRE_REAL_DATA=1",
            p.display()
        );
    }
    eprintln!(
        "SKIPPED: real data file {} not found (set HAZARDD_REAL_DATA)",
        p.display()
    );
    None
}

/// Whether an external tool is on PATH; when required (CI) it must be.
pub fn tool(name: &str) -> bool {
    let found = std::env::var_os("PATH").is_some_and(|paths| {
        std::env::split_paths(&paths).any(|d| Path::new(&d).join(name).is_file())
    });
    if !found {
        if required() {
            panic!("{name} is not installed; .ci/run installs it");
        }
        eprintln!("SKIPPED: {name} is not installed");
    }
    found
}
