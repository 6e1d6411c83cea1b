//! The rtnetlink wire format of a CAN link: the `RTM_GETLINK` request, the parser of the
//! kernel's `RTM_NEWLINK` answer (attributes as `rtnl_fill_ifinfo` and `can_fill_info` write
//! them), and the query over a netlink socket. Owns no judgement of what it reads: that is
//! [`mod@super::check`]. The parser never panics on a short or lying datagram: it names it.

use super::{BitTiming, CanParams, CanState, DeviceStats, LinkError, LinkInfo};

pub(super) const NLMSG_ERROR: u16 = 2;
pub(super) const NLMSG_DONE: u16 = 3;
pub(super) const RTM_NEWLINK: u16 = 16;
pub(super) const RTM_GETLINK: u16 = 18;
pub(super) const IFF_UP: u32 = 0x1;
pub(super) const IFF_LOWER_UP: u32 = 0x1_0000;
pub(super) const IFLA_IFNAME: u16 = 3;
pub(super) const IFLA_MTU: u16 = 4;
pub(super) const IFLA_TXQLEN: u16 = 13;
pub(super) const IFLA_LINKINFO: u16 = 18;
pub(super) const IFLA_INFO_KIND: u16 = 1;
pub(super) const IFLA_INFO_DATA: u16 = 2;
pub(super) const IFLA_INFO_XSTATS: u16 = 3;
pub(super) const IFLA_CAN_BITTIMING: u16 = 1;
pub(super) const IFLA_CAN_BITTIMING_CONST: u16 = 2;
pub(super) const IFLA_CAN_CLOCK: u16 = 3;
pub(super) const IFLA_CAN_STATE: u16 = 4;
pub(super) const IFLA_CAN_CTRLMODE: u16 = 5;
pub(super) const IFLA_CAN_RESTART_MS: u16 = 6;
pub(super) const IFLA_CAN_BERR_COUNTER: u16 = 8;
pub(super) const IFLA_CAN_DATA_BITTIMING: u16 = 9;
/// Attribute type bits; the top two are the nested and byte-order flags.
pub(super) const NLA_TYPE_MASK: u16 = 0x3FFF;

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

pub(super) fn u32_at(b: &[u8], i: usize) -> Option<u32> {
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
                // The kernel sends a negative errno, or 0 for an acknowledgement (not an
                // answer). Anything else (a positive code; i32::MIN, which has no negation:
                // found by libFuzzer) is a malformed reply, never negated blindly.
                match code.checked_neg() {
                    Some(0) => {}
                    Some(libc::ENODEV) => {
                        return Err(LinkError::NoSuchDevice {
                            iface: iface.to_string(),
                        });
                    }
                    Some(errno) if errno > 0 => {
                        return Err(LinkError::Io {
                            iface: iface.to_string(),
                            cause: std::io::Error::from_raw_os_error(errno),
                        });
                    }
                    _ => return Err(bad("an error message whose code is not a negative errno")),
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

/// `libc::NLM_F_REQUEST` (1) in the header's 16-bit flags field.
pub(super) const NLM_F_REQUEST: u16 = 0x01;
/// `libc::AF_NETLINK` (16) as a socket address's family.
pub(super) const AF_NETLINK: libc::sa_family_t = 16;

/// The `RTM_GETLINK` request for `iface` by name.
pub fn request(iface: &str, seq: u32) -> Vec<u8> {
    let name = iface.as_bytes();
    let attr_len = 4 + name.len() + 1;
    let len = 16 + 16 + ((attr_len + 3) & !3);
    // `query` refuses a name of IFNAMSIZ or more, so both lengths are far inside their fields;
    // a longer name would saturate them and the kernel refuse the message, never misread it.
    let field16 = |n: usize| u16::try_from(n).unwrap_or(u16::MAX);
    let mut m = Vec::with_capacity(len);
    m.extend_from_slice(&crate::num::clamp_u32(len).to_ne_bytes());
    m.extend_from_slice(&RTM_GETLINK.to_ne_bytes());
    m.extend_from_slice(&NLM_F_REQUEST.to_ne_bytes());
    m.extend_from_slice(&seq.to_ne_bytes());
    m.extend_from_slice(&0u32.to_ne_bytes());
    m.extend_from_slice(&[0u8; 16]); // ifinfomsg: AF_UNSPEC, any index
    m.extend_from_slice(&field16(attr_len).to_ne_bytes());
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
            crate::num::clamp_u32(std::mem::size_of::<libc::timeval>()),
        );
        let mut kernel: libc::sockaddr_nl = std::mem::zeroed();
        kernel.nl_family = AF_NETLINK;
        let req = request(iface, 1);
        let n = libc::sendto(
            fd.as_raw_fd(),
            req.as_ptr().cast(),
            req.len(),
            0,
            (&kernel as *const libc::sockaddr_nl).cast(),
            crate::num::clamp_u32(std::mem::size_of::<libc::sockaddr_nl>()),
        );
        if n < 0 {
            return Err(io(std::io::Error::last_os_error()));
        }
        let mut buf = vec![0u8; 32 * 1024];
        let n = libc::recv(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len(), 0);
        if n < 0 {
            return Err(io(std::io::Error::last_os_error()));
        }
        buf.truncate(usize::try_from(n).unwrap_or(0));
        buf
    };
    let mut info = parse_answer(iface, &answer)?;
    info.driver = std::fs::read_link(format!("/sys/class/net/{iface}/device/driver"))
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
    Ok(info)
}
