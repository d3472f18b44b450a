//! Memory stays bounded: the demo (every sensor simulated, the whole
//! pipeline, the hub and the feed) runs for a minute after warm-up and the
//! daemon's resident set grows by less than 5 MB. Before the simulated
//! LiDAR's ground truth was bounded it grew about 4 MB/s.
//!
//! Growth is that of the median: the median RSS over the last 20 s against
//! the median over the first 20 s. Thermal frames in flight (1.2 MB each)
//! and glibc's dynamic mmap threshold move RSS by up to 20 MB from one
//! sample to the next, with no trend over minutes: once a large block has
//! been freed, glibc serves the next ones from the heap and gives the heap
//! back only now and then. The daemon under test therefore runs with a
//! fixed mmap threshold, so that a freed frame goes back to the system and
//! RSS measures live memory (band about 4 MB, with rare dips when several
//! frames are freed at once). The floor (the lowest sample) was the first
//! statistic tried; a single dip in the first window made it fail on
//! churn, so the median is used: a leak moves it, a dip does not.
//!
//! `scripts/soak.sh` runs the same configuration for an hour on the release
//! binary and prints RSS and CPU every 30 s.

mod common;

use std::time::{Duration, Instant};

use common::{Daemon, component_health, demo_config};

/// VmRSS of `pid` in kB, from /proc/PID/status.
fn rss_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no VmRSS in /proc/{pid}/status"))
}

const WARM_UP: Duration = Duration::from_secs(20);
const WATCH: Duration = Duration::from_secs(60);
const BUDGET_KB: u64 = 5 * 1024;
/// How long the first and last medians are taken over.
const EDGE: Duration = Duration::from_secs(20);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_demo_runs_a_minute_after_warm_up_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    let scenario =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenarios/fire-demo.toml");
    let d = Daemon::start_with_env(
        dir.path(),
        &demo_config(dir.path(), &scenario),
        &[
            ("MALLOC_MMAP_THRESHOLD_", "131072"),
            ("MALLOC_TRIM_THRESHOLD_", "131072"),
        ],
    );
    let pid = d.child.id();
    tokio::time::sleep(WARM_UP).await;
    let packets_before = component_health(&mut d.subscriber(None).await, "lidar")
        .await
        .items;
    let start = Instant::now();
    let mut samples = Vec::new();
    while start.elapsed() < WATCH {
        samples.push((start.elapsed(), rss_kb(pid)));
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
    let median = |from: Duration, to: Duration| {
        let mut window: Vec<u64> = samples
            .iter()
            .filter(|(t, _)| *t >= from && *t < to)
            .map(|s| s.1)
            .collect();
        window.sort_unstable();
        window[window.len() / 2]
    };
    let base = median(Duration::ZERO, EDGE);
    let last = median(WATCH - EDGE, WATCH);
    // A fresh client: one left unread for a minute is a slow consumer.
    let lidar = component_health(&mut d.subscriber(None).await, "lidar").await;
    // The sensors really streamed the whole minute (754 packets/s in real
    // time; a debug build on two cores keeps at least a third of that).
    assert!(
        lidar.items - packets_before > 15_000,
        "the simulated LiDAR stalled: {} packets in {WATCH:?}",
        lidar.items - packets_before
    );
    let growth = last as i64 - base as i64;
    eprintln!(
        "median RSS after warm-up {base} kB, {WATCH:?} later {last} kB ({growth:+} kB); samples {samples:?}"
    );
    assert!(
        growth < BUDGET_KB as i64,
        "RSS grew {growth} kB in {WATCH:?} (median {base} kB → {last} kB): {samples:?}"
    );
}
