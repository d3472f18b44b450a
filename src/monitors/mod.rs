//! Low-level monitors (deliverable section 3.1): internal health,
//! Wi-Fi (the "communication monitor"), ambient temperature and gas.
//!
//! Each monitor is a supervised task that samples a configurable source,
//! applies thresholds with hysteresis and sends detections to the hub while
//! the condition holds. Sources are paths so that tests point them at
//! fixture files.

pub mod parse;
mod plausible;

pub use plausible::Plausible;

use std::path::Path;
use std::time::Duration;

use crate::hazard::{Detection, HazardKind, Hysteresis, Level, LevelBands};
use crate::health::State;
use crate::supervisor::TaskCtx;

/// Reads a small file without blocking the runtime. No timeout on purpose:
/// a sysfs read that hangs is a wedged driver, and the supervisor's stall
/// detection (and with it the systemd watchdog) is the right response.
async fn read(path: &Path) -> std::io::Result<String> {
    tokio::fs::read_to_string(path).await
}

/// Reads, but gives up at shutdown.
async fn read_or_shutdown(ctx: &TaskCtx, path: &Path) -> Option<std::io::Result<String>> {
    tokio::select! {
        r = read(path) => Some(r),
        _ = ctx.shutdown.cancelled() => None,
    }
}

/// Internal hazards: CPU temperature, memory, free disk; load in health.
pub async fn internal(ctx: TaskCtx) -> anyhow::Result<()> {
    let mut cpu = LevelBands::default();
    let mut mem = Hysteresis::new();
    let mut disk = Hysteresis::new();
    loop {
        let cfg = ctx.config();
        let m = cfg.monitors.internal.clone();
        if !m.enabled {
            if !ctx.wait_enabled(|c| c.monitors.internal.enabled).await {
                return Ok(());
            }
            continue;
        }
        let mut problems = Vec::new();
        let cpu_temp = match cpu_temperature(&ctx, &m.thermal_dir).await {
            Some(t) => t,
            None => return Ok(()),
        };
        let Some(load) = read_or_shutdown(&ctx, &m.loadavg_path).await else {
            return Ok(());
        };
        let load1 = load.ok().and_then(|t| parse::parse_loadavg(&t));
        let Some(meminfo) = read_or_shutdown(&ctx, &m.meminfo_path).await else {
            return Ok(());
        };
        let mem_mib = meminfo
            .ok()
            .and_then(|t| parse::parse_mem_available_mib(&t));
        let disk_mib = free_disk_mib(&cfg.daemon.state_dir);
        {
            let mut s = ctx.hub.system.lock().unwrap_or_else(|p| p.into_inner());
            s.cpu_temp_c = cpu_temp;
            s.load1 = load1;
            s.mem_available_mib = mem_mib.map(round1);
            s.disk_free_mib = disk_mib.map(round1);
        }
        let pos = ctx.hub.position();
        if let Some(t) = cpu_temp
            && let Some(level) = cpu.high(t, m.cpu_warning_c, m.cpu_critical_c, m.cpu_margin_c)
        {
            ctx.hub.detect(
                Detection::new(HazardKind::CpuOverheat, "cpu", level)
                    .with_value(t, "degC")
                    .with_source("thermal_zone")
                    .with_detail("threshold_c", m.cpu_warning_c)
                    .at(pos),
            );
        }
        if let Some(mib) = mem_mib
            && mem.low(
                mib,
                m.min_available_memory_mib,
                m.min_available_memory_mib * 0.1,
            )
        {
            ctx.hub.detect(
                Detection::new(HazardKind::MemoryLow, "memory", Level::Warning)
                    .with_value(round1(mib), "MiB")
                    .with_source("meminfo"),
            );
        }
        if let Some(mib) = disk_mib
            && disk.low(mib, m.min_free_disk_mib, m.min_free_disk_mib * 0.1)
        {
            ctx.hub.detect(
                Detection::new(HazardKind::DiskFull, "state_dir", Level::Critical)
                    .with_value(round1(mib), "MiB")
                    .with_source("statvfs")
                    .with_detail("path", cfg.daemon.state_dir.display().to_string()),
            );
        }
        if load1.is_none() {
            problems.push(format!("cannot read {}", m.loadavg_path.display()));
        }
        if mem_mib.is_none() {
            problems.push(format!("cannot read {}", m.meminfo_path.display()));
        }
        if problems.is_empty() {
            // Machines without thermal zones (VMs) cannot report CPU
            // temperature; that is a fact about the machine, not a fault.
            let note = match cpu_temp {
                Some(t) => format!("cpu {t:.1} °C"),
                None => format!("no thermal zone in {}", m.thermal_dir.display()),
            };
            ctx.health.set(State::Ok, note);
        } else {
            ctx.health.set(State::Degraded, problems.join("; "));
        }
        ctx.health.data(1);
        if !ctx.sleep(Duration::from_millis(m.period_ms)).await {
            return Ok(());
        }
    }
}

fn round1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

/// The hottest `thermal_zone*/temp`; outer `None` means shutdown.
async fn cpu_temperature(ctx: &TaskCtx, dir: &Path) -> Option<Option<f64>> {
    let mut hottest: Option<f64> = None;
    let Ok(mut entries) = tokio::fs::read_dir(dir).await else {
        return Some(None);
    };
    while let Ok(Some(e)) = entries.next_entry().await {
        if !e.file_name().to_string_lossy().starts_with("thermal_zone") {
            continue;
        }
        let r = read_or_shutdown(ctx, &e.path().join("temp")).await?;
        if let Some(t) = r.ok().and_then(|t| parse::parse_scaled(&t, 0.001)) {
            hottest = Some(hottest.map_or(t, |h: f64| h.max(t)));
        }
    }
    Some(hottest)
}

/// Free space for unprivileged users on the filesystem holding `path`.
pub(crate) fn free_disk_mib(path: &Path) -> Option<f64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes()).ok()?;
    let mut s = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `c` is a valid NUL-terminated path and `s` is a writable
    // statvfs; the struct is only read after statvfs reports success.
    let rc = unsafe { libc::statvfs(c.as_ptr(), s.as_mut_ptr()) };
    if rc != 0 {
        return None;
    }
    // SAFETY: statvfs returned 0, so it initialised the struct.
    let s = unsafe { s.assume_init() };
    Some(s.f_bavail as f64 * s.f_frsize as f64 / (1024.0 * 1024.0))
}

/// Wi-Fi dead spots from `/proc/net/wireless`, with the robot position.
pub async fn wifi(ctx: TaskCtx) -> anyhow::Result<()> {
    let mut bands = LevelBands::default();
    loop {
        let w = ctx.config().monitors.wifi.clone();
        if !w.enabled {
            if !ctx.wait_enabled(|c| c.monitors.wifi.enabled).await {
                return Ok(());
            }
            continue;
        }
        let Some(text) = read_or_shutdown(&ctx, &w.path).await else {
            return Ok(());
        };
        let pos = ctx.hub.position();
        match text {
            Err(e) => {
                bands.reset();
                ctx.health.set(
                    State::Degraded,
                    format!("cannot read {}: {e}", w.path.display()),
                );
            }
            Ok(text) => match parse::parse_wireless(&text, &w.interface) {
                None => {
                    // The interface is down or gone: no link at all.
                    ctx.health.set(
                        State::Degraded,
                        format!("{} not listed in {}", w.interface, w.path.display()),
                    );
                    ctx.hub.detect(
                        Detection::new(
                            HazardKind::WifiDeadSpot,
                            w.interface.clone(),
                            Level::Critical,
                        )
                        .with_source(w.interface.clone())
                        .with_detail("reason", "interface absent")
                        .at(pos),
                    );
                }
                Some(line) => {
                    if let Ok(mut r) = ctx.hub.latest_readings.lock() {
                        r.wifi_dbm = Some((vlp16::source::now_ns(), line.signal_dbm as f32));
                    }
                    ctx.health.set(
                        State::Ok,
                        format!(
                            "{}: {} dBm, quality {}",
                            w.interface, line.signal_dbm, line.link_quality
                        ),
                    );
                    if let Some(level) =
                        bands.low(line.signal_dbm, w.warning_dbm, w.critical_dbm, w.margin_db)
                    {
                        ctx.hub.detect(
                            Detection::new(HazardKind::WifiDeadSpot, w.interface.clone(), level)
                                .with_value(line.signal_dbm, "dBm")
                                .with_source(w.interface.clone())
                                .with_detail("link_quality", line.link_quality)
                                .with_detail("threshold_dbm", w.warning_dbm)
                                .at(pos),
                        );
                    }
                }
            },
        }
        ctx.health.data(1);
        if !ctx.sleep(Duration::from_millis(w.period_ms)).await {
            return Ok(());
        }
    }
}

/// High ambient temperature from an on-board sensor file.
pub async fn ambient(ctx: TaskCtx) -> anyhow::Result<()> {
    let mut bands = LevelBands::default();
    loop {
        let a = ctx.config().monitors.ambient.clone();
        if !a.enabled {
            if !ctx.wait_enabled(|c| c.monitors.ambient.enabled).await {
                return Ok(());
            }
            continue;
        }
        let Some(text) = read_or_shutdown(&ctx, &a.path).await else {
            return Ok(());
        };
        match text.map(|t| parse::parse_scaled(&t, a.scale)) {
            Ok(Some(t)) => {
                ctx.health.set(State::Ok, format!("{t:.1} °C"));
                if let Some(level) = bands.high(t, a.warning_c, a.critical_c, a.margin_c) {
                    ctx.hub.detect(
                        Detection::new(HazardKind::HighAmbientTemperature, "ambient", level)
                            .with_value(round1(t), "degC")
                            .with_source(a.path.display().to_string())
                            .with_detail("threshold_c", a.warning_c)
                            .at(ctx.hub.position()),
                    );
                }
            }
            Ok(None) => {
                ctx.health.parse_error();
                ctx.health.set(
                    State::Degraded,
                    format!("{} holds no number", a.path.display()),
                );
            }
            Err(e) => ctx.health.set(
                State::Degraded,
                format!("cannot read {}: {e}", a.path.display()),
            ),
        }
        ctx.health.data(1);
        if !ctx.sleep(Duration::from_millis(a.period_ms)).await {
            return Ok(());
        }
    }
}

pub mod gas;
