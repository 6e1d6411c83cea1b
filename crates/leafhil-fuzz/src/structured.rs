//! The binary targets, structure-aware. The fuzzer's bytes are read ([`arbitrary`]) as the
//! things a file or a packet is made of (frames, samples, commands, attributes) plus a list
//! of damage; the generator writes them out with every length, counter, checksum and
//! container header right, then applies the damage. So the parser's deep paths are reached
//! (past the BLF's zlib container, the XCP packet's length, the E2E CRC, the netlink
//! attribute's alignment) and its edges too. Where the input is undamaged, each target checks
//! the round trip: what was written reads back as it was.
//!
//! The first byte chooses: an odd one hands the rest to the parser as it is (plain bytes, as
//! a file from elsewhere would come), an even one builds.

use std::io::Cursor;
use std::sync::OnceLock;

use arbitrary::{Arbitrary, Unstructured};

/// Damage to a built input: bytes overwritten at offsets taken modulo its length, and a cut.
#[derive(Debug, Arbitrary)]
struct Damage {
    bytes: Vec<(u32, u8)>,
    cut: Option<u32>,
}

impl Damage {
    fn none(&self) -> bool {
        self.bytes.is_empty() && self.cut.is_none()
    }

    fn apply(&self, mut b: Vec<u8>) -> Vec<u8> {
        if b.is_empty() {
            return b;
        }
        for &(at, v) in &self.bytes {
            let i = at as usize % b.len();
            b[i] = v;
        }
        if let Some(c) = self.cut {
            b.truncate(c as usize % (b.len() + 1));
        }
        b
    }
}

/// The plain-bytes path or the built one: `(built, rest)`.
fn split(data: &[u8]) -> Option<(bool, &[u8])> {
    let (&first, rest) = data.split_first()?;
    Some((first % 2 == 0, rest))
}

// ---- BLF ----

#[derive(Debug, Arbitrary)]
struct BlfFrame {
    dt_us: u16,
    id: u32,
    extended: bool,
    fd: bool,
    len: u8,
    fill: u8,
}

#[derive(Debug, Arbitrary)]
struct BlfInput {
    start_s: u32,
    frames: Vec<BlfFrame>,
    damage: Damage,
}

/// Reads a BLF to its end; the messages it read, or `None` at the first error.
fn read_blf(b: &[u8]) -> Option<Vec<leafhil_formats::blf::CanMessage>> {
    let r = leafhil_formats::blf::Reader::new(Cursor::new(b)).ok()?;
    let mut out = Vec::new();
    for o in r {
        if let leafhil_formats::blf::Object::Can(m) = o.ok()? {
            out.push(m);
        }
    }
    Some(out)
}

/// A BLF log: a container written by leafhil's writer around arbitrary classic and FD
/// frames, then damaged; undamaged, it reads back frame for frame.
pub fn blf(data: &[u8]) {
    let Some((built, rest)) = split(data) else {
        return;
    };
    if !built {
        let _ = read_blf(rest);
        return;
    }
    let Ok(inp) = BlfInput::arbitrary(&mut Unstructured::new(rest)) else {
        return;
    };
    let lens = [0usize, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    let Ok(mut w) =
        leafhil_formats::blf::Writer::new(Cursor::new(Vec::new()), u64::from(inp.start_s) * 1000)
    else {
        return;
    };
    let mut t = 0u64;
    let mut sent = Vec::new();
    for f in inp.frames.iter().take(2000) {
        t += u64::from(f.dt_us) * 1000;
        let id = if f.extended {
            f.id & 0x1FFF_FFFF
        } else {
            f.id & 0x7FF
        };
        let len = if f.fd {
            lens[usize::from(f.len) % lens.len()]
        } else {
            usize::from(f.len % 9)
        };
        let bytes = vec![f.fill; len];
        let m = leafhil_formats::blf::CanMessage::new(t, 1, (id, f.extended), f.fd, &bytes)
            .unwrap_or_else(|e| panic!("a frame the generator made valid was refused: {e}"));
        w.push(&m)
            .unwrap_or_else(|e| panic!("the writer refused a valid frame: {e}"));
        sent.push(m);
    }
    let Ok((c, _)) = w.finish() else {
        return;
    };
    let file = c.into_inner();
    if inp.damage.none() {
        let back = read_blf(&file).expect("an undamaged BLF reads to its end");
        assert_eq!(back.len(), sent.len(), "frames read back");
        for (a, b) in back.iter().zip(&sent) {
            assert_eq!(
                (a.id, a.extended, a.fd, a.data()),
                (b.id, b.extended, b.fd, b.data())
            );
            assert_eq!(a.t_ns, b.t_ns, "timestamps");
        }
    } else {
        let _ = read_blf(&inp.damage.apply(file));
    }
}

// ---- RPC-III ----

#[derive(Debug, Arbitrary)]
struct RpcInput {
    int16: bool,
    channels: u8,
    samples: Vec<i32>,
    damage: Damage,
}

/// Reads an RPC-III file: header, length check, every channel's data; the rows it read.
fn read_rpc3(b: &[u8]) -> Option<Vec<Vec<f64>>> {
    let mut c = Cursor::new(b);
    let h = leafhil_formats::rpc3::read_header(&mut c).ok()?;
    h.check_len(b.len() as u64).ok()?;
    let all: Vec<usize> = (0..h.channels.len()).collect();
    let mut rows = Vec::new();
    leafhil_formats::rpc3::read_data(&mut c, &h, &all, |_, v| {
        assert_eq!(v.len(), all.len(), "a row of every channel asked for");
        rows.push(v.to_vec());
    })
    .ok()?;
    assert!(rows.len() as u64 <= h.samples, "no more rows than SAMPLES");
    Some(rows)
}

/// An RPC-III time history: written by leafhil's writer from arbitrary samples, then
/// damaged; undamaged, float32 data reads back as float32 of what was written.
pub fn rpc3(data: &[u8]) {
    let Some((built, rest)) = split(data) else {
        return;
    };
    if !built {
        let _ = read_rpc3(rest);
        return;
    }
    let Ok(inp) = RpcInput::arbitrary(&mut Unstructured::new(rest)) else {
        return;
    };
    use leafhil_formats::rpc3::{Channel, DataType, Spec, Writer, int16_scale};
    let n = usize::from(inp.channels % 8) + 1;
    let rows: Vec<Vec<f64>> = inp
        .samples
        .chunks_exact(n)
        .take(5000)
        .map(|c| c.iter().map(|&v| f64::from(v) / 1024.0).collect())
        .collect();
    if rows.is_empty() {
        return;
    }
    let peak = |k: usize| rows.iter().map(|r| r[k].abs()).fold(0.0, f64::max);
    let spec = Spec {
        delta_t: 1e-3,
        data_type: if inp.int16 {
            DataType::Int16
        } else {
            DataType::Float32
        },
        time_type: "RESPONSE",
        channels: (0..n)
            .map(|k| Channel {
                name: format!("ch{k}"),
                unit: "mm".into(),
                scale: int16_scale(peak(k)),
                limits: (-peak(k), peak(k)),
            })
            .collect(),
        samples: rows.len() as u64,
        extra: Vec::new(),
    };
    let Ok(mut w) = Writer::new(Vec::new(), spec) else {
        return;
    };
    for r in &rows {
        w.push(r).expect("the writer takes a row of every channel");
    }
    let file = w.finish().expect("every declared sample written");
    if inp.damage.none() {
        let back = read_rpc3(&file).expect("an undamaged RPC-III file reads");
        assert_eq!(back.len(), rows.len());
        if !inp.int16 {
            for (a, b) in back.iter().zip(&rows) {
                for (x, y) in a.iter().zip(b) {
                    #[allow(clippy::cast_possible_truncation)] // float32 is the file's type
                    let want = f64::from(*y as f32);
                    assert_eq!(x.to_bits(), want.to_bits(), "float32 round trip");
                }
            }
        }
    } else {
        let _ = read_rpc3(&inp.damage.apply(file));
    }
}

// ---- XCP ----

/// The command codes an XCP master sends, the ones the slave knows first: the fuzzer picks by
/// index, so every command is a byte away.
const XCP_COMMANDS: [u8; 32] = [
    0xFF, 0xFE, 0xFD, 0xFC, 0xFB, 0xFA, 0xF9, 0xF8, 0xF7, 0xF6, 0xF5, 0xF4, 0xF3, 0xF2, 0xF1, 0xF0,
    0xEF, 0xEE, 0xED, 0xEC, 0xE2, 0xE1, 0xE0, 0xDF, 0xDE, 0xDD, 0xDC, 0xDB, 0xDA, 0xD9, 0xD6, 0x00,
];

#[derive(Debug, Arbitrary)]
struct XcpPacket {
    command: u8,
    payload: Vec<u8>,
    /// Send the counter it should have (else an arbitrary one).
    in_order: bool,
    counter: u16,
}

#[derive(Debug, Arbitrary)]
struct XcpInput {
    secret: bool,
    protect_daq: bool,
    /// Datagrams, each of one or more packets.
    datagrams: Vec<Vec<XcpPacket>>,
    damage: Damage,
}

/// XCP on UDP: datagrams of packets with their lengths and counters right (or a counter out
/// of order, where the input says), the command codes the slave knows, the payloads
/// arbitrary; through the framing into a slave over the rig spring's memory map, with a DAQ
/// sample after each datagram. Every answer is a positive or an error packet that fits
/// MAX_CTO; every DTO fits MAX_DTO.
pub fn xcp(data: &[u8]) {
    let Some((built, rest)) = split(data) else {
        return;
    };
    if !built {
        xcp_session(&[rest.to_vec()], rest.len() % 2 == 0, rest.len() % 4 == 0);
        return;
    }
    let Ok(inp) = XcpInput::arbitrary(&mut Unstructured::new(rest)) else {
        return;
    };
    let mut ctr = 0u16;
    let mut grams = Vec::new();
    for g in inp.datagrams.iter().take(64) {
        let mut d = Vec::new();
        for p in g.iter().take(16) {
            let mut pkt = vec![XCP_COMMANDS[usize::from(p.command) % XCP_COMMANDS.len()]];
            pkt.extend(p.payload.iter().take(254));
            let len = u16::try_from(pkt.len()).unwrap_or(u16::MAX);
            let c = if p.in_order { ctr } else { p.counter };
            ctr = ctr.wrapping_add(1);
            d.extend_from_slice(&len.to_le_bytes());
            d.extend_from_slice(&c.to_le_bytes());
            d.extend_from_slice(&pkt);
        }
        grams.push(d);
    }
    if !inp.damage.none()
        && let Some(g) = grams.first_mut()
    {
        *g = inp.damage.apply(std::mem::take(g));
    }
    xcp_session(&grams, inp.secret, inp.protect_daq);
}

/// The rig spring's port counts and tunables, taken once.
fn xcp_model() -> &'static (usize, usize, Vec<leafhil::model::Tunable>) {
    static M: OnceLock<(usize, usize, Vec<leafhil::model::Tunable>)> = OnceLock::new();
    M.get_or_init(|| {
        let m = crate::text::shared_spring();
        (m.inputs().len(), m.outputs().len(), m.tunables())
    })
}

/// A slave (with a secret, or not; DAQ protected, or not) taking `datagrams` in order, each
/// followed by one loop sample for the DAQ lists the commands built.
pub fn xcp_session(datagrams: &[Vec<u8>], secret: bool, protect_daq: bool) {
    use leafhil::xcp::memory::LoopMemory;
    use leafhil::xcp::protocol::{Slave, SlaveInfo};
    let (ni, no, tunables) = xcp_model();
    let (_w, r) = leafhil::rt::tap::tap(*ni, *no, 15, 1);
    let (tx, _rx) = leafhil::rt::requests::tune_channel();
    let tuner = leafhil::rt::requests::Tuner::new(tx, tunables.clone());
    let reader = std::sync::Arc::new(std::sync::Mutex::new(r));
    let layout = leafhil::rt::feed::Layout {
        inputs: *ni,
        outputs: *no,
        runtime: 15,
    };
    let (mut fw, mut fr) = leafhil::rt::feed::feed(layout, 4);
    let mut mem = LoopMemory::new(reader, tuner, b"ASAP2_VERSION 1 71".to_vec(), false)
        .with_daq(layout, fr.clock());
    let info = SlaveInfo {
        max_cto: 255,
        max_dto: 1400,
        ascii_id: "fuzz".into(),
        a2l_name: "leafhil".into(),
        a2l_at: Some((0, leafhil::xcp::memory::A2L, 18)),
        secret: secret.then(|| b"sixteen chars ok".to_vec()),
        protect_daq,
        events: leafhil::xcp::daq::loop_events(1_000_000),
        daq_budget_per_s: None,
    };
    let mut slave = Slave::new(
        info,
        Box::new(|b: &mut [u8]| {
            b.fill(7);
            true
        }),
    );
    let mut out = Vec::new();
    let (ins, outs) = (vec![1.5; *ni], vec![2.5; *no]);
    for (cycle, d) in (1u64..).zip(datagrams) {
        let (pkts, _) = leafhil::xcp::udp::packets(d);
        for (_, p) in pkts {
            if slave.handle(p, &mut mem, &mut out) {
                assert!(
                    matches!(out.first(), Some(0xFF | 0xFE)) && out.len() <= 255,
                    "an answer is a positive or an error packet within MAX_CTO"
                );
            }
        }
        fr.arm(slave.daq_running());
        fw.push(cycle, cycle * 1_000_000, &ins, &outs, &[0.0; 15]);
        while let Some(s) = fr.pop() {
            slave.daq_sample(&s, &mut |d| {
                assert!(!d.is_empty() && d.len() <= 1400, "a DTO within MAX_DTO")
            });
        }
    }
}

// ---- CAN frames through the map and E2E ----

#[derive(Debug, Arbitrary)]
struct FrameStep {
    /// Each command port's value, scaled to ±327 of its unit.
    values: Vec<i16>,
    /// 0..: nothing; then drop the frame, send it twice, flip one bit, freeze its counter.
    fault: u8,
    bit: u16,
}

/// The shipped HIL set-up's two maps (the rig's, which encodes, and the emulator's, which
/// checks and decodes), bound once and cloned for each input so their counters start afresh:
/// binding them from the DBC for every input held the target to 40 inputs a second.
fn maps() -> Option<(leafhil::can::map::CanMap, leafhil::can::map::CanMap, usize)> {
    type Maps = Option<(leafhil::can::map::CanMap, leafhil::can::map::CanMap, usize)>;
    static MAPS: OnceLock<Maps> = OnceLock::new();
    MAPS.get_or_init(|| {
        let h = leafhil::config::hil::load(&crate::root().join("config/hil.toml"))
            .unwrap_or_else(|e| panic!("config/hil.toml: {e}"));
        let m = crate::text::shared_spring();
        let rig = h.rig_map(m.as_ref(), m.step_ns()).ok()?;
        let emu = h.emulator_map(m.as_ref(), m.step_ns()).ok()?;
        Some((rig, emu, m.inputs().len()))
    })
    .clone()
}

/// The rig's commands encoded by its DBC map (alive counters and CRCs as the rig sends
/// them), faults applied where the input says, and each frame through the emulator's E2E
/// check and decode. Every decoded input is finite; with no fault at all every frame is
/// accepted.
pub fn can_e2e(data: &[u8]) {
    let Ok(steps) = Vec::<FrameStep>::arbitrary(&mut Unstructured::new(data)) else {
        return;
    };
    let Some((mut rig, mut emu, n)) = maps() else {
        return;
    };
    let clean = steps.iter().all(|s| s.fault % 8 < 4);
    let mut cmd = vec![0.0; n];
    let mut inputs = vec![0.0; n];
    let mut last: Option<leafhil::can::Frame> = None;
    let mut seen: Vec<u32> = Vec::new();
    for (k, s) in (0u64..).zip(steps.iter().take(500)) {
        for (c, v) in cmd.iter_mut().zip(&s.values) {
            *c = f64::from(*v) / 100.0;
        }
        let mut frames = Vec::new();
        rig.encode_due(k, &cmd, &[], |f| frames.push(*f));
        for f in frames {
            let sent: Vec<leafhil::can::Frame> = match s.fault % 8 {
                4 => Vec::new(),
                5 => vec![f, f],
                6 => {
                    let mut d = f.data().to_vec();
                    if !d.is_empty() {
                        let bit = usize::from(s.bit) % (8 * d.len());
                        d[bit / 8] ^= 1 << (bit % 8);
                    }
                    leafhil::can::Frame::new(f.raw_id(), f.is_extended(), &d)
                        .map(|g| vec![g])
                        .unwrap_or_default()
                }
                7 => last.into_iter().collect(),
                _ => vec![f],
            };
            for g in &sent {
                let o = emu.on_frame(g, k * 1_000_000, &mut inputs);
                // A message's first frame only starts its sequence (E2E profile 1: "no
                // sequence yet", not accepted itself); every one after it, sent in order,
                // must be taken.
                let first = !seen.contains(&g.raw_id());
                if first {
                    seen.push(g.raw_id());
                }
                if clean && !first {
                    assert!(
                        matches!(
                            o,
                            leafhil::can::map::RxOutcome::Accepted { .. }
                                | leafhil::can::map::RxOutcome::Unknown
                        ),
                        "a frame the rig encoded, sent in order, was refused: {o:?}"
                    );
                }
            }
            last = Some(f);
        }
        assert!(
            inputs.iter().all(|v| v.is_finite()),
            "a decoded input is not finite"
        );
    }
}

// ---- netlink ----

/// An attribute: a leaf with its payload, or a nest of attributes.
#[derive(Debug)]
enum Attr {
    Leaf(u16, Vec<u8>),
    Nest(u16, Vec<Attr>),
}

impl<'a> Arbitrary<'a> for Attr {
    fn arbitrary(u: &mut Unstructured<'a>) -> arbitrary::Result<Self> {
        Self::of(u, 0)
    }
}

impl Attr {
    /// Types kept small, so the ones the parser knows (IFLA_IFNAME 3, IFLA_LINKINFO 18, its
    /// INFO_KIND 1 and INFO_DATA 2, the CAN attributes 1…) come often.
    fn of(u: &mut Unstructured<'_>, depth: u8) -> arbitrary::Result<Self> {
        let typ = u16::from(u.int_in_range(0u8..=40)?);
        if depth < 3 && u.ratio(1u8, 3)? {
            let n = u.int_in_range(0u8..=6)?;
            let kids = (0..n)
                .map(|_| Self::of(u, depth + 1))
                .collect::<Result<_, _>>()?;
            // NLA_F_NESTED, as the kernel sets it on a nest (or not, as older ones did).
            let flag = if u.arbitrary::<bool>()? { 0x8000 } else { 0 };
            Ok(Attr::Nest(typ | flag, kids))
        } else {
            let len = u.int_in_range(0u8..=40)?;
            Ok(Attr::Leaf(typ, u.bytes(usize::from(len))?.to_vec()))
        }
    }

    fn write(&self, out: &mut Vec<u8>) {
        let start = out.len();
        out.extend_from_slice(&[0, 0]);
        let typ = match self {
            Attr::Leaf(t, _) => *t,
            Attr::Nest(t, _) => *t,
        };
        out.extend_from_slice(&typ.to_ne_bytes());
        match self {
            Attr::Leaf(_, p) => out.extend_from_slice(p),
            Attr::Nest(_, kids) => kids.iter().for_each(|k| k.write(out)),
        }
        let len = u16::try_from(out.len() - start).unwrap_or(u16::MAX);
        out[start..start + 2].copy_from_slice(&len.to_ne_bytes());
        while !out.len().is_multiple_of(4) {
            out.push(0);
        }
    }
}

#[derive(Debug, Arbitrary)]
struct NetlinkInput {
    /// 0: RTM_NEWLINK, 1: NLMSG_ERROR, 2: NLMSG_DONE, else that type.
    kind: u8,
    error: i32,
    attrs: Vec<Attr>,
    damage: Damage,
}

/// A netlink answer to RTM_GETLINK: a message with its header's length right, an
/// `ifinfomsg` and aligned, nested attributes (or an error message), then damaged; through
/// the link's parser.
pub fn netlink(data: &[u8]) {
    let Some((built, rest)) = split(data) else {
        return;
    };
    if !built {
        let _ = leafhil::can::link::parse_answer("vcan0", rest);
        return;
    }
    let Ok(inp) = NetlinkInput::arbitrary(&mut Unstructured::new(rest)) else {
        return;
    };
    let typ: u16 = match inp.kind {
        0 => 16,
        1 => 2,
        2 => 3,
        k => u16::from(k),
    };
    let mut body = Vec::new();
    if typ == 2 {
        body.extend_from_slice(&inp.error.to_ne_bytes());
        body.extend_from_slice(&[0u8; 16]);
    } else {
        body.extend_from_slice(&[0u8; 16]); // ifinfomsg
        for a in inp.attrs.iter().take(64) {
            a.write(&mut body);
        }
    }
    let mut msg = Vec::with_capacity(16 + body.len());
    let len = u32::try_from(16 + body.len()).unwrap_or(u32::MAX);
    msg.extend_from_slice(&len.to_ne_bytes());
    msg.extend_from_slice(&typ.to_ne_bytes());
    msg.extend_from_slice(&0u16.to_ne_bytes());
    msg.extend_from_slice(&1u32.to_ne_bytes());
    msg.extend_from_slice(&0u32.to_ne_bytes());
    msg.extend_from_slice(&body);
    let _ = leafhil::can::link::parse_answer("vcan0", &inp.damage.apply(msg));
}
