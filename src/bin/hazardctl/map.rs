//! `hazardctl map --out DIR`: the daemon's stitched map, written as
//! `hazardd map` writes a simulated one (PGM + YAML, NPY and PNG per layer,
//! `map.json`).

use std::io::Write;
use std::path::Path;
use std::time::Duration;

use hazardd::feed::client::FeedClient;
use hazardd::feed::map_codec::MapAssembler;
use hazardd::feed::protocol::{ClientMsg, ServerMsg};

/// What it prints.
#[derive(serde::Serialize)]
struct Written<'a> {
    out: &'a Path,
    version: u64,
    cell_m: f64,
    origin: [f64; 2],
    width: usize,
    height: usize,
    layers: Vec<String>,
    submaps: usize,
}

/// Asks for the map (again while the daemon has none yet, or says to wait)
/// and writes it into `dir`.
pub async fn run(addr: &str, token: Option<&str>, dir: &Path) -> anyhow::Result<()> {
    let mut c = FeedClient::connect(addr, token).await?;
    c.send(&ClientMsg::GetMap { layers: None }).await?;
    let mut map: Option<(hazardd::pipeline::map::info::MapJson, MapAssembler)> = None;
    let mut got_version = 0;
    while let Some((_, msg)) = c.next().await? {
        match msg {
            ServerMsg::MapInfo {
                version, map: info, ..
            } => {
                got_version = version;
                let empty = info.width == 0 || info.height == 0;
                map = Some((info.clone(), MapAssembler::new(&info, version)));
                if empty {
                    break;
                }
            }
            ServerMsg::MapLayer { .. } => {
                let Some((_, asm)) = map.as_mut() else {
                    anyhow::bail!("map_layer before map_info");
                };
                asm.add_message(&msg)?;
                if asm.complete() {
                    break;
                }
            }
            ServerMsg::Error { code, message } if code == "no_map" || code == "rate_limited" => {
                eprintln!("hazardctl: {message}; asking again in 1 s");
                tokio::time::sleep(Duration::from_secs(1)).await;
                c.send(&ClientMsg::GetMap { layers: None }).await?;
            }
            ServerMsg::Error { code, message } => anyhow::bail!("server error {code}: {message}"),
            _ => {}
        }
    }
    let Some((info, asm)) = map else {
        anyhow::bail!("the server closed the connection before sending the map");
    };
    let st = asm.finish();
    hazardd::offline::map::write_all(&info, &st, dir)?;
    let w = Written {
        out: dir,
        version: got_version,
        cell_m: info.cell_m,
        origin: info.origin,
        width: info.width,
        height: info.height,
        layers: info.layers.iter().map(|l| l.name.clone()).collect(),
        submaps: info.submaps.len(),
    };
    writeln!(std::io::stdout(), "{}", serde_json::to_string(&w)?)?;
    Ok(())
}
