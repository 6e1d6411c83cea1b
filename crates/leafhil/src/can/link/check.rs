//! What a HIL set-up needs of its link ([`Need`]) against what the kernel says it is
//! ([`LinkInfo`]): a [`LinkVerdict`] of findings, each error with the `ip link` command that
//! fixes it. Pure: it reads no socket and runs no command, it only proposes them.

use std::fmt::Write as _;

use serde::Serialize;

use super::{CAN_CTRLMODE_FD, CAN_CTRLMODE_LISTENONLY, CANFD_MTU, CanParams, CanState, LinkInfo};

/// What a HIL set-up needs of its link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Need {
    /// Nominal (arbitration) bitrate [bit/s] the config names.
    pub bitrate: u32,
    /// CAN FD data bitrate [bit/s] the config names, if any.
    pub data_bitrate: Option<u32>,
    /// A bound message is longer than 8 bytes.
    pub fd: bool,
    /// Frames leafhil sends per second, all messages at their periods.
    pub tx_frames_per_s: f64,
    /// The most frames leafhil may send in one cycle (every message due at once).
    pub tx_burst: usize,
}

/// How long a stalled bus (error recovery, a flood of higher-priority frames) the transmit
/// queue must bridge without a drop.
pub const QUEUE_BRIDGE_MS: f64 = 10.0;
/// The data bitrate a fix proposes when the DBC needs CAN FD and the config names none.
pub const DEFAULT_DATA_BITRATE: u32 = 2_000_000;
/// The `restart-ms` a fix proposes: a bus-off controller back after 100 ms.
pub const DEFAULT_RESTART_MS: u32 = 100;

/// How much a finding matters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// Fine, said for the record.
    Ok,
    /// Works, but not as it should (a `run` goes ahead).
    Warning,
    /// A silent dead bus or lost frames: `run` refuses unless forced.
    Error,
}

/// One thing the check found, in words a rig engineer reads.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    /// How much it matters.
    pub severity: Severity,
    /// What was found, with the figures (`txqueuelen 10 bridges 2 ms, 10 ms need 50`).
    pub what: String,
}

/// The verdict on a link: findings, and the `ip` invocations that fix every error and
/// warning that has a fix (each is the argument list after `ip`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkVerdict {
    /// Every finding, in the order the check made them.
    pub findings: Vec<Finding>,
    /// `ip` argument lists that fix the errors and warnings, in the order to run them.
    pub fix: Vec<Vec<String>>,
}

impl LinkVerdict {
    /// Findings of [`Severity::Error`].
    pub fn errors(&self) -> usize {
        self.findings
            .iter()
            .filter(|f| f.severity == Severity::Error)
            .count()
    }
    /// The fix as one shell line.
    pub fn fix_line(&self) -> Option<String> {
        if self.fix.is_empty() {
            return None;
        }
        Some(
            self.fix
                .iter()
                .map(|c| format!("ip {}", c.join(" ")))
                .collect::<Vec<_>>()
                .join(" && "),
        )
    }
}

/// The transmit queue length a link needs: [`QUEUE_BRIDGE_MS`] of leafhil's frames and two
/// cycles' bursts, rounded up to a power of two.
pub fn queue_needed(need: &Need) -> u32 {
    let bridge = (need.tx_frames_per_s * QUEUE_BRIDGE_MS / 1000.0).ceil();
    let frames =
        crate::num::saturating_u32(bridge.max(2.0 * need.tx_burst as f64).clamp(1.0, 65536.0));
    frames.next_power_of_two()
}

/// The arguments of `ip link set IFACE ARGS…`.
fn ip_link_set(iface: &str, args: &[&str]) -> Vec<String> {
    ["link", "set", iface]
        .iter()
        .chain(args)
        .map(|a| a.to_string())
        .collect()
}

/// Compares the link with what the set-up needs: one finding a fact, and the `ip link`
/// commands that fix what can be fixed.
pub fn check(info: &LinkInfo, need: &Need) -> LinkVerdict {
    let mut v = Checking {
        iface: info.name.clone(),
        findings: Vec::new(),
        fix: Vec::new(),
        type_can: Vec::new(),
        bring_up: !info.up,
        queue_len: None,
    };
    v.carrier(info);
    if info.is_virtual() {
        v.virtual_link(info, need);
        return v.done();
    }
    let Some(can) = &info.can else {
        let what = format!(
            "{} is not a CAN interface (link kind {})",
            v.iface,
            info.kind.as_deref().unwrap_or("none")
        );
        v.say(Severity::Error, what);
        return v.done();
    };
    v.bitrate(can, need);
    v.fd(can, need);
    v.listen_only(can);
    v.restart(can);
    v.controller(info, can);
    v.queue(info, need);
    v.fix_commands(info);
    v.done()
}

/// A check under way: what was found, and what `ip link set … type can …` must set (the
/// controller has to be down for it).
struct Checking {
    iface: String,
    findings: Vec<Finding>,
    fix: Vec<Vec<String>>,
    type_can: Vec<String>,
    /// Bring the link up (it is down, or its controller stopped).
    bring_up: bool,
    /// The transmit queue to set, where it is short.
    queue_len: Option<u32>,
}

impl Checking {
    fn say(&mut self, severity: Severity, what: String) {
        self.findings.push(Finding { severity, what });
    }

    fn done(self) -> LinkVerdict {
        LinkVerdict {
            findings: self.findings,
            fix: self.fix,
        }
    }

    /// Up, and with a carrier.
    fn carrier(&mut self, info: &LinkInfo) {
        let iface = self.iface.clone();
        if !info.up {
            self.say(Severity::Error, format!("{iface} is down"));
        } else if !info.lower_up && !info.is_virtual() {
            self.say(
                Severity::Warning,
                format!(
                    "{iface} is up but has no carrier (the controller is not on the bus: \
                     bus-off, stopped, or the adapter lost its USB link)"
                ),
            );
        }
    }

    /// A virtual link: no controller; only its MTU matters (CAN FD), and being up.
    fn virtual_link(&mut self, info: &LinkInfo, need: &Need) {
        let iface = self.iface.clone();
        let kind = info.kind.as_deref().unwrap_or("?");
        self.say(
            Severity::Ok,
            format!(
                "{iface} is a virtual CAN link ({kind}): no bitrate, no controller state, \
                 frames are looped back at once"
            ),
        );
        if need.fd && info.mtu != Some(CANFD_MTU) {
            self.say(
                Severity::Error,
                format!(
                    "the DBC has messages longer than 8 bytes, but {iface} has MTU {} (CAN FD \
                     needs {CANFD_MTU})",
                    info.mtu.map_or("?".into(), |m| m.to_string())
                ),
            );
            // The MTU changes only while the link is down.
            if info.up {
                self.fix.push(ip_link_set(&iface, &["down"]));
            }
            let mtu = CANFD_MTU.to_string();
            self.fix.push(ip_link_set(&iface, &["mtu", &mtu, "up"]));
        } else if self.bring_up {
            self.fix.push(ip_link_set(&iface, &["up"]));
        }
    }

    /// The nominal bitrate and sample point.
    fn bitrate(&mut self, can: &CanParams, need: &Need) {
        let iface = self.iface.clone();
        match can.bittiming {
            Some(bt) if bt.bitrate == need.bitrate => {
                let sp = bt.sample_point_permille as f64 / 10.0;
                self.say(
                    Severity::Ok,
                    format!("bitrate {} bit/s, sample point {sp:.1} %", bt.bitrate),
                );
                if !(75.0..=90.0).contains(&sp) {
                    self.say(
                        Severity::Warning,
                        format!(
                            "sample point {sp:.1} % is outside 75…90 % (CiA 301 recommends \
                             87.5 %): every node should sample alike"
                        ),
                    );
                }
                return;
            }
            Some(bt) if bt.bitrate != 0 => self.say(
                Severity::Error,
                format!(
                    "{iface} runs at {} bit/s but the config says {} bit/s: a dead bus or \
                     error frames",
                    bt.bitrate, need.bitrate
                ),
            ),
            _ => self.say(
                Severity::Error,
                format!(
                    "{iface} has no bitrate set (the config says {})",
                    need.bitrate
                ),
            ),
        }
        self.type_can
            .extend(["bitrate".into(), need.bitrate.to_string()]);
        self.type_can
            .extend(["sample-point".into(), "0.875".into()]);
    }

    /// CAN FD on, at the data bitrate, where the DBC has long messages.
    fn fd(&mut self, can: &CanParams, need: &Need) {
        if !need.fd {
            return;
        }
        let fd_on = can.ctrlmode.is_some_and(|m| m & CAN_CTRLMODE_FD != 0);
        let want = need.data_bitrate.unwrap_or(DEFAULT_DATA_BITRATE);
        let have = can.data_bittiming.map_or(0, |b| b.bitrate);
        if !fd_on || have == 0 || need.data_bitrate.is_some_and(|d| d != have) {
            let what = format!(
                "the DBC has messages longer than 8 bytes: {} needs CAN FD {}",
                self.iface,
                if fd_on {
                    format!("at a data bitrate of {want} bit/s (it has {have})")
                } else {
                    "switched on".into()
                }
            );
            self.say(Severity::Error, what);
            self.type_can.extend([
                "dbitrate".into(),
                want.to_string(),
                "fd".into(),
                "on".into(),
            ]);
        }
    }

    /// Not listen-only.
    fn listen_only(&mut self, can: &CanParams) {
        if can
            .ctrlmode
            .is_some_and(|m| m & CAN_CTRLMODE_LISTENONLY != 0)
        {
            let what = format!(
                "{} is listen-only: nothing leafhil sends reaches the rig",
                self.iface
            );
            self.say(Severity::Error, what);
            self.type_can.extend(["listen-only".into(), "off".into()]);
        }
    }

    /// A bus-off restarts by itself.
    fn restart(&mut self, can: &CanParams) {
        match can.restart_ms {
            Some(0) | None => {
                let what = format!(
                    "{} has restart-ms 0: after a bus-off the controller stays off the bus \
                     for good",
                    self.iface
                );
                self.say(Severity::Error, what);
                self.type_can
                    .extend(["restart-ms".into(), DEFAULT_RESTART_MS.to_string()]);
            }
            Some(ms) => self.say(Severity::Ok, format!("restart-ms {ms}")),
        }
    }

    /// The controller's state and its history since the driver loaded.
    fn controller(&mut self, info: &LinkInfo, can: &CanParams) {
        // A link that is down reports its controller stopped: that is the "down" above.
        let state = if info.up { can.state } else { None };
        match state {
            Some(CanState::ErrorActive) => {
                self.say(Severity::Ok, "controller error-active".into());
            }
            Some(s @ (CanState::ErrorWarning | CanState::ErrorPassive)) => self.say(
                Severity::Warning,
                format!(
                    "controller {} (tx errors {}, rx errors {}): the bus has trouble — \
                     termination (120 Ω at each end), bitrate, wiring",
                    s.name(),
                    can.tx_errors.unwrap_or(0),
                    can.rx_errors.unwrap_or(0)
                ),
            ),
            Some(s) => {
                self.say(
                    Severity::Error,
                    format!("controller {}: not on the bus", s.name()),
                );
                self.bring_up = true;
            }
            None => {}
        }
        if let Some(st) = &can.stats
            && (st.bus_off > 0 || st.error_passive > 0)
        {
            self.say(
                Severity::Ok,
                format!(
                    "since the driver loaded: {} bus-off, {} error-passive, {} restarts, \
                         {} bus errors",
                    st.bus_off, st.error_passive, st.restarts, st.bus_error
                ),
            );
        }
    }

    /// A transmit queue long enough for a cycle's burst and a stalled bus.
    fn queue(&mut self, info: &LinkInfo, need: &Need) {
        let qneed = queue_needed(need);
        match info.txqueuelen {
            Some(q) if q as usize >= need.tx_burst && q >= qneed => {
                self.say(Severity::Ok, format!("txqueuelen {q}"));
            }
            Some(q) => {
                let sev = if (q as usize) < need.tx_burst {
                    Severity::Error
                } else {
                    Severity::Warning
                };
                self.say(
                    sev,
                    format!(
                        "txqueuelen {q} is short: leafhil sends {:.0} frames/s, up to {} in \
                         one cycle; {qneed} bridge {QUEUE_BRIDGE_MS} ms of a stalled bus \
                         without a drop",
                        need.tx_frames_per_s, need.tx_burst
                    ),
                );
                self.queue_len = Some(qneed);
            }
            None => {}
        }
    }

    /// The `ip link` commands for what was found: one `type can` set (the link down first),
    /// or the queue and bringing it up.
    fn fix_commands(&mut self, info: &LinkInfo) {
        let iface = self.iface.clone();
        if !self.type_can.is_empty() {
            if info.up {
                self.fix.push(ip_link_set(&iface, &["down"]));
            }
            let mut c = ip_link_set(&iface, &["up"]);
            if let Some(q) = self.queue_len {
                c.extend(["txqueuelen".into(), q.to_string()]);
            }
            c.extend(["type".into(), "can".into()]);
            c.append(&mut self.type_can);
            self.fix.push(c);
        } else if self.bring_up || self.queue_len.is_some() {
            let mut c = ip_link_set(&iface, &[]);
            if let Some(q) = self.queue_len {
                c.extend(["txqueuelen".into(), q.to_string()]);
            }
            if self.bring_up {
                if info.up {
                    // Stopped or bus-off with restart-ms 0: down and up restarts the
                    // controller.
                    self.fix.push(ip_link_set(&iface, &["down"]));
                }
                c.push("up".into());
            }
            self.fix.push(c);
        }
    }
}

/// The verdict as the text `leafhil link check` prints.
pub fn describe(info: &LinkInfo, v: &LinkVerdict) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {}{}, kind {}, mtu {}, txqueuelen {}{}",
        info.name,
        if info.up { "up" } else { "down" },
        if info.up && !info.lower_up && !info.is_virtual() {
            " (no carrier)"
        } else {
            ""
        },
        info.kind.as_deref().unwrap_or("?"),
        info.mtu.map_or("?".into(), |m| m.to_string()),
        info.txqueuelen.map_or("?".into(), |m| m.to_string()),
        info.driver
            .as_deref()
            .map(|d| format!(", driver {d}"))
            .unwrap_or_default(),
    );
    for f in &v.findings {
        let tag = match f.severity {
            Severity::Ok => "ok     ",
            Severity::Warning => "warning",
            Severity::Error => "ERROR  ",
        };
        let _ = writeln!(s, "  {tag} {}", f.what);
    }
    match v.fix_line() {
        Some(l) => {
            let _ = writeln!(s, "fix: {l}");
        }
        None if v.errors() == 0 => {
            let _ = writeln!(s, "link ok");
        }
        None => {}
    }
    s
}
