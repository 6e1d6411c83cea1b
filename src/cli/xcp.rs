//! `leafhil run --xcp TRANSPORT`: the XCP slave beside the loop, on the run's snapshots and
//! its tuner. Owns parsing the transport, printing the address, and the warning for an
//! address beyond this machine; the protocol is [`leafhil::xcp`].

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use leafhil::config::hil::HilConfig;
use leafhil::model::Model;
use leafhil::rt::LoopClients;
use leafhil::rt::feed::FeedReader;
use leafhil::xcp::a2l::ifdata::XcpIfData;
use leafhil::xcp::slave::{self, Running, Setup, Transport, a2l_text, can_if, can_table, udp_if};

/// A running slave, on one transport.
pub struct Xcp(Running);

impl Xcp {
    /// Waits for the slave's thread (it ends with the run) and says what it did.
    pub fn join(self) {
        let (slave, transport) = match self.0 {
            Running::Udp(s) => match s.join() {
                Some((slave, u)) => (
                    slave,
                    format!(
                        "{} datagrams in ({} malformed), {} out ({} failed)",
                        u.datagrams, u.garbage, u.sent, u.send_errors
                    ),
                ),
                None => return,
            },
            Running::Can(s, iface) => match s.join() {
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

/// `leafhil a2l`'s UDP transport when none is named: XCP's registered port on this machine.
const DEFAULT_UDP: &str = "udp:127.0.0.1:5555";

/// Writes the A2L of a HIL config's model.
pub fn a2l(a: A2lArgs) -> anyhow::Result<()> {
    let hil = leafhil::config::hil::load(&a.config)?;
    let model = hil.model()?;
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
        match Transport::parse(spec)? {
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

/// A `--xcp SPEC` the command line cannot take, and why.
fn bad_spec(spec: &str, reason: &str) -> anyhow::Error {
    anyhow::anyhow!("--xcp {spec}: {reason}")
}

/// Starts the slave on `spec` (`udp:ADDR:PORT`, `can`, `can:IFACE`) for `model`, the loop's,
/// whose bus is `rig_iface`; DAQ over `feed`; the loop's `clients` handles. Says where it
/// listens, and warns of an address beyond this machine.
pub fn start(
    (spec, readonly): (&str, bool),
    hil: &HilConfig,
    model: &dyn Model,
    rig_iface: &str,
    clients: LoopClients,
    feed: FeedReader,
) -> anyhow::Result<Xcp> {
    let running = slave::start(Setup {
        spec,
        readonly,
        hil,
        model,
        rig_iface,
        clients,
        feed,
    })
    .with_context(|| format!("--xcp {spec}"))?;
    let locked = hil.spec.xcp.secret.is_some();
    let how = if readonly {
        " (read-only)"
    } else if locked {
        " (calibration locked: seed and key)"
    } else {
        ""
    };
    match &running {
        Running::Can(_, iface) => {
            if let Some(c) = &hil.spec.xcp.can {
                eprintln!(
                    "leafhil xcp: can://{iface} (master {:#X}, slave {:#X}{}, {} bytes a frame){how}",
                    c.master_id,
                    c.slave_id,
                    if c.fd { ", CAN FD" } else { "" },
                    c.max_dlc
                );
            }
        }
        Running::Udp(server) => {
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
        }
    }
    Ok(Xcp(running))
}
