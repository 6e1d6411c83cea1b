//! The XCP slave assembled beside a running loop, as an integrator embedding the library
//! starts it: the transport parsed and opened, the A2L that describes it built, the slave's
//! memory over the loop's snapshots, tuner and DAQ feed, served on its own thread.
//!
//! Owns the assembly; the protocol is [`super::protocol`], the wire [`super::udp`] and
//! [`super::can`]. Must not print: what the caller says about the slave is the caller's.

use std::net::SocketAddr;

use super::XcpError;
use super::a2l::ifdata::{CanIf, UdpHost, UdpIf, XcpIfData};
use super::can::{CanServer, CanTransport};
use super::memory::{A2L, LoopMemory};
use super::protocol::{Slave, SlaveInfo};
use super::udp::{self, UdpServer};
use crate::config::hil::{HilConfig, XcpCanConfig};
use crate::model::Model;
use crate::rt::LoopClients;
use crate::rt::feed::FeedReader;

/// The MODULE's name in the A2L, which `GET_ID` type 1 reports.
pub(crate) const A2L_NAME: &str = "leafhil";

/// What the transport text takes, for its errors.
const TRANSPORTS: &str =
    "the transport is `udp:ADDR:PORT`, `can` (the rig's interface) or `can:IFACE`";

/// Where the slave is served.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport<'a> {
    /// XCP on Ethernet over UDP, bound to `ADDR:PORT` (port 0: one the kernel chooses).
    Udp(&'a str),
    /// XCP on CAN: on the interface named, else `[xcp.can]`'s, else the rig's.
    Can(Option<&'a str>),
}

impl<'a> Transport<'a> {
    /// `udp:ADDR:PORT`, `can` or `can:IFACE`.
    pub fn parse(spec: &'a str) -> Result<Self, XcpError> {
        if let Some(addr) = spec.strip_prefix("udp:") {
            return Ok(Self::Udp(addr));
        }
        match spec.strip_prefix("can") {
            Some("") => Ok(Self::Can(None)),
            Some(rest) => match rest.strip_prefix(':') {
                Some(iface) if !iface.is_empty() => Ok(Self::Can(Some(iface))),
                _ => Err(bad(spec, TRANSPORTS)),
            },
            None => Err(bad(spec, TRANSPORTS)),
        }
    }
}

/// A transport `spec` that cannot be served, and why.
fn bad(spec: &str, reason: &str) -> XcpError {
    XcpError::Transport {
        spec: spec.to_string(),
        reason: reason.to_string(),
    }
}

/// What the slave is started with.
pub struct Setup<'a> {
    /// The transport as given (`udp:ADDR:PORT`, `can`, `can:IFACE`), for errors.
    pub spec: &'a str,
    /// Measurement only: every write refused.
    pub readonly: bool,
    /// The HIL config (its `[xcp]` and `[xcp.can]` tables, its DBC for the A2L).
    pub hil: &'a HilConfig,
    /// The loop's model.
    pub model: &'a dyn Model,
    /// The rig's interface (`sim` for the in-process bus).
    pub rig_iface: &'a str,
    /// The loop's handles.
    pub clients: LoopClients,
    /// The loop's DAQ feed.
    pub feed: FeedReader,
}

/// A running slave, on one transport.
pub enum Running {
    /// XCP on Ethernet over UDP.
    Udp(UdpServer),
    /// XCP on CAN, on the interface named.
    Can(CanServer, String),
}

/// A transport opened (UDP bound) or chosen (CAN: its table and interface), not served yet.
enum Ready<'h> {
    Udp(udp::Bound),
    Can(&'h XcpCanConfig, &'h str),
}

/// Starts the slave of `s`: the transport opened, the A2L built for it, served on its own
/// thread until the loop's stop flag.
pub fn start(s: Setup) -> Result<Running, XcpError> {
    let Setup {
        spec,
        readonly,
        hil,
        model,
        rig_iface,
        clients,
        feed,
    } = s;
    let events = super::daq::loop_events(model.step_ns());
    // The transport, ready before the A2L that names it is built (UDP's port 0 resolved).
    let ready = match Transport::parse(spec)? {
        Transport::Udp(addr) => Ready::Udp(udp::bind(addr)?),
        Transport::Can(iface) => {
            let c = can_table(hil, spec)?;
            let iface = iface.or(c.iface.as_deref()).unwrap_or(rig_iface);
            if iface == "sim" {
                return Err(bad(
                    spec,
                    "XCP on CAN needs a kernel CAN interface (the rig's, or `can:IFACE`): no \
                     master can reach the in-process bus",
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
    let daq_budget_per_s = match &ready {
        Ready::Can(c, _) => Some(c.daq_frames_per_s),
        Ready::Udp(_) => None,
    };
    let info = slave_info(hil, (max_cto, max_dto), events, daq_budget_per_s, a2l.len());
    let LoopClients {
        reader,
        tuner,
        loop_cpu,
        stop,
    } = clients;
    let mem = LoopMemory::new(reader, tuner, a2l, readonly)
        .with_daq(feed.layout(), feed.clock())
        .with_max_write(usize::from(max_cto).saturating_sub(2));
    let slave = Slave::new(info, super::kernel_seeds());
    match ready {
        Ready::Can(c, iface) => {
            let bus = crate::can::open_bus(iface, c.fd).map_err(|e| XcpError::Bus {
                iface: iface.to_string(),
                reason: e.to_string(),
            })?;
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
            Ok(Running::Can(server, iface.to_string()))
        }
        Ready::Udp(bound) => Ok(Running::Udp(bound.serve(
            slave,
            mem,
            Some(feed),
            loop_cpu,
            stop,
        )?)),
    }
}

/// What the slave says of itself: its packet sizes `(max_cto, max_dto)`, `[xcp]`'s key and
/// protection, the loop's `events`, the DAQ frame budget of XCP on CAN, and where its A2L of
/// `a2l_len` bytes is uploaded from.
fn slave_info(
    hil: &HilConfig,
    (max_cto, max_dto): (u8, u16),
    events: Vec<super::daq::EventChannel>,
    daq_budget_per_s: Option<f64>,
    a2l_len: usize,
) -> SlaveInfo {
    let x = &hil.spec.xcp;
    SlaveInfo {
        max_cto,
        max_dto,
        ascii_id: format!("leafhil {}", hil.model_path.display()),
        a2l_name: A2L_NAME.into(),
        secret: x.secret.as_ref().map(|s| s.as_bytes().to_vec()),
        protect_daq: x.protect_daq,
        events,
        daq_budget_per_s,
        a2l_at: u32::try_from(a2l_len)
            .ok()
            .filter(|n| *n > 0)
            .map(|n| (0, A2L, n)),
    }
}

/// The A2L text of `hil`'s model as the slave maps it, reached over `xcp`.
pub fn a2l_text(hil: &HilConfig, model: &dyn Model, xcp: &XcpIfData) -> Result<String, XcpError> {
    let map = hil
        .emulator_map(model, model.step_ns())
        .map_err(|e| XcpError::Map(e.to_string()))?;
    let runtime = crate::rt::hil::runtime_names(map.rx_names());
    Ok(super::a2l::text(
        A2L_NAME,
        &format!("leafhil XCP slave: {}", hil.model_path.display()),
        model,
        &runtime,
        xcp,
    ))
}

/// The A2L's XCP on UDP for a slave bound to `addr`: a master elsewhere reaches one bound to
/// every address by this machine's name.
pub fn udp_if(addr: SocketAddr) -> UdpIf {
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
pub fn can_if(c: &XcpCanConfig, hil: &HilConfig, on_rig_bus: bool) -> CanIf {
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

/// `[xcp.can]`, which XCP on CAN (transport `spec`) needs.
pub fn can_table<'h>(hil: &'h HilConfig, spec: &str) -> Result<&'h XcpCanConfig, XcpError> {
    hil.spec.xcp.can.as_ref().ok_or_else(|| {
        bad(
            spec,
            &format!(
                "XCP on CAN needs its IDs: add an `[xcp.can]` table (master_id, slave_id) to {}",
                hil.file.display()
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_transport_is_udp_or_can_and_anything_else_is_named() {
        assert_eq!(
            Transport::parse("udp:127.0.0.1:0").unwrap(),
            Transport::Udp("127.0.0.1:0")
        );
        assert_eq!(Transport::parse("can").unwrap(), Transport::Can(None));
        assert_eq!(
            Transport::parse("can:vcan1").unwrap(),
            Transport::Can(Some("vcan1"))
        );
        for bad in ["can:", "tcp:1.2.3.4:5", "canx", ""] {
            let e = Transport::parse(bad).unwrap_err().to_string();
            assert!(
                e.contains(&format!("`{bad}`")) && e.contains("udp:ADDR:PORT"),
                "{e}"
            );
        }
    }
}
