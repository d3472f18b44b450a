//! `hazardd thermal-grab`: configure a thermal camera, save frames as PGM
//! (centi-kelvin) and summarise them.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;
use thermal::client::Camera;
use thermal::{PixelUnit, ThermalFrame};

/// What the command prints.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct GrabSummary {
    /// Frames received (complete or not).
    pub frames: u64,
    /// Frames that missed packets (not saved).
    pub incomplete_frames: u64,
    /// PACKETRESEND requests.
    pub resends: u64,
    /// Statistics of the last complete frame.
    pub min_c: Option<f32>,
    /// Maximum of the last complete frame.
    pub max_c: Option<f32>,
    /// Mean of the last complete frame.
    pub mean_c: Option<f32>,
    /// The camera's model.
    pub camera: String,
    /// IRFormat set on the camera, when it has one.
    pub ir_format: Option<String>,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Rows of FPGA metadata the A655sc appends when Height is 483.
const METADATA_HEIGHT: u32 = 483;

/// Grabs from a GigE Vision camera.
pub async fn grab_gige(
    addr: SocketAddr,
    frames: u64,
    width: u32,
    height: u32,
    rate_hz: Option<f64>,
    out: &Path,
) -> anyhow::Result<GrabSummary> {
    std::fs::create_dir_all(out)?;
    let cam = Camera::open(addr).await?;
    let r = match rate_hz {
        Some(hz) => cam.set_frame_rate_hz(hz).await.map_err(anyhow::Error::from),
        None => Ok(()),
    };
    let r = match r {
        Ok(()) => grab_with(&cam, frames, width, height, out).await,
        Err(e) => Err(e),
    };
    let _ = cam.execute("AcquisitionStop").await;
    cam.close().await?;
    r
}

async fn grab_with(
    cam: &Camera,
    frames: u64,
    width: u32,
    height: u32,
    out: &Path,
) -> anyhow::Result<GrabSummary> {
    cam.set_int("Width", width as i64).await?;
    cam.set_int("Height", height as i64).await?;
    cam.set_enum("PixelFormat", "Mono16").await?;
    // TemperatureLinear10mK where the camera has it (FLIR A6xx); a new
    // IRFormat applies from the next AcquisitionStart.
    let (ir_format, unit) = if cam.genapi.has("IRFormat") {
        cam.set_enum("IRFormat", "TemperatureLinear10mK").await?;
        (
            Some("TemperatureLinear10mK".to_string()),
            PixelUnit::CentiKelvin,
        )
    } else {
        (None, PixelUnit::CentiKelvin)
    };
    let mut stream = cam
        .open_stream(
            1400,
            8 << 20,
            (width * height.max(METADATA_HEIGHT) * 2) as usize,
        )
        .await?;
    cam.execute("AcquisitionStart").await?;
    let mut s = GrabSummary {
        camera: cam.info.model.clone(),
        ir_format,
        ..Default::default()
    };
    let mut timeouts = 0;
    while s.frames < frames {
        let Some(f) = stream.next_frame(Duration::from_secs(2)).await? else {
            timeouts += 1;
            anyhow::ensure!(timeouts < 3, "no frame from the camera for 6 s");
            continue;
        };
        s.frames += 1;
        // Trust the leader's pixel format over the PixelFormat register.
        anyhow::ensure!(
            f.leader.pixel_format == thermal::gvsp::MONO16,
            "the camera streams pixel format {:#010x}, not Mono16",
            f.leader.pixel_format
        );
        if !f.complete {
            s.incomplete_frames += 1;
            continue;
        }
        let h = if f.leader.height == METADATA_HEIGHT {
            480
        } else {
            f.leader.height
        };
        let bytes = &f.data[..(f.leader.width * h * 2) as usize];
        let mut frame = ThermalFrame::from_le_u16(f.leader.width, h, bytes, unit);
        frame.frame_id = f.block_id;
        frame.camera_id = cam.info.serial.clone();
        let path = out.join(format!("frame_{:05}.pgm", s.files.len()));
        frame.write_pgm(&path)?;
        s.files.push(path);
        if let Some((lo, hi, mean)) = frame.stats_c() {
            let r2 = |x: f32| (x * 100.0).round() / 100.0;
            (s.min_c, s.max_c, s.mean_c) = (Some(r2(lo)), Some(r2(hi)), Some(r2(mean)));
        }
    }
    s.resends = stream.resends;
    Ok(s)
}

/// Grabs from a V4L2 Y16 camera (centi-kelvin assumed: a Lepton with TLinear).
#[cfg(feature = "v4l2")]
pub fn grab_v4l2(
    dev: &Path,
    frames: u64,
    width: u32,
    height: u32,
    out: &Path,
) -> anyhow::Result<GrabSummary> {
    std::fs::create_dir_all(out)?;
    let mut cam = thermal::v4l2::V4l2Camera::open(dev, width, height, PixelUnit::CentiKelvin)?;
    let mut s = GrabSummary {
        camera: dev.display().to_string(),
        ..Default::default()
    };
    while s.frames < frames {
        let f = cam.next_frame()?;
        s.frames += 1;
        let path = out.join(format!("frame_{:05}.pgm", s.files.len()));
        f.write_pgm(&path)?;
        s.files.push(path);
        if let Some((lo, hi, mean)) = f.stats_c() {
            (s.min_c, s.max_c, s.mean_c) = (Some(lo), Some(hi), Some(mean));
        }
    }
    Ok(s)
}
