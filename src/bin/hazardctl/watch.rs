//! The watch screen: what an operator reads at a glance, laid out for the
//! terminal it is drawn on. Hazards first (most severe, then newest, with
//! a marker that survives without colour), then one line per component
//! that is not fine and one line naming those that are; every line cut to
//! the width, the whole to the height, so that nothing wraps and the list
//! never scrolls off. Redrawn in place (cursor home, each line cleared to
//! its end, the rest of the screen cleared), so it does not flicker.

use std::collections::BTreeMap;
use std::time::SystemTime;

use hazardd::feed::protocol::ServerMsg;
use hazardd::hazard::{Hazard, HazardState, Level};
use hazardd::health::{ComponentReport, State};

/// The size used when the output is not a terminal (a pipe, a file).
pub const DEFAULT_SIZE: (usize, usize) = (80, 24);

/// Below this width the ID column is left out.
const ID_MIN_WIDTH: usize = 112;

/// What the watch screen shows.
#[derive(Default)]
pub struct Screen {
    /// The active hazards by id.
    pub active: BTreeMap<String, Hazard>,
    /// The latest health report: overall status and components.
    pub health: Option<(String, Vec<ComponentReport>)>,
    /// When each active hazard was last detected (from health).
    pub last_detected: BTreeMap<String, String>,
    /// The last event seq seen (a reconnect resumes after it).
    pub last_seq: Option<u64>,
    /// The connection's state, in words.
    pub connection: String,
    /// Whether the list is live; when not, when it last was (UTC).
    pub live: bool,
    /// When the feed was last heard (UTC).
    pub last_heard: Option<String>,
}

/// How long ago `utc` was at `now`, compactly: 42s, 7m, 3h.
pub fn ago(utc: &str, now: SystemTime) -> String {
    humantime::parse_rfc3339(utc)
        .ok()
        .and_then(|t| now.duration_since(t).ok())
        .map(|d| match d.as_secs() {
            s if s < 120 => format!("{s}s"),
            s if s < 7200 => format!("{}m", s / 60),
            s => format!("{}h", s / 3600),
        })
        .unwrap_or_else(|| "?".into())
}

/// `s` cut to `n` characters, with an ellipsis where it was cut.
fn fit(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        return s.to_string();
    }
    let mut out: String = s.chars().take(n.saturating_sub(1)).collect();
    if n > 0 {
        out.push('…');
    }
    out
}

/// `s` cut or padded to exactly `n` characters.
fn cell(s: &str, n: usize) -> String {
    let s = fit(s, n);
    let pad = n - s.chars().count();
    s + &" ".repeat(pad)
}

fn state_word(s: State) -> String {
    format!("{s:?}").to_lowercase()
}

impl Screen {
    /// Takes one feed message into the screen.
    pub fn apply(&mut self, msg: &ServerMsg) {
        match msg {
            ServerMsg::Hazard { seq, hazard } => {
                self.last_seq = Some(*seq);
                if hazard.state == HazardState::Cleared {
                    self.active.remove(&hazard.id);
                } else {
                    self.active.insert(hazard.id.clone(), hazard.clone());
                }
            }
            ServerMsg::Subscribed { seq, .. } => self.last_seq = Some(*seq),
            ServerMsg::Health {
                status,
                components,
                last_detected,
                ..
            } => {
                self.health = Some((status.clone(), components.clone()));
                self.last_detected = last_detected.clone();
            }
            _ => {}
        }
    }

    /// The active hazards, most severe first, then the newest.
    fn sorted(&self) -> Vec<&Hazard> {
        let mut hs: Vec<&Hazard> = self.active.values().collect();
        hs.sort_by(|a, b| {
            b.level
                .cmp(&a.level)
                .then(b.first_seen.utc.cmp(&a.first_seen.utc))
                .then(a.id.cmp(&b.id))
        });
        hs
    }

    /// The hazard table's header and rows, `width` columns each. AGE:
    /// since the hazard was raised; SEEN: since it was last detected
    /// (health carries it: a steady hazard sends no events).
    pub fn hazard_lines(&self, width: usize, now: SystemTime) -> (String, Vec<(Level, String)>) {
        let with_id = width >= ID_MIN_WIDTH;
        let row = |mark: &str,
                   level: &str,
                   kind: &str,
                   at: &str,
                   value: &str,
                   age: &str,
                   seen: &str,
                   id: &str| {
            let mut s = format!(
                "{} {} {} {} {} {} {}",
                cell(mark, 2),
                cell(level, 8),
                cell(kind, 22),
                cell(at, 14),
                cell(value, 14),
                cell(age, 5),
                cell(seen, 5)
            );
            if with_id {
                s += " ";
                s += id;
            }
            fit(s.trim_end(), width)
        };
        let header = row(
            "",
            "LEVEL",
            "KIND",
            "MAP (x, y) m",
            "VALUE",
            "AGE",
            "SEEN",
            "ID",
        );
        let rows = self
            .sorted()
            .into_iter()
            .map(|h| {
                let mark = match h.level {
                    Level::Critical => "!!",
                    Level::Warning => "!",
                    Level::Info => "",
                };
                let seen = self.last_detected.get(&h.id).unwrap_or(&h.last_seen.utc);
                (
                    h.level,
                    row(
                        mark,
                        &format!("{:?}", h.level).to_lowercase(),
                        h.kind.as_str(),
                        &super::position(h),
                        &super::value(h),
                        &ago(&h.first_seen.utc, now),
                        &ago(seen, now),
                        &h.id,
                    ),
                )
            })
            .collect();
        (header, rows)
    }

    /// The health part: the overall status with the components that are
    /// not fine (one line each, worst first), then one line naming the
    /// fine ones; at most `rows` lines of `width`.
    fn health_lines(&self, width: usize, rows: usize) -> Vec<String> {
        let Some((status, comps)) = &self.health else {
            return Vec::new();
        };
        let fine = |s: State| matches!(s, State::Ok | State::Disabled);
        let mut bad: Vec<&ComponentReport> = comps.iter().filter(|c| !fine(c.state)).collect();
        bad.sort_by_key(|c| match c.state {
            State::Failed => 0,
            State::Lost => 1,
            State::Stalled => 2,
            State::Degraded => 3,
            _ => 4,
        });
        let mut out = vec![fit(
            &format!(
                "health: {status}, {} of {} components fine",
                comps.len() - bad.len(),
                comps.len()
            ),
            width,
        )];
        let room = rows.saturating_sub(2);
        for (k, c) in bad.iter().enumerate() {
            if k + 1 == room && bad.len() > room {
                out.push(fit(&format!("  … {} more not fine", bad.len() - k), width));
                break;
            }
            if k >= room {
                break;
            }
            out.push(fit(
                &format!("  {:<16} {:<8} {}", c.name, state_word(c.state), c.message),
                width,
            ));
        }
        let ok: Vec<&str> = comps
            .iter()
            .filter(|c| c.state == State::Ok)
            .map(|c| c.name.as_str())
            .collect();
        if !ok.is_empty() && out.len() < rows {
            out.push(fit(&format!("  ok: {}", ok.join(", ")), width));
        }
        out.truncate(rows);
        out
    }

    /// The screen as lines, at most `height` of at most `width`
    /// characters; `colour` wraps critical rows in red, warnings in
    /// yellow (escape codes are not counted in the width).
    pub fn lines(&self, width: usize, height: usize, colour: bool, now: SystemTime) -> Vec<String> {
        let width = width.max(20);
        let height = height.max(6);
        let mut out = vec![fit(
            &format!(
                "hazardctl watch — {} — seq {}",
                self.connection,
                self.last_seq.map_or_else(|| "-".into(), |s| s.to_string())
            ),
            width,
        )];
        if !self.live {
            out.push(fit(
                &format!(
                    "*** NOT LIVE: the list below is as of {} ***",
                    self.last_heard.as_deref().unwrap_or("never")
                ),
                width,
            ));
        }
        let (header, rows) = self.hazard_lines(width, now);
        // The health part gets what the hazards leave, at least its
        // status line and the worst component; the hazards come first.
        let health_min = if self.health.is_some() { 3 } else { 0 };
        let room = height.saturating_sub(out.len() + 1 + health_min).max(1);
        out.push(header);
        if rows.is_empty() {
            out.push("(no active hazards)".into());
        }
        let shown = if rows.len() > room {
            room - 1
        } else {
            rows.len()
        };
        for (level, r) in rows.iter().take(shown) {
            out.push(match (colour, level) {
                (true, Level::Critical) => format!("\x1b[1;31m{r}\x1b[0m"),
                (true, Level::Warning) => format!("\x1b[33m{r}\x1b[0m"),
                _ => r.clone(),
            });
        }
        if shown < rows.len() {
            out.push(fit(
                &format!(
                    "… {} more hazard(s) below (a taller terminal shows them)",
                    rows.len() - shown
                ),
                width,
            ));
        }
        if self.health.is_some() && out.len() + 2 <= height {
            out.push(String::new());
            let left = height - out.len();
            out.extend(self.health_lines(width, left));
        }
        out.truncate(height);
        out
    }

    /// The screen drawn in place: cursor home, each line cleared to its
    /// end, then the rest of the screen cleared.
    pub fn frame(&self, width: usize, height: usize, colour: bool) -> String {
        let mut s = String::from("\x1b[H");
        for l in self.lines(width, height, colour, SystemTime::now()) {
            s += &l;
            s += "\x1b[K\r\n";
        }
        s += "\x1b[J";
        s
    }

    /// The list as plain text (no layout limits): `hazardctl active`.
    pub fn table(&self) -> String {
        let (header, rows) = self.hazard_lines(usize::MAX, SystemTime::now());
        let mut s = header + "\n";
        if rows.is_empty() {
            s += "(no active hazards)\n";
        }
        for (_, r) in rows {
            s += &r;
            s += "\n";
        }
        s
    }
}

/// The terminal's size (columns, rows) when stdout is one.
pub fn terminal_size() -> Option<(usize, usize)> {
    let mut ws = libc::winsize {
        ws_row: 0,
        ws_col: 0,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: TIOCGWINSZ writes one winsize into the struct we own; on a
    // descriptor that is not a terminal it fails and leaves it untouched.
    let rc = unsafe { libc::ioctl(libc::STDOUT_FILENO, libc::TIOCGWINSZ, &mut ws) };
    (rc == 0 && ws.ws_col > 0 && ws.ws_row > 0)
        .then_some((usize::from(ws.ws_col), usize::from(ws.ws_row)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hazard(
        id: &str,
        kind: &str,
        level: &str,
        raised: &str,
        value: Option<(f64, &str)>,
    ) -> Hazard {
        let mut v = serde_json::json!({
            "id": id, "kind": kind, "level": level, "state": "raised",
            "first_seen": {"utc": raised}, "last_seen": {"utc": raised},
            "position": [7.99, 3.0, 0.0], "sources": [], "details": {}
        });
        if let Some((x, u)) = value {
            v["value"] = serde_json::json!({"value": x, "unit": u});
        }
        serde_json::from_value(v).unwrap()
    }

    fn component(name: &str, state: &str, message: &str) -> ComponentReport {
        serde_json::from_value(serde_json::json!({
            "name": name, "kind": "task", "state": state, "message": message,
            "rate_hz": 10.0, "items": 0, "drops": 0, "parse_errors": 0, "restarts": 0
        }))
        .unwrap()
    }

    fn demo() -> Screen {
        let mut s = Screen {
            connection: "connected to 127.0.0.1:7700".into(),
            live: true,
            last_seq: Some(1042),
            ..Screen::default()
        };
        let hs = [
            hazard(
                "h1",
                "remote_low_visibility",
                "warning",
                "2026-12-22T10:00:00Z",
                Some((0.6, "smoke_level")),
            ),
            hazard(
                "h2",
                "flashover_warning",
                "critical",
                "2026-12-22T10:00:30Z",
                Some((332.0, "degC")),
            ),
            hazard(
                "h3",
                "high_ambient_temperature",
                "critical",
                "2026-12-22T10:00:50Z",
                Some((91.0, "degC")),
            ),
            hazard(
                "h4",
                "harmful_gas",
                "warning",
                "2026-12-22T10:00:55Z",
                Some((55.0, "ppm")),
            ),
        ];
        for h in hs {
            s.active.insert(h.id.clone(), h);
        }
        let mut comps: Vec<ComponentReport> = (0..14)
            .map(|k| component(&format!("component{k:02}"), "ok", "fine"))
            .collect();
        comps.push(component(
            "radar",
            "lost",
            "no frame for 2.0 s from /dev/serial/by-id/usb-FHR_MPR-if00, the line is open, reconnecting every second",
        ));
        s.health = Some(("degraded".into(), comps));
        s
    }

    fn now() -> SystemTime {
        humantime::parse_rfc3339("2026-12-22T10:01:00Z").unwrap()
    }

    #[test]
    fn the_demo_fits_80_by_24_hazards_first_critical_marked() {
        let lines = demo().lines(80, 24, false, now());
        let screen = lines.join("\n");
        let expected = "\
hazardctl watch — connected to 127.0.0.1:7700 — seq 1042
   LEVEL    KIND                   MAP (x, y) m   VALUE          AGE   SEEN
!! critical high_ambient_temperat… (8.0, 3.0)     91.0 °C        10s   10s
!! critical flashover_warning      (8.0, 3.0)     332.0 °C       30s   30s
!  warning  harmful_gas            (8.0, 3.0)     55.0 ppm       5s    5s
!  warning  remote_low_visibility  (8.0, 3.0)     smoke 0.60     60s   60s

health: degraded, 14 of 15 components fine
  radar            lost     no frame for 2.0 s from /dev/serial/by-id/usb-FHR_M…
  ok: component00, component01, component02, component03, component04, componen…";
        assert_eq!(screen, expected, "\n{screen}");
        assert!(lines.len() <= 24 && lines.iter().all(|l| l.chars().count() <= 80));
    }

    #[test]
    fn many_hazards_keep_the_screen_and_say_how_many_are_below() {
        let mut s = demo();
        for k in 0..40 {
            let h = hazard(
                &format!("x{k:02}"),
                "remote_hotspot",
                "warning",
                "2026-12-22T10:00:00Z",
                None,
            );
            s.active.insert(h.id.clone(), h);
        }
        let lines = s.lines(80, 24, false, now());
        assert_eq!(lines.len(), 24, "{lines:#?}");
        assert!(lines.iter().all(|l| l.chars().count() <= 80));
        // The critical ones are still at the top, the health still shown.
        assert!(lines[2].starts_with("!! critical") && lines[3].starts_with("!! critical"));
        assert!(
            lines.iter().any(|l| l.contains("more hazard(s) below")),
            "{lines:#?}"
        );
        assert!(
            lines.iter().any(|l| l.starts_with("health: degraded")),
            "{lines:#?}"
        );
        // A wide terminal shows the ids.
        assert!(s.lines(160, 60, false, now())[2].ends_with(" h3"));
    }

    #[test]
    fn colour_only_when_asked_and_never_counted_in_the_width() {
        let plain = demo().lines(80, 24, false, now());
        assert!(plain.iter().all(|l| !l.contains('\x1b')));
        let coloured = demo().lines(80, 24, true, now());
        assert!(coloured[2].starts_with("\x1b[1;31m!! critical"));
        assert!(coloured[4].starts_with("\x1b[33m!  warning"));
        let stripped = coloured[2].replace("\x1b[1;31m", "").replace("\x1b[0m", "");
        assert_eq!(stripped, plain[2]);
    }
}
