//! The CAN link itself, as the kernel describes it over rtnetlink: up or down, bitrate and
//! sample point, CAN FD data bitrate, controller state and error counters, bus-off count,
//! `restart-ms`, `txqueuelen`, driver — and what a HIL config needs of it.
//!
//! Owns the `RTM_GETLINK` query, the parser of its answer and the comparison with a
//! [`Need`]. The parser is a pure function over the bytes of a netlink datagram, so it is
//! tested against messages laid out as the kernel's CAN driver layer writes them
//! (`drivers/net/can/dev/netlink.c`: `can_fill_info`, `can_fill_xstats`) without hardware.
//! A query is several syscalls: it must never run on the real-time thread (the bus's link
//! watcher and the command line call it).

use std::fmt::Write as _;

use serde::Serialize;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum LinkError {
    #[error("no network interface {iface}")]
    NoSuchDevice { iface: String },
    #[error("netlink query of {iface}: {cause}")]
    Io {
        iface: String,
        cause: std::io::Error,
    },
    #[error("netlink answer for {iface} is malformed: {what}")]
    Malformed { iface: String, what: &'static str },
}

/// `struct can_bittiming` (linux/can/netlink.h).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct BitTiming {
    /// [bit/s]; 0 when the link has not been given one.
    pub bitrate: u32,
    /// Sample point [‰] (the kernel's "tenths of a percent").
    pub sample_point_permille: u32,
    pub tq_ns: u32,
    pub prop_seg: u32,
    pub phase_seg1: u32,
    pub phase_seg2: u32,
    pub sjw: u32,
    pub brp: u32,
}

/// `enum can_state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CanState {
    ErrorActive,
    ErrorWarning,
    ErrorPassive,
    BusOff,
    Stopped,
    Sleeping,
}

impl CanState {
    pub fn from_code(v: u32) -> Option<Self> {
        Some(match v {
            0 => CanState::ErrorActive,
            1 => CanState::ErrorWarning,
            2 => CanState::ErrorPassive,
            3 => CanState::BusOff,
            4 => CanState::Stopped,
            5 => CanState::Sleeping,
            _ => return None,
        })
    }
    /// The code `EMU_DIAG.CAN_STATE` carries: 0 active, 1 warning, 2 passive, 3 bus-off or not
    /// on the bus (stopped, sleeping).
    pub fn diag_code(self) -> u8 {
        match self {
            CanState::ErrorActive => 0,
            CanState::ErrorWarning => 1,
            CanState::ErrorPassive => 2,
            CanState::BusOff | CanState::Stopped | CanState::Sleeping => 3,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            CanState::ErrorActive => "error-active",
            CanState::ErrorWarning => "error-warning",
            CanState::ErrorPassive => "error-passive",
            CanState::BusOff => "bus-off",
            CanState::Stopped => "stopped",
            CanState::Sleeping => "sleeping",
        }
    }
}

/// The state an error frame reports (linux/can/error.h), if it reports one: the `class`
/// bits of its ID and its payload (`data[1]` carries the controller status).
pub fn state_from_error_frame(class: u32, data: &[u8]) -> Option<CanState> {
    const CAN_ERR_CRTL: u32 = 0x004;
    const CAN_ERR_BUSOFF: u32 = 0x040;
    const CAN_ERR_RESTARTED: u32 = 0x100;
    const CRTL_WARNING: u8 = 0x04 | 0x08; // RX_WARNING | TX_WARNING
    const CRTL_PASSIVE: u8 = 0x10 | 0x20; // RX_PASSIVE | TX_PASSIVE
    const CRTL_ACTIVE: u8 = 0x40;
    if class & CAN_ERR_BUSOFF != 0 {
        return Some(CanState::BusOff);
    }
    if class & CAN_ERR_CRTL != 0 {
        let st = data.get(1).copied().unwrap_or(0);
        if st & CRTL_PASSIVE != 0 {
            return Some(CanState::ErrorPassive);
        }
        if st & CRTL_WARNING != 0 {
            return Some(CanState::ErrorWarning);
        }
        if st & CRTL_ACTIVE != 0 {
            return Some(CanState::ErrorActive);
        }
    }
    if class & CAN_ERR_RESTARTED != 0 {
        return Some(CanState::ErrorActive);
    }
    None
}

/// `struct can_device_stats`: counts since the driver was loaded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DeviceStats {
    pub bus_error: u32,
    pub error_warning: u32,
    pub error_passive: u32,
    pub bus_off: u32,
    pub arbitration_lost: u32,
    pub restarts: u32,
}

/// What a real CAN controller's driver reports (`IFLA_INFO_DATA` of kind `can`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct CanParams {
    pub bittiming: Option<BitTiming>,
    pub data_bittiming: Option<BitTiming>,
    /// Controller name from its bit-timing constants (`mcp251x`, `sja1000`, …).
    pub controller: Option<String>,
    pub clock_hz: Option<u32>,
    pub state: Option<CanState>,
    /// `CAN_CTRLMODE_*` flags set.
    pub ctrlmode: Option<u32>,
    /// 0: a bus-off controller stays off until restarted by hand.
    pub restart_ms: Option<u32>,
    pub tx_errors: Option<u16>,
    pub rx_errors: Option<u16>,
    pub stats: Option<DeviceStats>,
}

pub const CAN_CTRLMODE_FD: u32 = 0x20;
pub const CAN_CTRLMODE_LISTENONLY: u32 = 0x02;
/// `CANFD_MTU`: a link that carries CAN FD frames.
pub const CANFD_MTU: u32 = 72;

/// One interface as `RTM_NEWLINK` describes it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct LinkInfo {
    pub name: String,
    pub index: i32,
    /// Administratively up (`IFF_UP`).
    pub up: bool,
    /// Carrier: the driver says the link works (`IFF_LOWER_UP`).
    pub lower_up: bool,
    pub mtu: Option<u32>,
    pub txqueuelen: Option<u32>,
    /// `IFLA_INFO_KIND`: `can` for a real controller, `vcan`, `vxcan`.
    pub kind: Option<String>,
    pub can: Option<CanParams>,
    /// Kernel driver bound to the device (`/sys/class/net/IFACE/device/driver`).
    pub driver: Option<String>,
}

impl LinkInfo {
    /// A software link: no bitrate, no controller, frames looped back at once.
    pub fn is_virtual(&self) -> bool {
        matches!(self.kind.as_deref(), Some("vcan") | Some("vxcan"))
    }
    pub fn state(&self) -> Option<CanState> {
        self.can.as_ref().and_then(|c| c.state)
    }
}

const NLMSG_ERROR: u16 = 2;
const NLMSG_DONE: u16 = 3;
const RTM_NEWLINK: u16 = 16;
const RTM_GETLINK: u16 = 18;
const IFF_UP: u32 = 0x1;
const IFF_LOWER_UP: u32 = 0x1_0000;
const IFLA_IFNAME: u16 = 3;
const IFLA_MTU: u16 = 4;
const IFLA_TXQLEN: u16 = 13;
const IFLA_LINKINFO: u16 = 18;
const IFLA_INFO_KIND: u16 = 1;
const IFLA_INFO_DATA: u16 = 2;
const IFLA_INFO_XSTATS: u16 = 3;
const IFLA_CAN_BITTIMING: u16 = 1;
const IFLA_CAN_BITTIMING_CONST: u16 = 2;
const IFLA_CAN_CLOCK: u16 = 3;
const IFLA_CAN_STATE: u16 = 4;
const IFLA_CAN_CTRLMODE: u16 = 5;
const IFLA_CAN_RESTART_MS: u16 = 6;
const IFLA_CAN_BERR_COUNTER: u16 = 8;
const IFLA_CAN_DATA_BITTIMING: u16 = 9;
/// Attribute type bits; the top two are the nested and byte-order flags.
const NLA_TYPE_MASK: u16 = 0x3FFF;

/// The attributes of a netlink attribute stream, each bounds-checked.
fn attrs(mut b: &[u8]) -> impl Iterator<Item = Result<(u16, &[u8]), &'static str>> {
    std::iter::from_fn(move || {
        if b.len() < 4 {
            return None;
        }
        let len = usize::from(u16::from_ne_bytes([b[0], b[1]]));
        let typ = u16::from_ne_bytes([b[2], b[3]]) & NLA_TYPE_MASK;
        if len < 4 || len > b.len() {
            b = &[];
            return Some(Err("an attribute's length runs past its message"));
        }
        let payload = &b[4..len];
        let step = (len + 3) & !3;
        b = b.get(step..).unwrap_or(&[]);
        Some(Ok((typ, payload)))
    })
}

fn u32_at(b: &[u8], i: usize) -> Option<u32> {
    b.get(4 * i..4 * i + 4)
        .map(|s| u32::from_ne_bytes([s[0], s[1], s[2], s[3]]))
}

fn bittiming(b: &[u8]) -> Option<BitTiming> {
    Some(BitTiming {
        bitrate: u32_at(b, 0)?,
        sample_point_permille: u32_at(b, 1)?,
        tq_ns: u32_at(b, 2)?,
        prop_seg: u32_at(b, 3)?,
        phase_seg1: u32_at(b, 4)?,
        phase_seg2: u32_at(b, 5)?,
        sjw: u32_at(b, 6)?,
        brp: u32_at(b, 7)?,
    })
}

fn c_string(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

fn parse_can(data: &[u8], can: &mut CanParams) -> Result<(), &'static str> {
    for a in attrs(data) {
        let (typ, p) = a?;
        match typ {
            IFLA_CAN_BITTIMING => can.bittiming = bittiming(p),
            IFLA_CAN_DATA_BITTIMING => can.data_bittiming = bittiming(p),
            IFLA_CAN_BITTIMING_CONST => can.controller = Some(c_string(&p[..p.len().min(16)])),
            IFLA_CAN_CLOCK => can.clock_hz = u32_at(p, 0),
            IFLA_CAN_STATE => can.state = u32_at(p, 0).and_then(CanState::from_code),
            // struct can_ctrlmode { mask, flags }
            IFLA_CAN_CTRLMODE => can.ctrlmode = u32_at(p, 1),
            IFLA_CAN_RESTART_MS => can.restart_ms = u32_at(p, 0),
            IFLA_CAN_BERR_COUNTER if p.len() >= 4 => {
                can.tx_errors = Some(u16::from_ne_bytes([p[0], p[1]]));
                can.rx_errors = Some(u16::from_ne_bytes([p[2], p[3]]));
            }
            _ => {}
        }
    }
    Ok(())
}

fn parse_linkinfo(data: &[u8], info: &mut LinkInfo) -> Result<(), &'static str> {
    let mut can = CanParams::default();
    let mut is_can = false;
    for a in attrs(data) {
        let (typ, p) = a?;
        match typ {
            IFLA_INFO_KIND => {
                let k = c_string(p);
                is_can = k == "can";
                info.kind = Some(k);
            }
            IFLA_INFO_DATA => parse_can(p, &mut can)?,
            IFLA_INFO_XSTATS if p.len() >= 24 => {
                can.stats = Some(DeviceStats {
                    bus_error: u32_at(p, 0).unwrap_or(0),
                    error_warning: u32_at(p, 1).unwrap_or(0),
                    error_passive: u32_at(p, 2).unwrap_or(0),
                    bus_off: u32_at(p, 3).unwrap_or(0),
                    arbitration_lost: u32_at(p, 4).unwrap_or(0),
                    restarts: u32_at(p, 5).unwrap_or(0),
                })
            }
            _ => {}
        }
    }
    if is_can {
        info.can = Some(can);
    }
    Ok(())
}

/// Parses one netlink datagram answering `RTM_GETLINK` for `iface`: an `RTM_NEWLINK`
/// message, or an `NLMSG_ERROR` (no such device, no permission).
pub fn parse_answer(iface: &str, buf: &[u8]) -> Result<LinkInfo, LinkError> {
    let bad = |what| LinkError::Malformed {
        iface: iface.to_string(),
        what,
    };
    let mut b = buf;
    while b.len() >= 16 {
        let len = u32_at(b, 0).unwrap_or(0) as usize;
        let typ = u16::from_ne_bytes([b[4], b[5]]);
        if len < 16 || len > b.len() {
            return Err(bad("a message's length runs past the datagram"));
        }
        let body = &b[16..len];
        match typ {
            NLMSG_ERROR => {
                let code = body
                    .get(..4)
                    .map(|s| i32::from_ne_bytes([s[0], s[1], s[2], s[3]]))
                    .ok_or_else(|| bad("an error message without its code"))?;
                if code == 0 {
                    // An acknowledgement, not an answer.
                } else if -code == libc::ENODEV {
                    return Err(LinkError::NoSuchDevice {
                        iface: iface.to_string(),
                    });
                } else {
                    return Err(LinkError::Io {
                        iface: iface.to_string(),
                        cause: std::io::Error::from_raw_os_error(-code),
                    });
                }
            }
            RTM_NEWLINK => {
                // struct ifinfomsg: family u8, pad u8, type u16, index i32, flags u32, change u32
                if body.len() < 16 {
                    return Err(bad("RTM_NEWLINK shorter than its ifinfomsg"));
                }
                let flags = u32_at(body, 2).unwrap_or(0);
                let mut info = LinkInfo {
                    index: i32::from_ne_bytes([body[4], body[5], body[6], body[7]]),
                    up: flags & IFF_UP != 0,
                    lower_up: flags & IFF_LOWER_UP != 0,
                    ..LinkInfo::default()
                };
                for a in attrs(&body[16..]) {
                    let (t, p) = a.map_err(bad)?;
                    match t {
                        IFLA_IFNAME => info.name = c_string(p),
                        IFLA_MTU => info.mtu = u32_at(p, 0),
                        IFLA_TXQLEN => info.txqueuelen = u32_at(p, 0),
                        IFLA_LINKINFO => parse_linkinfo(p, &mut info).map_err(bad)?,
                        _ => {}
                    }
                }
                return Ok(info);
            }
            NLMSG_DONE => break,
            _ => {}
        }
        b = b.get((len + 3) & !3..).unwrap_or(&[]);
    }
    Err(bad("no RTM_NEWLINK in the answer"))
}

/// The `RTM_GETLINK` request for `iface` by name.
pub fn request(iface: &str, seq: u32) -> Vec<u8> {
    let name = iface.as_bytes();
    let attr_len = 4 + name.len() + 1;
    let len = 16 + 16 + ((attr_len + 3) & !3);
    let mut m = Vec::with_capacity(len);
    m.extend_from_slice(&(len as u32).to_ne_bytes());
    m.extend_from_slice(&RTM_GETLINK.to_ne_bytes());
    m.extend_from_slice(&(libc::NLM_F_REQUEST as u16).to_ne_bytes());
    m.extend_from_slice(&seq.to_ne_bytes());
    m.extend_from_slice(&0u32.to_ne_bytes());
    m.extend_from_slice(&[0u8; 16]); // ifinfomsg: AF_UNSPEC, any index
    m.extend_from_slice(&(attr_len as u16).to_ne_bytes());
    m.extend_from_slice(&IFLA_IFNAME.to_ne_bytes());
    m.extend_from_slice(name);
    m.push(0);
    m.resize(len, 0);
    m
}

/// Asks the kernel about `iface`. Blocks for at most a second; not for the real-time thread.
pub fn query(iface: &str) -> Result<LinkInfo, LinkError> {
    let io = |cause| LinkError::Io {
        iface: iface.to_string(),
        cause,
    };
    if iface.is_empty() || iface.len() >= libc::IFNAMSIZ {
        return Err(LinkError::NoSuchDevice {
            iface: iface.to_string(),
        });
    }
    // SAFETY: plain socket syscalls on a descriptor owned by this function and closed on
    // every path through `OwnedFd`; buffers outlive the calls and their lengths are theirs.
    let answer = unsafe {
        use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
        let raw = libc::socket(
            libc::AF_NETLINK,
            libc::SOCK_RAW | libc::SOCK_CLOEXEC,
            libc::NETLINK_ROUTE,
        );
        if raw < 0 {
            return Err(io(std::io::Error::last_os_error()));
        }
        let fd = OwnedFd::from_raw_fd(raw);
        let tv = libc::timeval {
            tv_sec: 1,
            tv_usec: 0,
        };
        libc::setsockopt(
            fd.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVTIMEO,
            (&tv as *const libc::timeval).cast(),
            std::mem::size_of::<libc::timeval>() as libc::socklen_t,
        );
        let mut kernel: libc::sockaddr_nl = std::mem::zeroed();
        kernel.nl_family = libc::AF_NETLINK as libc::sa_family_t;
        let req = request(iface, 1);
        let n = libc::sendto(
            fd.as_raw_fd(),
            req.as_ptr().cast(),
            req.len(),
            0,
            (&kernel as *const libc::sockaddr_nl).cast(),
            std::mem::size_of::<libc::sockaddr_nl>() as libc::socklen_t,
        );
        if n < 0 {
            return Err(io(std::io::Error::last_os_error()));
        }
        let mut buf = vec![0u8; 32 * 1024];
        let n = libc::recv(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len(), 0);
        if n < 0 {
            return Err(io(std::io::Error::last_os_error()));
        }
        buf.truncate(n as usize);
        buf
    };
    let mut info = parse_answer(iface, &answer)?;
    info.driver = std::fs::read_link(format!("/sys/class/net/{iface}/device/driver"))
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
    Ok(info)
}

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

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    pub severity: Severity,
    pub what: String,
}

/// The verdict on a link: findings, and the `ip` invocations that fix every error and
/// warning that has a fix (each is the argument list after `ip`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkVerdict {
    pub findings: Vec<Finding>,
    pub fix: Vec<Vec<String>>,
}

impl LinkVerdict {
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
    let frames = bridge.max(2.0 * need.tx_burst as f64).clamp(1.0, 65536.0) as u32;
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

/// Compares the link with what the set-up needs.
pub fn check(info: &LinkInfo, need: &Need) -> LinkVerdict {
    let mut f = Vec::new();
    let mut say = |severity, what: String| f.push(Finding { severity, what });
    let iface = info.name.clone();
    let mut fix: Vec<Vec<String>> = Vec::new();
    let kind = info.kind.as_deref().unwrap_or("?");
    let mut bring_up = !info.up;
    if !info.up {
        say(Severity::Error, format!("{iface} is down"));
    } else if !info.lower_up && !info.is_virtual() {
        say(
            Severity::Warning,
            format!(
                "{iface} is up but has no carrier (the controller is not on the bus: \
                 bus-off, stopped, or the adapter lost its USB link)"
            ),
        );
    }
    if info.is_virtual() {
        say(
            Severity::Ok,
            format!(
                "{iface} is a virtual CAN link ({kind}): no bitrate, no controller state, \
                 frames are looped back at once"
            ),
        );
        if need.fd && info.mtu != Some(CANFD_MTU) {
            say(
                Severity::Error,
                format!(
                    "the DBC has messages longer than 8 bytes, but {iface} has MTU {} (CAN FD \
                     needs {CANFD_MTU})",
                    info.mtu.map_or("?".into(), |m| m.to_string())
                ),
            );
            // The MTU changes only while the link is down.
            if info.up {
                fix.push(ip_link_set(&iface, &["down"]));
            }
            let mtu = CANFD_MTU.to_string();
            fix.push(ip_link_set(&iface, &["mtu", &mtu, "up"]));
        } else if bring_up {
            fix.push(ip_link_set(&iface, &["up"]));
        }
        return LinkVerdict { findings: f, fix };
    }
    let Some(can) = &info.can else {
        say(
            Severity::Error,
            format!(
                "{iface} is not a CAN interface (link kind {})",
                info.kind.as_deref().unwrap_or("none")
            ),
        );
        return LinkVerdict { findings: f, fix };
    };
    // What `ip link set … type can …` must set; the controller has to be down for it.
    let mut type_can: Vec<String> = Vec::new();
    match can.bittiming {
        Some(bt) if bt.bitrate == need.bitrate => {
            let sp = bt.sample_point_permille as f64 / 10.0;
            say(
                Severity::Ok,
                format!("bitrate {} bit/s, sample point {sp:.1} %", bt.bitrate),
            );
            if !(75.0..=90.0).contains(&sp) {
                say(
                    Severity::Warning,
                    format!(
                        "sample point {sp:.1} % is outside 75…90 % (CiA 301 recommends \
                         87.5 %): every node should sample alike"
                    ),
                );
            }
        }
        Some(bt) if bt.bitrate != 0 => {
            say(
                Severity::Error,
                format!(
                    "{iface} runs at {} bit/s but the config says {} bit/s: a dead bus or \
                     error frames",
                    bt.bitrate, need.bitrate
                ),
            );
            type_can.extend(["bitrate".into(), need.bitrate.to_string()]);
            type_can.extend(["sample-point".into(), "0.875".into()]);
        }
        _ => {
            say(
                Severity::Error,
                format!(
                    "{iface} has no bitrate set (the config says {})",
                    need.bitrate
                ),
            );
            type_can.extend(["bitrate".into(), need.bitrate.to_string()]);
            type_can.extend(["sample-point".into(), "0.875".into()]);
        }
    }
    let fd_on = can.ctrlmode.is_some_and(|m| m & CAN_CTRLMODE_FD != 0);
    if need.fd {
        let want = need.data_bitrate.unwrap_or(DEFAULT_DATA_BITRATE);
        let have = can.data_bittiming.map_or(0, |b| b.bitrate);
        if !fd_on || have == 0 || need.data_bitrate.is_some_and(|d| d != have) {
            say(
                Severity::Error,
                format!(
                    "the DBC has messages longer than 8 bytes: {iface} needs CAN FD {}",
                    if fd_on {
                        format!("at a data bitrate of {want} bit/s (it has {have})")
                    } else {
                        "switched on".into()
                    }
                ),
            );
            type_can.extend([
                "dbitrate".into(),
                want.to_string(),
                "fd".into(),
                "on".into(),
            ]);
        }
    }
    if can
        .ctrlmode
        .is_some_and(|m| m & CAN_CTRLMODE_LISTENONLY != 0)
    {
        say(
            Severity::Error,
            format!("{iface} is listen-only: nothing leafhil sends reaches the rig"),
        );
        type_can.extend(["listen-only".into(), "off".into()]);
    }
    match can.restart_ms {
        Some(0) | None => {
            say(
                Severity::Error,
                format!(
                    "{iface} has restart-ms 0: after a bus-off the controller stays off the \
                     bus for good"
                ),
            );
            type_can.extend(["restart-ms".into(), DEFAULT_RESTART_MS.to_string()]);
        }
        Some(ms) => say(Severity::Ok, format!("restart-ms {ms}")),
    }
    // A link that is down reports its controller stopped: that is the "down" above.
    let state = if info.up { can.state } else { None };
    match state {
        Some(CanState::ErrorActive) => say(Severity::Ok, "controller error-active".into()),
        Some(s @ (CanState::ErrorWarning | CanState::ErrorPassive)) => say(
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
            say(
                Severity::Error,
                format!("controller {}: not on the bus", s.name()),
            );
            bring_up = true;
        }
        None => {}
    }
    if let Some(st) = &can.stats
        && (st.bus_off > 0 || st.error_passive > 0)
    {
        say(
            Severity::Ok,
            format!(
                "since the driver loaded: {} bus-off, {} error-passive, {} restarts, \
                     {} bus errors",
                st.bus_off, st.error_passive, st.restarts, st.bus_error
            ),
        );
    }
    let qneed = queue_needed(need);
    let mut set_queue = false;
    match info.txqueuelen {
        Some(q) if q as usize >= need.tx_burst && q >= qneed => {
            say(Severity::Ok, format!("txqueuelen {q}"))
        }
        Some(q) => {
            let sev = if (q as usize) < need.tx_burst {
                Severity::Error
            } else {
                Severity::Warning
            };
            say(
                sev,
                format!(
                    "txqueuelen {q} is short: leafhil sends {:.0} frames/s, up to {} in one \
                     cycle; {qneed} bridge {QUEUE_BRIDGE_MS} ms of a stalled bus without a \
                     drop",
                    need.tx_frames_per_s, need.tx_burst
                ),
            );
            set_queue = true;
        }
        None => {}
    }
    if !type_can.is_empty() {
        if info.up {
            fix.push(ip_link_set(&iface, &["down"]));
        }
        let mut c = ip_link_set(&iface, &["up"]);
        if set_queue {
            c.extend(["txqueuelen".into(), qneed.to_string()]);
        }
        c.extend(["type".into(), "can".into()]);
        c.extend(type_can);
        fix.push(c);
    } else if bring_up || set_queue {
        let mut c = ip_link_set(&iface, &[]);
        if set_queue {
            c.extend(["txqueuelen".into(), qneed.to_string()]);
        }
        if bring_up {
            if info.up {
                // Stopped or bus-off with restart-ms 0: down and up restarts the controller.
                fix.push(ip_link_set(&iface, &["down"]));
            }
            c.push("up".into());
        }
        fix.push(c);
    }
    LinkVerdict { findings: f, fix }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A netlink attribute as the kernel's `nla_put` writes it: header, payload, padding.
    fn nla(typ: u16, payload: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        v.extend_from_slice(&((4 + payload.len()) as u16).to_ne_bytes());
        v.extend_from_slice(&typ.to_ne_bytes());
        v.extend_from_slice(payload);
        while v.len() % 4 != 0 {
            v.push(0);
        }
        v
    }
    fn u32s(v: &[u32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_ne_bytes()).collect()
    }
    const NLA_F_NESTED: u16 = 0x8000;

    /// RTM_NEWLINK for a real controller in the attribute order of the kernel's
    /// `rtnl_fill_ifinfo` and `can_fill_info` (6.1): an mcp251x at 500 kbit/s.
    fn newlink_can(flags: u32, bitrate: u32, state: u32, restart_ms: u32, txq: u32) -> Vec<u8> {
        let mut data = Vec::new();
        data.extend(nla(
            IFLA_CAN_BITTIMING,
            &u32s(&[bitrate, 875, 125, 6, 7, 2, 1, 1]),
        ));
        let mut btc = b"mcp251x\0\0\0\0\0\0\0\0\0".to_vec();
        btc.extend(u32s(&[3, 16, 2, 8, 4, 1, 64, 1]));
        data.extend(nla(IFLA_CAN_BITTIMING_CONST, &btc));
        data.extend(nla(IFLA_CAN_CLOCK, &u32s(&[8_000_000])));
        data.extend(nla(IFLA_CAN_STATE, &u32s(&[state])));
        data.extend(nla(IFLA_CAN_CTRLMODE, &u32s(&[0x1FF, 0x10])));
        data.extend(nla(IFLA_CAN_RESTART_MS, &u32s(&[restart_ms])));
        let mut berr = 97u16.to_ne_bytes().to_vec();
        berr.extend(3u16.to_ne_bytes());
        data.extend(nla(IFLA_CAN_BERR_COUNTER, &berr));
        let mut li = nla(IFLA_INFO_KIND, b"can\0");
        li.extend(nla(IFLA_INFO_XSTATS, &u32s(&[12, 3, 1, 1, 0, 1])));
        li.extend(nla(IFLA_INFO_DATA | NLA_F_NESTED, &data));
        let mut body = vec![0u8, 0];
        body.extend(280u16.to_ne_bytes()); // ARPHRD_CAN
        body.extend(7i32.to_ne_bytes());
        body.extend(flags.to_ne_bytes());
        body.extend(0u32.to_ne_bytes());
        body.extend(nla(IFLA_IFNAME, b"can0\0"));
        body.extend(nla(IFLA_TXQLEN, &u32s(&[txq])));
        body.extend(nla(16, &[6])); // IFLA_OPERSTATE: up
        body.extend(nla(IFLA_MTU, &u32s(&[16])));
        body.extend(nla(IFLA_LINKINFO | NLA_F_NESTED, &li));
        let mut m = Vec::new();
        m.extend(((16 + body.len()) as u32).to_ne_bytes());
        m.extend(RTM_NEWLINK.to_ne_bytes());
        m.extend(0u16.to_ne_bytes());
        m.extend(1u32.to_ne_bytes());
        m.extend(0u32.to_ne_bytes());
        m.extend(body);
        m
    }

    fn need() -> Need {
        Need {
            bitrate: 500_000,
            data_bitrate: None,
            fd: false,
            tx_frames_per_s: 1230.0,
            tx_burst: 5,
        }
    }

    #[test]
    fn a_real_controllers_answer_is_read_field_by_field() {
        let m = newlink_can(IFF_UP | IFF_LOWER_UP | 0x40, 500_000, 1, 100, 10);
        let i = parse_answer("can0", &m).unwrap();
        assert_eq!(
            (i.name.as_str(), i.index, i.up, i.lower_up),
            ("can0", 7, true, true)
        );
        assert_eq!((i.mtu, i.txqueuelen), (Some(16), Some(10)));
        assert_eq!(i.kind.as_deref(), Some("can"));
        let c = i.can.unwrap();
        let bt = c.bittiming.unwrap();
        assert_eq!(
            (bt.bitrate, bt.sample_point_permille, bt.tq_ns),
            (500_000, 875, 125)
        );
        assert_eq!(
            (bt.prop_seg, bt.phase_seg1, bt.phase_seg2, bt.sjw, bt.brp),
            (6, 7, 2, 1, 1)
        );
        assert_eq!(c.controller.as_deref(), Some("mcp251x"));
        assert_eq!(c.clock_hz, Some(8_000_000));
        assert_eq!(c.state, Some(CanState::ErrorWarning));
        assert_eq!(c.ctrlmode, Some(0x10));
        assert_eq!(c.restart_ms, Some(100));
        assert_eq!((c.tx_errors, c.rx_errors), (Some(97), Some(3)));
        assert_eq!(
            c.stats.unwrap(),
            DeviceStats {
                bus_error: 12,
                error_warning: 3,
                error_passive: 1,
                bus_off: 1,
                arbitration_lost: 0,
                restarts: 1
            }
        );
    }

    #[test]
    fn errors_and_truncation_are_named_not_panicked_on() {
        let mut e = Vec::new();
        e.extend(36u32.to_ne_bytes());
        e.extend(NLMSG_ERROR.to_ne_bytes());
        e.extend([0u8; 10]);
        e.extend((-libc::ENODEV).to_ne_bytes());
        e.extend([0u8; 16]);
        assert!(matches!(
            parse_answer("can9", &e),
            Err(LinkError::NoSuchDevice { .. })
        ));
        let m = newlink_can(IFF_UP, 500_000, 0, 100, 10);
        for cut in 0..m.len() {
            let _ = parse_answer("can0", &m[..cut]);
        }
        let mut bad = m.clone();
        // An attribute claiming more bytes than there are.
        bad[32] = 0xFF;
        assert!(matches!(
            parse_answer("can0", &bad),
            Err(LinkError::Malformed { .. })
        ));
    }

    #[test]
    fn error_frames_report_the_controller_state() {
        let s = |class, d1| state_from_error_frame(class, &[0, d1, 0, 0, 0, 0, 0, 0]);
        assert_eq!(s(0x004, 0x08), Some(CanState::ErrorWarning));
        assert_eq!(s(0x004, 0x04), Some(CanState::ErrorWarning));
        assert_eq!(s(0x004, 0x20), Some(CanState::ErrorPassive));
        assert_eq!(s(0x004, 0x30 | 0x08), Some(CanState::ErrorPassive));
        assert_eq!(s(0x004, 0x40), Some(CanState::ErrorActive));
        assert_eq!(s(0x040, 0x00), Some(CanState::BusOff));
        assert_eq!(s(0x100, 0x00), Some(CanState::ErrorActive));
        assert_eq!(
            s(0x004, 0x01),
            None,
            "an rx overflow says nothing of the state"
        );
        assert_eq!(s(0x008, 0x00), None, "a protocol error alone neither");
        assert_eq!(state_from_error_frame(0x004, &[]), None);
    }

    #[test]
    fn the_request_asks_by_name() {
        let r = request("can0", 9);
        assert_eq!(r.len(), 16 + 16 + 12);
        assert_eq!(u32_at(&r, 0), Some(r.len() as u32));
        assert_eq!(u16::from_ne_bytes([r[4], r[5]]), RTM_GETLINK);
        assert_eq!(&r[36..41], b"can0\0");
    }

    #[test]
    fn a_healthy_link_passes_and_each_fault_has_its_fix() {
        let ok = newlink_can(IFF_UP | IFF_LOWER_UP, 500_000, 0, 100, 64);
        let i = parse_answer("can0", &ok).unwrap();
        let v = check(&i, &need());
        assert_eq!(v.errors(), 0, "{v:?}");
        assert!(v.fix.is_empty(), "{v:?}");
        assert!(describe(&i, &v).contains("link ok"));

        // Wrong bitrate, restart-ms 0, a short queue: one fix sets all of it.
        let bad = newlink_can(IFF_UP | IFF_LOWER_UP, 250_000, 0, 0, 10);
        let i = parse_answer("can0", &bad).unwrap();
        let v = check(&i, &need());
        assert_eq!(v.errors(), 2, "{v:?}");
        let text = describe(&i, &v);
        assert!(
            text.contains("runs at 250000 bit/s but the config says 500000"),
            "{text}"
        );
        assert!(text.contains("restart-ms 0"), "{text}");
        assert_eq!(
            v.fix_line().unwrap(),
            "ip link set can0 down && ip link set can0 up txqueuelen 16 type can bitrate \
             500000 sample-point 0.875 restart-ms 100"
        );

        // Down (a down controller says "stopped": one finding, not two): brought up;
        // bus-off: down and up.
        let down = newlink_can(0, 500_000, 4, 100, 64);
        let v = check(&parse_answer("can0", &down).unwrap(), &need());
        assert_eq!(v.errors(), 1, "{v:?}");
        assert_eq!(v.fix_line().unwrap(), "ip link set can0 up");
        let off = newlink_can(IFF_UP, 500_000, 3, 100, 64);
        let v = check(&parse_answer("can0", &off).unwrap(), &need());
        assert_eq!(v.errors(), 1);
        assert_eq!(
            v.fix_line().unwrap(),
            "ip link set can0 down && ip link set can0 up"
        );

        // A DBC that needs CAN FD on a classic link.
        let mut n = need();
        n.fd = true;
        let i = parse_answer("can0", &ok).unwrap();
        let v = check(&i, &n);
        assert_eq!(v.errors(), 1);
        assert!(
            v.fix_line()
                .unwrap()
                .ends_with("type can dbitrate 2000000 fd on")
        );
        // Error-passive is a warning with the counters, not a refusal.
        let passive = newlink_can(IFF_UP | IFF_LOWER_UP, 500_000, 2, 100, 64);
        let v = check(&parse_answer("can0", &passive).unwrap(), &need());
        assert_eq!(v.errors(), 0);
        assert!(
            v.findings
                .iter()
                .any(|f| f.severity == Severity::Warning && f.what.contains("tx errors 97"))
        );
    }

    #[test]
    fn the_queue_bridges_ten_milliseconds_and_two_bursts() {
        // 1230 frames/s → 12.3 in 10 ms → 13, above 2 × 5 → 16.
        assert_eq!(queue_needed(&need()), 16);
        let mut n = need();
        n.tx_frames_per_s = 100.0;
        assert_eq!(queue_needed(&n), 16, "two bursts of 5 → 10 → 16");
    }
}

#[cfg(test)]
mod host_tests {
    use super::*;

    #[test]
    fn a_real_netlink_query_reads_the_loopback_and_names_a_missing_device() {
        // Every Linux kernel answers RTM_GETLINK, CAN or not.
        let lo = query("lo").unwrap();
        assert_eq!(lo.name, "lo");
        assert!(lo.up && lo.index > 0, "{lo:?}");
        assert!(lo.can.is_none() && !lo.is_virtual());
        let v = check(
            &lo,
            &Need {
                bitrate: 500_000,
                data_bitrate: None,
                fd: false,
                tx_frames_per_s: 1000.0,
                tx_burst: 5,
            },
        );
        assert_eq!(v.errors(), 1, "{v:?}");
        assert!(matches!(
            query("nope9"),
            Err(LinkError::NoSuchDevice { .. })
        ));
        assert!(matches!(
            query("x".repeat(40).as_str()),
            Err(LinkError::NoSuchDevice { .. })
        ));
    }
}
