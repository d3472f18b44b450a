//! The offline subcommands on files that are missing, truncated or of the
//! wrong kind: exit 1, and one line on stderr that names the file and says
//! what is wrong, each cause once (an error that prints its cause must not
//! also hand it on as its source, or the chain repeats it).

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `hazardd ARGS`, expects it to fail within seconds (none of these
/// may wait for anything), returns its stderr.
fn fails(args: &[&str]) -> String {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hazardd"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("{args:?} still running after 20 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(1), "{args:?}: {err}");
    err
}

/// `needle` appears exactly once in `text`.
fn once(text: &str, needle: &str) {
    assert_eq!(text.matches(needle).count(), 1, "{needle:?} in {text:?}");
}

#[test]
fn missing_files_are_named_with_the_os_error_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing");
    let m = missing.to_str().unwrap();
    for args in [
        vec!["decode", m, "--out", m],
        vec!["doors", m],
        vec!["hotspots", m, "--threshold", "50", "--tolerance-m", "0.1"],
        // Neither a file nor a device: not waited for.
        vec!["radar-dump", m],
        vec!["replay-udp", m, "--to", "127.0.0.1:9"],
    ] {
        let err = fails(&args);
        once(&err, m);
        once(&err, "No such file or directory");
    }
}

#[test]
fn broken_files_say_what_is_wrong_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();

    // A pcap whose one record claims 4 GB: pcap-file's "Error reading
    // bytes" and its cause, each once.
    let mut pcap = Vec::new();
    for v in [0xa1b2_c3d4u32, 0x0004_0002, 0, 0, 65535, 1] {
        pcap.extend_from_slice(&v.to_le_bytes());
    }
    for v in [0u32, 0, 0xF000_0000, 0xF000_0000] {
        pcap.extend_from_slice(&v.to_le_bytes());
    }
    pcap.extend_from_slice(&[0; 100]);
    std::fs::write(path("huge.pcap"), &pcap).unwrap();
    let err = fails(&["decode", &path("huge.pcap"), "--out", &path("out")]);
    once(&err, "Error reading bytes");
    once(&err, "unexpected end of file");

    // An ASCII PGM is not read, and says so (not PNG's complaint).
    std::fs::write(path("ascii.pgm"), "P2\n2 1\n65535\n1 2\n").unwrap();
    let err = fails(&["doors", &path("ascii.pgm")]);
    assert!(err.contains("netpbm P2 is not read"), "{err}");

    // A PCD whose header claims 10^15 points in four bytes.
    std::fs::write(
        path("absurd.pcd"),
        "FIELDS x y z temperature\nSIZE 4 4 4 4\nTYPE F F F F\nPOINTS 1000000000000000\nDATA binary\n1234",
    )
    .unwrap();
    let err = fails(&[
        "hotspots",
        &path("absurd.pcd"),
        "--threshold",
        "50",
        "--tolerance-m",
        "0.1",
    ]);
    assert!(err.contains("4 bytes for 1000000000000000 points"), "{err}");
}
