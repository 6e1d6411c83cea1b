//! `leafhil run --xcp TRANSPORT`: the XCP slave beside the loop, on the run's snapshots and
//! its tuner. Owns parsing the transport, printing the address, and the warning for an
//! address beyond this machine; the protocol is [`leafhil::xcp`].

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use leafhil::config::hil::{HilConfig, XcpCanConfig};
use leafhil::model::Model;
use leafhil::rt::LoopClients;
use leafhil::rt::feed::FeedReader;
use leafhil::xcp::a2l::ifdata::{CanIf, UdpHost, UdpIf, XcpIfData};
use leafhil::xcp::can::{CanServer, CanTransport};
use leafhil::xcp::memory::{A2L, LoopMemory};
use leafhil::xcp::protocol::{Slave, SlaveInfo};
use leafhil::xcp::udp::{self, UdpServer};

/// A running slave, on one transport.
pub enum Xcp {
    /// XCP on Ethernet over UDP.
    Udp(UdpServer),
    /// XCP on CAN, on the interface named.
    Can(CanServer, String),
}

impl Xcp {
    /// Waits for the slave's thread (it ends with the run) and says what it did.
    pub fn join(self) {
        let (slave, transport) = match self {
            Xcp::Udp(s) => match s.join() {
                Some((slave, u)) => (
                    slave,
                    format!(
                        "{} datagrams in ({} malformed), {} out ({} failed)",
                        u.datagrams, u.garbage, u.sent, u.send_errors
                    ),
                ),
                None => return,
            },
            Xcp::Can(s, iface) => match s.join() {
                Some((slave, c)) => (
                    slave,
                    format!(
                        "{iface}: {} frames in, {} out, {} the bus did not take, {} bus errors",
                        c.commands, c.sent, c.dropped, c.bus_errors
                    ),
                ),
                None => return,
            },
        };
        let errors: u64 = slave.errors.iter().sum();
        let d = slave.daq();
        eprintln!(
            "leafhil xcp: {} commands answered, {} errors, {} ignored before CONNECT, {} wrong \
             keys; {} DTOs, {} overloads, {} DAQ starts refused for the bus; {transport}",
            slave.answered,
            errors,
            slave.ignored,
            slave.unlock_refused,
            d.dtos,
            d.overloads,
            d.load_refusals,
        );
    }
}

/// `leafhil a2l`.
#[derive(Debug, clap::Args)]
pub struct A2lArgs {
    /// HIL config (its model and bindings).
    #[arg(long, default_value = "config/hil.toml")]
    pub config: PathBuf,
    /// Where to write the A2L (default: standard output).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// A transport the A2L's IF_DATA XCP names, as `run --xcp` takes it (`udp:ADDR:PORT`,
    /// `can`, `can:IFACE`); repeat for both. Default: `udp:127.0.0.1:5555` (XCP's port), and
    /// `can` where the HIL config has an `[xcp.can]` table.
    #[arg(long = "xcp", value_name = "TRANSPORT")]
    pub xcp: Vec<String>,
}

/// The MODULE's name, which `GET_ID` type 1 reports.
const A2L_NAME: &str = "leafhil";
/// `leafhil a2l`'s UDP transport when none is named: XCP's registered port on this machine.
const DEFAULT_UDP: &str = "udp:127.0.0.1:5555";

/// The A2L text of `hil`'s model as the slave maps it, reached over `xcp`.
fn a2l_text(hil: &HilConfig, model: &dyn Model, xcp: &XcpIfData) -> anyhow::Result<String> {
    let map = hil.emulator_map(model, model.step_ns())?;
    let runtime = leafhil::rt::hil::runtime_names(map.rx_names());
    Ok(leafhil::xcp::a2l::text(
        A2L_NAME,
        &format!("leafhil XCP slave: {}", hil.model_path.display()),
        model,
        &runtime,
        xcp,
    ))
}

/// The A2L's XCP on UDP for a slave bound to `addr`: a master elsewhere reaches one bound to
/// every address by this machine's name.
fn udp_if(addr: SocketAddr) -> UdpIf {
    let host = if addr.ip().is_unspecified() {
        let name = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|n| n.trim().to_string())
            .ok()
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| "localhost".into());
        UdpHost::Name(name)
    } else {
        UdpHost::Ip(addr.ip())
    };
    UdpIf {
        host,
        port: addr.port(),
    }
}

/// The A2L's XCP on CAN for `c`; the bitrates are the HIL config's where XCP rides on the
/// rig's bus, unsaid on a bus of its own (leafhil does not know that bus's).
fn can_if(c: &XcpCanConfig, hil: &HilConfig, on_rig_bus: bool) -> CanIf {
    CanIf {
        master_id: c.master_id,
        slave_id: c.slave_id,
        broadcast_id: c.broadcast_id,
        bitrate: on_rig_bus.then_some(hil.spec.bitrate),
        fd: c.fd,
        data_bitrate: hil.spec.data_bitrate.filter(|_| on_rig_bus),
        max_dlc: c.max_dlc,
        pad: c.pad,
    }
}

/// `[xcp.can]`, which XCP on CAN needs.
fn can_table<'h>(hil: &'h HilConfig, spec: &str) -> anyhow::Result<&'h XcpCanConfig> {
    hil.spec.xcp.can.as_ref().ok_or_else(|| {
        bad_spec(
            spec,
            &format!(
                "XCP on CAN needs its IDs: add an `[xcp.can]` table (master_id, slave_id) to {}",
                hil.file.display()
            ),
        )
    })
}

/// Writes the A2L of a HIL config's model.
pub fn a2l(a: A2lArgs) -> anyhow::Result<()> {
    let hil = leafhil::config::hil::load(&a.config)?;
    let model = leafhil::config::load(&hil.model_path)?.into_model();
    let mut specs = a.xcp.clone();
    if specs.is_empty() {
        specs.push(DEFAULT_UDP.into());
        if hil.spec.xcp.can.is_some() {
            specs.push("can".into());
        }
    }
    let mut x = XcpIfData {
        events: leafhil::xcp::daq::loop_events(model.step_ns()),
        udp: None,
        can: None,
    };
    for spec in &specs {
        match transport(spec)? {
            Transport::Udp(addr) => {
                let at = resolve(spec, addr)?;
                if at.port() == 0 {
                    return Err(bad_spec(
                        spec,
                        "port 0 is chosen when the slave starts: name the port `run --xcp` \
                         binds, or upload the A2L from the running slave (GET_ID type 4 names \
                         the port it took)",
                    ));
                }
                x.udp = Some(udp_if(at));
            }
            Transport::Can(iface) => {
                let c = can_table(&hil, spec)?;
                x.can = Some(can_if(c, &hil, iface.is_none() && c.on_rig_bus()));
            }
        }
    }
    let text = a2l_text(&hil, model.as_ref(), &x)?;
    match &a.output {
        Some(p) => std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}

/// `addr` of `spec` as one socket address (`127.0.0.1:5555`, `localhost:5555`).
fn resolve(spec: &str, addr: &str) -> anyhow::Result<SocketAddr> {
    use std::net::ToSocketAddrs;
    let bad = |reason: String| bad_spec(spec, &reason);
    addr.to_socket_addrs()
        .map_err(|e| bad(format!("`{addr}` is not ADDR:PORT ({e})")))?
        .next()
        .ok_or_else(|| bad(format!("`{addr}` names no address")))
}

/// Where `--xcp` puts the slave.
enum Transport<'a> {
    Udp(&'a str),
    Can(Option<&'a str>),
}

fn transport(spec: &str) -> anyhow::Result<Transport<'_>> {
    if let Some(addr) = spec.strip_prefix("udp:") {
        return Ok(Transport::Udp(addr));
    }
    match spec.strip_prefix("can") {
        Some("") => Ok(Transport::Can(None)),
        Some(rest) => match rest.strip_prefix(':') {
            Some(iface) if !iface.is_empty() => Ok(Transport::Can(Some(iface))),
            _ => Err(bad_spec(spec, TRANSPORTS)),
        },
        None => Err(bad_spec(spec, TRANSPORTS)),
    }
}

/// What `--xcp` takes.
const TRANSPORTS: &str =
    "the transport is `udp:ADDR:PORT`, `can` (the rig's interface) or `can:IFACE`";

/// A `--xcp SPEC` the command line cannot take, and why.
fn bad_spec(spec: &str, reason: &str) -> anyhow::Error {
    anyhow::anyhow!("--xcp {spec}: {reason}")
}

/// Starts the slave on `spec` (`udp:ADDR:PORT`, `can`, `can:IFACE`) for `model`, the loop's,
/// whose bus is `rig_iface`; DAQ over `feed`; the loop's `clients` handles.
pub fn start(
    (spec, readonly): (&str, bool),
    hil: &HilConfig,
    model: &dyn Model,
    rig_iface: &str,
    clients: LoopClients,
    feed: FeedReader,
) -> anyhow::Result<Xcp> {
    let LoopClients {
        reader,
        tuner,
        loop_cpu,
        stop,
    } = clients;
    let x = &hil.spec.xcp;
    let events = leafhil::xcp::daq::loop_events(model.step_ns());
    // The transport, ready before the A2L that names it is built (UDP's port 0 resolved).
    let ready = match transport(spec)? {
        Transport::Udp(addr) => Ready::Udp(udp::bind(addr)?),
        Transport::Can(iface) => {
            let c = can_table(hil, spec)?;
            let iface = iface.or(c.iface.as_deref()).unwrap_or(rig_iface);
            if iface == "sim" {
                return Err(bad_spec(
                    spec,
                    "XCP on CAN needs a kernel CAN interface (`--iface vcan0`, or `--xcp \
                     can:IFACE`): no master can reach the in-process bus",
                ));
            }
            Ready::Can(c, iface)
        }
    };
    // The A2L a master uploads describes the transport it came by, and only that one.
    let (max_cto, max_dto, ifdata) = match &ready {
        Ready::Udp(b) => (
            udp::MAX_CTO,
            udp::MAX_DTO,
            XcpIfData {
                events: events.clone(),
                udp: Some(udp_if(b.addr)),
                can: None,
            },
        ),
        Ready::Can(c, iface) => (
            c.max_dlc,
            u16::from(c.max_dlc),
            XcpIfData {
                events: events.clone(),
                udp: None,
                can: Some(can_if(c, hil, *iface == rig_iface)),
            },
        ),
    };
    let a2l = a2l_text(hil, model, &ifdata)?.into_bytes();
    let info = SlaveInfo {
        max_cto,
        max_dto,
        ascii_id: format!("leafhil {}", hil.model_path.display()),
        a2l_name: A2L_NAME.into(),
        secret: x.secret.as_ref().map(|s| s.as_bytes().to_vec()),
        protect_daq: x.protect_daq,
        events,
        daq_budget_per_s: match &ready {
            Ready::Can(c, _) => Some(c.daq_frames_per_s),
            Ready::Udp(_) => None,
        },
        a2l_at: u32::try_from(a2l.len())
            .ok()
            .filter(|n| *n > 0)
            .map(|n| (0, A2L, n)),
    };
    let mem = LoopMemory::new(reader, tuner, a2l, readonly)
        .with_daq(feed.layout(), feed.clock())
        .with_max_write(usize::from(max_cto).saturating_sub(2));
    let locked = info.secret.is_some();
    let slave = Slave::new(info, leafhil::xcp::kernel_seeds());
    let how = if readonly {
        " (read-only)"
    } else if locked {
        " (calibration locked: seed and key)"
    } else {
        ""
    };
    match ready {
        Ready::Can(c, iface) => {
            let bus = leafhil::can::open_bus(iface, c.fd)?;
            let split = XcpCanConfig::split;
            let ct = CanTransport {
                master: split(c.master_id),
                slave: split(c.slave_id),
                broadcast: c.broadcast_id.map(split),
                fd: c.fd,
                max_dlc: c.max_dlc,
                pad: c.pad,
            };
            let server = CanServer::start(bus, ct, slave, mem, Some(feed), loop_cpu, stop)?;
            eprintln!(
                "leafhil xcp: can://{iface} (master {:#X}, slave {:#X}{}, {} bytes a frame){how}",
                c.master_id,
                c.slave_id,
                if c.fd { ", CAN FD" } else { "" },
                c.max_dlc
            );
            Ok(Xcp::Can(server, iface.to_string()))
        }
        Ready::Udp(bound) => {
            let server = bound.serve(slave, mem, Some(feed), loop_cpu, stop)?;
            eprintln!("leafhil xcp: udp://{}{how}", server.addr);
            if !server.addr.ip().is_loopback() {
                eprintln!(
                    "warning: the XCP slave listens on {}, beyond this machine: anyone who can \
                     reach it measures the run{}",
                    server.addr,
                    if readonly {
                        ""
                    } else if locked {
                        ", and with the key can change its tunables"
                    } else {
                        " and can change its tunables, and with them what the actuators do"
                    }
                );
            }
            Ok(Xcp::Udp(server))
        }
    }
}

/// A transport opened (UDP bound) or chosen (CAN: its table and interface), not served yet.
enum Ready<'h> {
    Udp(udp::Bound),
    Can(&'h XcpCanConfig, &'h str),
}
