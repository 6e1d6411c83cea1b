//! The link parser against datagrams laid out as the kernel writes them, and the check
//! against each fault it names.

use super::netlink::*;
use super::*;

/// A netlink attribute as the kernel's `nla_put` writes it: header, payload, padding.
fn nla(typ: u16, payload: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    v.extend_from_slice(&u16::try_from(4 + payload.len()).unwrap().to_ne_bytes());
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
    m.extend(u32::try_from(16 + body.len()).unwrap().to_ne_bytes());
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
    // A code that is not a negative errno is a malformed reply: i32::MIN has no negation
    // (libFuzzer's netlink target found it panicking here), a positive code is no errno.
    for code in [i32::MIN, 5] {
        let mut e = e.clone();
        e[16..20].copy_from_slice(&code.to_ne_bytes());
        assert!(
            matches!(parse_answer("can9", &e), Err(LinkError::Malformed { .. })),
            "code {code}"
        );
    }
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
    assert_eq!(u32_at(&r, 0), Some(u32::try_from(r.len()).unwrap()));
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

#[cfg(test)]
mod host {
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

#[test]
fn the_netlink_constants_are_the_kernels() {
    assert_eq!(i32::from(NLM_F_REQUEST), libc::NLM_F_REQUEST);
    assert_eq!(i32::from(AF_NETLINK), libc::AF_NETLINK);
    let r = request("vcan0", 7);
    assert_eq!(
        u32::from_ne_bytes(r[..4].try_into().unwrap()) as usize,
        r.len()
    );
}
