//! The unit file passes `systemd-analyze verify` and rates OK or better in
//! `systemd-analyze security --offline=true`.

#[path = "support/real_data.rs"]
mod support;

use std::process::Command;

fn unit_with_built_binary(dir: &std::path::Path) -> std::path::PathBuf {
    let unit = std::fs::read_to_string("systemd/hazardd.service").unwrap();
    // verify checks that ExecStart exists; point it at the binary under test.
    let unit = unit.replace("/usr/bin/hazardd", env!("CARGO_BIN_EXE_hazardd"));
    let path = dir.join("hazardd.service");
    std::fs::write(&path, unit).unwrap();
    path
}

#[test]
fn unit_verifies_and_is_hardened() {
    if !support::tool("systemd-analyze") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let unit = unit_with_built_binary(dir.path());
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stderr.trim().is_empty(),
        "verify: {stderr}"
    );
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=true"])
        .arg(&unit)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let verdict = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or_else(|| panic!("no verdict in: {text}"));
    assert!(
        ["PERFECT", "SAFE", "OK"]
            .iter()
            .any(|v| verdict.contains(v)),
        "{verdict}"
    );
    eprintln!("{verdict}");
}

#[test]
fn unit_has_the_required_directives() {
    let unit = std::fs::read_to_string("systemd/hazardd.service").unwrap();
    for d in [
        "Type=notify",
        "WatchdogSec=",
        "ExecReload=/bin/kill -HUP $MAINPID",
        "Restart=on-failure",
        "User=hazardd",
        "StateDirectory=hazardd",
        "ConfigurationDirectory=hazardd",
        "ProtectSystem=strict",
        "ProtectHome=yes",
        "PrivateTmp=yes",
        "NoNewPrivileges=yes",
        "RestrictAddressFamilies=",
        "SystemCallFilter=",
        "DeviceAllow=char-ttyUSB",
        "DeviceAllow=char-video4linux",
        "CapabilityBoundingSet=\n",
    ] {
        assert!(unit.contains(d), "missing {d:?}");
    }
}

/// `scripts/install.sh` into a staging directory puts every file where the
/// unit expects it; the installed daemon accepts the installed config.
#[test]
fn the_install_script_stages_binaries_unit_config_and_docs() {
    let dir = tempfile::tempdir().unwrap();
    let bin_dir = std::path::Path::new(env!("CARGO_BIN_EXE_hazardd"))
        .parent()
        .unwrap();
    let out = std::process::Command::new("bash")
        .arg("scripts/install.sh")
        .env("DESTDIR", dir.path())
        .env("SKIP_BUILD", "1")
        .env("BIN_DIR", bin_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let root = dir.path();
    for f in [
        "usr/bin/hazardd",
        "usr/bin/hazardctl",
        "etc/systemd/system/hazardd.service",
        "etc/hazardd/hazardd.toml",
        "usr/share/doc/hazardd/README.md",
        "usr/share/doc/hazardd/docs/protocol.md",
    ] {
        assert!(root.join(f).is_file(), "{f} not installed");
    }
    let unit = std::fs::read_to_string(root.join("etc/systemd/system/hazardd.service")).unwrap();
    assert!(unit.contains("ExecStart=/usr/bin/hazardd run --config /etc/hazardd/hazardd.toml"));
    assert!(unit.contains("Documentation=file:///usr/share/doc/hazardd/README.md"));
    let check = std::process::Command::new(root.join("usr/bin/hazardd"))
        .arg("check-config")
        .arg(root.join("etc/hazardd/hazardd.toml"))
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    // A second run keeps the integrator's edited config.
    std::fs::write(root.join("etc/hazardd/hazardd.toml"), "# mine\n").unwrap();
    let again = std::process::Command::new("bash")
        .arg("scripts/install.sh")
        .env("DESTDIR", root)
        .env("SKIP_BUILD", "1")
        .env("BIN_DIR", bin_dir)
        .output()
        .unwrap();
    assert!(again.status.success());
    assert_eq!(
        std::fs::read_to_string(root.join("etc/hazardd/hazardd.toml")).unwrap(),
        "# mine\n"
    );
}
