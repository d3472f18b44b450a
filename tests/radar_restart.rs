//! A restarted radar task frees what its previous run held. The simulated
//! radar borrows its scenario; it once kept it alive with `Box::leak`, one
//! scenario per restart for the daemon's lifetime. Live bytes (counting
//! global allocator; one test in this binary) over twenty runs of the task,
//! each stopped as the supervisor stops it, must not grow by anything like
//! twenty scenarios.

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use counting_alloc::live_bytes;
use hazardd::config::{Config, RadarSource};
use hazardd::health::{ComponentKind, Registry};
use hazardd::hub::Hub;
use hazardd::sim::scenario::Scenario;
use hazardd::supervisor::TaskCtx;
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

#[test]
fn restarting_the_simulated_radar_frees_its_scenario() {
    let path = Path::new("config/scenarios/foggy-workshop.toml")
        .canonicalize()
        .unwrap();
    let before = live_bytes();
    let kept = Scenario::load(&path).unwrap();
    let scenario_bytes = live_bytes() - before;
    drop(kept);
    assert!(scenario_bytes > 500, "a scenario holds {scenario_bytes} B");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let registry = Arc::new(Registry::default());
        let (hub, _rx) = Hub::new(dir.path().into(), 2, 0, 8, 64, registry.clone());
        let mut cfg = Config::default();
        cfg.radar.enabled = true;
        cfg.radar.source = RadarSource::Sim;
        cfg.sim.scenario = path.clone();
        cfg.sim.rate = 20.0;
        let (_tx, cfg_rx) = watch::channel(Arc::new(cfg));
        let health = registry.component("radar", ComponentKind::Sensor);
        let run = || async {
            let ctx = TaskCtx {
                name: "radar".into(),
                shutdown: CancellationToken::new(),
                health: health.clone(),
                hub: hub.clone(),
                cfg: cfg_rx.clone(),
            };
            let stop = ctx.shutdown.clone();
            let task = tokio::spawn(hazardd::tasks::radar::run(ctx));
            tokio::time::sleep(Duration::from_millis(60)).await;
            stop.cancel();
            task.await.unwrap().unwrap();
        };
        // Warm-up: the runtime's, the hub's and the health's first
        // allocations, the first sweep published.
        for _ in 0..3 {
            run().await;
        }
        let start = live_bytes();
        for _ in 0..20 {
            run().await;
        }
        let grown = live_bytes() as i64 - start as i64;
        eprintln!("live bytes grew by {grown} over 20 runs (a scenario: {scenario_bytes} B)");
        assert!(
            grown < 5 * scenario_bytes as i64,
            "20 restarts kept {grown} B: a scenario ({scenario_bytes} B) per run?"
        );
    });
}
