//! The A2L's `IF_DATA XCP`: how a master reaches the slave (XCP on UDP: address and port; XCP
//! on CAN and CAN FD: the IDs, the bitrate, the frame length) and what the slave says of
//! itself — its protocol layer (`MAX_CTO`, `MAX_DTO`, byte order, every optional command it
//! answers) and its DAQ (dynamic lists, their limits, timestamps, the event channels). Every
//! figure comes from the constants and the config the slave runs on, so a tool that reads the
//! A2L expects what the slave does.
//!
//! Built as `a2lfile`'s generic IF_DATA tree, laid out as the ASAM XCP AML (1.x) declares
//! the blocks; the A2L carries no A2ML block of its own — the AML is ASAM's, and a tool
//! brings it (`a2ltool --insert-a2ml` adds the standard one). Writes nothing itself: no I/O.

use std::collections::HashMap;
use std::net::IpAddr;

use a2lfile::IfData;
use a2lfile::{GenericIfData as G, GenericIfDataTaggedItem};

use crate::xcp::daq::{self, EventChannel};
use crate::xcp::{cmd, udp};

/// The protocol layer version the A2L states (XCP 1.0's layout; the slave's `CONNECT`
/// reports protocol layer 1).
const PROTOCOL_VERSION: u16 = 0x0100;
/// The transport layer version of XCP on CAN and on UDP the A2L states.
const TRANSPORT_VERSION: u16 = 0x0100;
/// The master's timeouts T1…T7 \[ms\]: every command is answered within T1; the rest are
/// for programming and busy states this slave does not have, stated as T1.
const TIMEOUTS_MS: [u16; 7] = [1000; 7];

/// What `IF_DATA XCP` describes.
#[derive(Debug, Clone)]
pub struct XcpIfData {
    /// The DAQ event channels (the slave's).
    pub events: Vec<EventChannel>,
    /// XCP on Ethernet over UDP, where the slave listens.
    pub udp: Option<UdpIf>,
    /// XCP on CAN.
    pub can: Option<CanIf>,
}

/// XCP on UDP.
#[derive(Debug, Clone)]
pub struct UdpIf {
    /// Where a master finds the slave.
    pub host: UdpHost,
    /// Its port.
    pub port: u16,
}

/// The slave's host as the A2L names it.
#[derive(Debug, Clone)]
pub enum UdpHost {
    /// An address a master can reach (`ADDRESS`, `IPV6`).
    Ip(IpAddr),
    /// A host name (`HOST_NAME`): for a slave bound to every address, whose own name is the
    /// one a master elsewhere can use.
    Name(String),
}

/// XCP on CAN and CAN FD, as `[xcp.can]` configures it.
#[derive(Debug, Clone, Copy)]
pub struct CanIf {
    /// Master → slave ID (bit 31: 29-bit).
    pub master_id: u32,
    /// Slave → master ID (bit 31: 29-bit).
    pub slave_id: u32,
    /// The broadcast ID, if any.
    pub broadcast_id: Option<u32>,
    /// The bus (arbitration) bitrate \[bit/s\], where known.
    pub bitrate: Option<u32>,
    /// CAN FD frames.
    pub fd: bool,
    /// CAN FD's data-phase bitrate \[bit/s\], where known.
    pub data_bitrate: Option<u32>,
    /// A frame's payload, `MAX_CTO` and `MAX_DTO` \[bytes\].
    pub max_dlc: u8,
    /// Every frame padded to `max_dlc` (`MAX_DLC_REQUIRED`).
    pub pad: bool,
}

/// The `IF_DATA XCP` block of `x`; `None` when it names no transport.
pub fn build(x: &XcpIfData) -> Option<IfData> {
    let mut b = Builder { uid: 0 };
    // The module-wide parameters: the first transport's (a master reading only these sees a
    // slave it can talk to); each transport block repeats its own.
    let (cto, dto) = match (&x.udp, &x.can) {
        (Some(_), _) => (udp::MAX_CTO, udp::MAX_DTO),
        (None, Some(c)) => (c.max_dlc, u16::from(c.max_dlc)),
        (None, None) => return None,
    };
    let common = b.common(cto, dto, &x.events);
    let mut transports = Tagged::default();
    if let Some(u) = &x.udp {
        let body = b.udp(u, &x.events);
        transports.push(b.block("XCP_ON_UDP_IP", body));
    }
    if let Some(c) = &x.can {
        let body = b.can(c, &x.events);
        transports.push(b.block("XCP_ON_CAN", body));
    }
    let xcp = GenericIfDataTaggedItem {
        incfile: None,
        line: 0,
        uid: b.next(),
        start_offset: 0,
        end_offset: 0,
        tag: "XCP".into(),
        data: G::Struct(None, 0, vec![common, transports.into_struct()]),
        is_block: false,
    };
    let mut root = Tagged::default();
    root.push(xcp);
    let mut d = IfData::new();
    d.ifdata_items = Some(G::Block {
        incfile: None,
        line: 0,
        items: vec![G::TaggedUnion(root.0)],
    });
    d.ifdata_valid = true;
    Some(d)
}

/// Tagged items by tag, in the order they are pushed (their `uid`).
#[derive(Default)]
struct Tagged(HashMap<String, Vec<GenericIfDataTaggedItem>>);

impl Tagged {
    fn push(&mut self, item: GenericIfDataTaggedItem) {
        self.0.entry(item.tag.clone()).or_default().push(item);
    }
    fn into_struct(self) -> G {
        G::TaggedStruct(self.0)
    }
}

/// Numbers the tagged items so the writer keeps them in the order they are made.
struct Builder {
    uid: u32,
}

// Positional values, each on a line of its own (offset 1).
fn uint(v: u16) -> G {
    G::UInt(1, (v, false))
}
fn hex_uint(v: u16) -> G {
    G::UInt(1, (v, true))
}
fn uchar(v: u8) -> G {
    G::UChar(1, (v, false))
}
fn word(s: &str) -> G {
    G::EnumItem(1, s.into())
}
fn text(s: &str) -> G {
    G::String(1, s.into())
}

impl Builder {
    fn next(&mut self) -> u32 {
        self.uid += 1;
        self.uid
    }

    /// `/begin TAG … /end TAG` over `items`.
    fn block(&mut self, tag: &str, items: Vec<G>) -> GenericIfDataTaggedItem {
        GenericIfDataTaggedItem {
            incfile: None,
            line: 0,
            uid: self.next(),
            start_offset: 1,
            end_offset: 1,
            tag: tag.into(),
            data: G::Struct(None, 0, items),
            is_block: true,
        }
    }

    /// `TAG value` on a line (or `TAG` alone for [`G::None`]).
    fn tag(&mut self, tag: &str, value: G) -> GenericIfDataTaggedItem {
        GenericIfDataTaggedItem {
            incfile: None,
            line: 0,
            uid: self.next(),
            start_offset: 1,
            end_offset: 0,
            tag: tag.into(),
            data: value,
            is_block: false,
        }
    }

    /// `PROTOCOL_LAYER` and `DAQ` (the AML's `Common_Parameters`) for packets of `cto` and
    /// `dto` bytes.
    fn common(&mut self, cto: u8, dto: u16, events: &[EventChannel]) -> G {
        let mut t = Tagged::default();
        let pl = self.protocol_layer(cto, dto);
        t.push(pl);
        if !events.is_empty() {
            let d = self.daq(dto, events);
            t.push(d);
        }
        t.into_struct()
    }

    fn protocol_layer(&mut self, cto: u8, dto: u16) -> GenericIfDataTaggedItem {
        let mut items = vec![hex_uint(PROTOCOL_VERSION)];
        items.extend(TIMEOUTS_MS.iter().map(|t| uint(*t)));
        items.extend([
            uchar(cto),
            uint(dto),
            word("BYTE_ORDER_MSB_LAST"),
            word("ADDRESS_GRANULARITY_BYTE"),
        ]);
        let mut opt = Tagged::default();
        for (_, name) in cmd::OPTIONAL {
            let item = self.tag("OPTIONAL_CMD", G::EnumItem(0, name.into()));
            opt.push(item);
        }
        items.push(opt.into_struct());
        self.block("PROTOCOL_LAYER", items)
    }

    fn daq(&mut self, dto: u16, events: &[EventChannel]) -> GenericIfDataTaggedItem {
        let n_events = u16::try_from(events.len()).unwrap_or(u16::MAX);
        let mut items = vec![
            word("DYNAMIC"),
            uint(daq::MAX_DAQ),
            uint(n_events),
            uchar(0),
            word("OPTIMISATION_TYPE_DEFAULT"),
            word("ADDRESS_EXTENSION_DAQ"),
            word("IDENTIFICATION_FIELD_TYPE_ABSOLUTE"),
            word("GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE"),
            uchar(daq::max_entry_size(usize::from(dto))),
            word("OVERLOAD_INDICATION_EVENT"),
        ];
        let mut t = Tagged::default();
        let p = self.tag("PRESCALER_SUPPORTED", G::None);
        t.push(p);
        let ticks = u16::try_from(daq::TIMESTAMP_TICK_NS / 1_000).unwrap_or(1);
        let size = match daq::TIMESTAMP_BYTES {
            1 => "SIZE_BYTE",
            2 => "SIZE_WORD",
            _ => "SIZE_DWORD",
        };
        let ts = self.block(
            "TIMESTAMP_SUPPORTED",
            vec![uint(ticks), word(size), word("UNIT_1US")],
        );
        t.push(ts);
        let max_odt = u16::try_from(daq::MAX_ODTS).unwrap_or(u16::MAX);
        let max_entries = u16::try_from(daq::MAX_ENTRIES).unwrap_or(u16::MAX);
        for (tag, v) in [
            ("MAX_DAQ_TOTAL", daq::MAX_DAQ),
            ("MAX_ODT_DAQ_TOTAL", max_odt),
            ("MAX_ODT_ENTRIES_DAQ_TOTAL", max_entries),
        ] {
            let item = self.tag(tag, G::UInt(0, (v, false)));
            t.push(item);
        }
        for (i, ev) in events.iter().enumerate() {
            let (cycle, unit) = ev.time_cycle();
            let short: String = ev.name.chars().take(8).collect();
            let mut c = Tagged::default();
            let consistency = self.tag("CONSISTENCY", G::EnumItem(0, "DAQ".into()));
            c.push(consistency);
            let e = self.block(
                "EVENT",
                vec![
                    text(&ev.name),
                    text(&short),
                    uint(u16::try_from(i).unwrap_or(u16::MAX)),
                    word("DAQ"),
                    uchar(0xFF),
                    uchar(cycle),
                    uchar(unit),
                    uchar(0),
                    c.into_struct(),
                ],
            );
            t.push(e);
        }
        items.push(t.into_struct());
        self.block("DAQ", items)
    }

    fn udp(&mut self, u: &UdpIf, events: &[EventChannel]) -> Vec<G> {
        let mut addr = Tagged::default();
        let a = match &u.host {
            UdpHost::Ip(IpAddr::V4(ip)) => self.tag("ADDRESS", G::String(0, ip.to_string())),
            UdpHost::Ip(IpAddr::V6(ip)) => self.tag("IPV6", G::String(0, ip.to_string())),
            UdpHost::Name(n) => self.tag("HOST_NAME", G::String(0, n.clone())),
        };
        addr.push(a);
        let common = self.common(udp::MAX_CTO, udp::MAX_DTO, events);
        vec![
            hex_uint(TRANSPORT_VERSION),
            uint(u.port),
            G::TaggedUnion(addr.0),
            common,
        ]
    }

    fn can(&mut self, c: &CanIf, events: &[EventChannel]) -> Vec<G> {
        let id = |v: u32| G::ULong(0, (v, true));
        let mut t = Tagged::default();
        if let Some(b) = c.broadcast_id {
            let i = self.tag("CAN_ID_BROADCAST", id(b));
            t.push(i);
        }
        let m = self.tag("CAN_ID_MASTER", id(c.master_id));
        t.push(m);
        let s = self.tag("CAN_ID_SLAVE", id(c.slave_id));
        t.push(s);
        if let Some(b) = c.bitrate {
            let i = self.tag("BAUDRATE", G::ULong(0, (b, false)));
            t.push(i);
        }
        if c.pad && !c.fd {
            let i = self.tag("MAX_DLC_REQUIRED", G::None);
            t.push(i);
        }
        if c.fd {
            let mut fd = Tagged::default();
            let i = self.tag("MAX_DLC", G::UInt(0, (u16::from(c.max_dlc), false)));
            fd.push(i);
            if let Some(d) = c.data_bitrate {
                let i = self.tag("CAN_FD_DATA_TRANSFER_BAUDRATE", G::ULong(0, (d, false)));
                fd.push(i);
            }
            if c.pad {
                let i = self.tag("MAX_DLC_REQUIRED", G::None);
                fd.push(i);
            }
            let b = self.block("CAN_FD", vec![fd.into_struct()]);
            t.push(b);
        }
        // GET_SLAVE_ID goes unsaid: `OPTIONAL_TL_SUBCMD` came with XCP 1.3's AML, and a
        // tool on an older one (a2ltool's) would reject the whole block for it.
        let common = self.common(c.max_dlc, u16::from(c.max_dlc), events);
        vec![hex_uint(TRANSPORT_VERSION), t.into_struct(), common]
    }
}
