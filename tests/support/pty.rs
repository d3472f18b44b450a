//! A pseudo-terminal pair standing in for a serial device, shared by the
//! radar tests of the mpr crate and of the daemon.

#![allow(dead_code)]

use std::fs::File;
use std::io::Write;
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::Path;
use std::time::{Duration, Instant};

/// The baud rate the writer paces at.
pub const BAUD: u32 = 921_600;

/// A pty pair: the master is the "device", the slave is reached through a
/// stable symlink, like /dev/serial/by-id/... on the robot.
pub struct Pty {
    /// The device end.
    pub master: File,
    _slave: OwnedFd,
}

impl Pty {
    /// Opens a pair and points `link` at the slave.
    pub fn open(link: &Path) -> Pty {
        let mut master: libc::c_int = -1;
        let mut slave: libc::c_int = -1;
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: openpty writes two fds and a NUL-terminated name into the
        // buffers we pass; termios and winsize may be null.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(rc, 0, "openpty failed");
        // SAFETY: the name buffer was NUL-terminated by openpty.
        let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_string_lossy()
            .to_string();
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(&path, link).unwrap();
        // SAFETY: both fds were just returned by openpty and are owned here.
        unsafe {
            Pty {
                master: File::from_raw_fd(master),
                _slave: OwnedFd::from_raw_fd(slave),
            }
        }
    }

    /// Writes like a UART at `BAUD`, 8N1: 10 bit times per byte.
    pub fn paced_write(&mut self, bytes: &[u8]) {
        let per_byte = Duration::from_secs_f64(10.0 / BAUD as f64);
        let start = Instant::now();
        for (i, chunk) in bytes.chunks(256).enumerate() {
            self.master.write_all(chunk).unwrap();
            let due = start + per_byte * ((i + 1) * 256) as u32;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }
}
