//! The daemon's thermal task against Aravis's fake GigE Vision camera: the
//! camera freezes (SIGSTOP), `sensor_lost` is raised, and the first frame
//! after it resumes clears it at once — not the tracker's timeout, which
//! this test sets to a minute.

mod common;
#[path = "support/real_data.rs"]
mod support;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::{Daemon, Fixtures, wait_hazard};

const T: Duration = Duration::from_secs(20);

/// The fake camera, killed (and resumed first, if stopped) however the
/// test ends.
struct Fake(std::process::Child);

impl Drop for Fake {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test]
async fn a_frozen_camera_is_lost_and_its_first_frame_back_clears_the_hazard() {
    if !support::tool("arv-fake-gv-camera-0.8") {
        return;
    }
    let fake = Fake(
        Command::new("arv-fake-gv-camera-0.8")
            .args(["-i", "127.0.0.1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(500));
    let dir = tempfile::tempdir().unwrap();
    let fx = Fixtures::new(dir.path());
    let cfg = fx
        .config("[thermal]\nenabled = true\nsource = \"gige\"\naddress = \"127.0.0.1:3956\"\ntimeout_ms = 600\n")
        .replace("clear_after_ms = 800", "clear_after_ms = 60000");
    let d = Daemon::start(dir.path(), &cfg);
    let mut c = d.subscriber(None).await;
    let end = tokio::time::Instant::now() + T;
    loop {
        let h = common::component_health(&mut c, "thermal").await;
        if h.items > 3 {
            break;
        }
        assert!(
            tokio::time::Instant::now() < end,
            "no frames from the fake camera: {h:?}; log: {:?}",
            d.log.lock().unwrap()
        );
    }
    let pid = fake.0.id().to_string();
    let kill = |sig: &str| {
        assert!(
            Command::new("kill")
                .args([sig, &pid])
                .status()
                .unwrap()
                .success()
        )
    };
    kill("-STOP");
    let (_, lost) = wait_hazard(&mut c, "sensor_lost", "raised", T).await;
    assert_eq!(lost.details["key"], "thermal");
    tokio::time::sleep(Duration::from_secs(2)).await;
    kill("-CONT");
    let (_, back) = wait_hazard(&mut c, "sensor_lost", "cleared", T).await;
    assert_eq!(back.id, lost.id);
}
