//! `leafhil run --xcp TRANSPORT`: the XCP slave beside the loop, on the run's snapshots and
//! its tuner. Owns parsing the transport, printing the address, and the warning for an
//! address beyond this machine; the protocol is [`leafhil::xcp`].

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use leafhil::config::hil::HilConfig;
use leafhil::model::Model;
use leafhil::rt::feed::FeedReader;
use leafhil::rt::requests::Tuner;
use leafhil::rt::tap::TapReader;
use leafhil::xcp::XcpError;
use leafhil::xcp::can::{CanServer, CanTransport};
use leafhil::xcp::memory::{A2L, LoopMemory};
use leafhil::xcp::protocol::{Slave, SlaveInfo};
use leafhil::xcp::udp::UdpServer;

/// Largest command and response packet on UDP \[bytes\].
const UDP_MAX_CTO: u8 = 255;
/// Largest data packet on UDP \[bytes\]: one Ethernet frame's payload with room for the IP,
/// UDP and XCP headers.
const UDP_MAX_DTO: u16 = 1400;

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
}

/// The MODULE's name, which `GET_ID` type 1 reports.
const A2L_NAME: &str = "leafhil";

/// The A2L text of `hil`'s model as the slave maps it.
fn a2l_text(hil: &HilConfig, model: &dyn Model) -> anyhow::Result<String> {
    let map = hil.emulator_map(model, model.step_ns())?;
    let runtime = leafhil::rt::hil::runtime_names(map.rx_names());
    Ok(leafhil::xcp::a2l::text(
        A2L_NAME,
        &format!("leafhil XCP slave: {}", hil.model_path.display()),
        model,
        &runtime,
    ))
}

/// Writes the A2L of a HIL config's model.
pub fn a2l(a: A2lArgs) -> anyhow::Result<()> {
    let hil = leafhil::config::hil::load(&a.config)?;
    let model = leafhil::config::load(&hil.model_path)?.into_model();
    let text = a2l_text(&hil, model.as_ref())?;
    match &a.output {
        Some(p) => std::fs::write(p, &text).with_context(|| format!("writing {}", p.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}

/// Where `--xcp` puts the slave.
enum Transport<'a> {
    Udp(&'a str),
    Can(Option<&'a str>),
}

fn transport(spec: &str) -> Result<Transport<'_>, XcpError> {
    if let Some(addr) = spec.strip_prefix("udp:") {
        return Ok(Transport::Udp(addr));
    }
    match spec.strip_prefix("can") {
        Some("") => Ok(Transport::Can(None)),
        Some(rest) => match rest.strip_prefix(':') {
            Some(iface) if !iface.is_empty() => Ok(Transport::Can(Some(iface))),
            _ => Err(bad_spec(spec)),
        },
        None => Err(bad_spec(spec)),
    }
}

fn bad_spec(spec: &str) -> XcpError {
    XcpError::Spec {
        spec: spec.to_string(),
        reason: "the transport is `udp:ADDR:PORT`, `can` (the rig's interface) or `can:IFACE`"
            .into(),
    }
}

/// Starts the slave on `spec` (`udp:ADDR:PORT`, `can`, `can:IFACE`) for `model`, the loop's,
/// whose bus is `rig_iface`; DAQ over `feed`.
#[allow(clippy::too_many_arguments)]
pub fn start(
    spec: &str,
    readonly: bool,
    hil: &HilConfig,
    model: &dyn Model,
    rig_iface: &str,
    reader: Arc<Mutex<TapReader>>,
    tuner: Tuner,
    feed: FeedReader,
    loop_cpu: Option<usize>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<Xcp> {
    let t = transport(spec)?;
    let x = &hil.spec.xcp;
    // XCP on CAN: its table, and the interface (the rig's unless named).
    let can = match t {
        Transport::Udp(_) => None,
        Transport::Can(iface) => {
            let c = x.can.as_ref().ok_or_else(|| XcpError::Spec {
                spec: spec.to_string(),
                reason: format!(
                    "XCP on CAN needs its IDs: add an `[xcp.can]` table (master_id, slave_id) \
                     to {}",
                    hil.file.display()
                ),
            })?;
            let iface = iface.or(c.iface.as_deref()).unwrap_or(rig_iface);
            if iface == "sim" {
                return Err(XcpError::Spec {
                    spec: spec.to_string(),
                    reason: "XCP on CAN needs a kernel CAN interface (`--iface vcan0`, or \
                             `--xcp can:IFACE`): no master can reach the in-process bus"
                        .into(),
                }
                .into());
            }
            Some((c, iface))
        }
    };
    let (max_cto, max_dto) = match can {
        Some((c, _)) => (c.max_dlc, u16::from(c.max_dlc)),
        None => (UDP_MAX_CTO, UDP_MAX_DTO),
    };
    let a2l = a2l_text(hil, model)?.into_bytes();
    let info = SlaveInfo {
        max_cto,
        max_dto,
        ascii_id: format!("leafhil {}", hil.model_path.display()),
        a2l_name: A2L_NAME.into(),
        secret: x.secret.as_ref().map(|s| s.as_bytes().to_vec()),
        protect_daq: x.protect_daq,
        events: leafhil::xcp::daq::loop_events(model.step_ns()),
        daq_budget_per_s: can.map(|(c, _)| c.daq_frames_per_s),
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
    match (t, can) {
        (_, Some((c, iface))) => {
            let bus = crate::cli::run::open_bus(iface, c.fd)?;
            let split = leafhil::config::hil::XcpCanConfig::split;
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
        (Transport::Udp(addr), None) => {
            let server = UdpServer::start(addr, slave, mem, Some(feed), loop_cpu, stop)?;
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
        (Transport::Can(_), None) => Err(bad_spec(spec).into()),
    }
}
