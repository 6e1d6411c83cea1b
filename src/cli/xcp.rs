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
use leafhil::xcp::memory::{A2L, LoopMemory};
use leafhil::xcp::protocol::{Slave, SlaveInfo};
use leafhil::xcp::udp::UdpServer;

/// Largest command and response packet on UDP \[bytes\].
const UDP_MAX_CTO: u8 = 255;
/// Largest data packet on UDP \[bytes\]: one Ethernet frame's payload with room for the IP,
/// UDP and XCP headers.
const UDP_MAX_DTO: u16 = 1400;

/// A running slave.
pub struct Xcp {
    server: UdpServer,
}

impl Xcp {
    /// Waits for the slave's thread (it ends with the run) and says what it did.
    pub fn join(self) {
        if let Some((slave, udp)) = self.server.join() {
            let errors: u64 = slave.errors.iter().sum();
            eprintln!(
                "leafhil xcp: {} commands answered, {} errors, {} ignored before CONNECT, \
                 {} wrong keys; {} DTOs, {} overloads; {} datagrams in ({} malformed), {} out \
                 ({} failed)",
                slave.answered,
                errors,
                slave.ignored,
                slave.unlock_refused,
                slave.daq().dtos,
                slave.daq().overloads,
                udp.datagrams,
                udp.garbage,
                udp.sent,
                udp.send_errors
            );
        }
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

/// Starts the slave on `spec` (`udp:ADDR:PORT`) for `model`, the loop's; DAQ over `feed`.
#[allow(clippy::too_many_arguments)]
pub fn start(
    spec: &str,
    readonly: bool,
    hil: &HilConfig,
    model: &dyn Model,
    reader: Arc<Mutex<TapReader>>,
    tuner: Tuner,
    feed: FeedReader,
    loop_cpu: Option<usize>,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<Xcp> {
    let Some(addr) = spec.strip_prefix("udp:") else {
        return Err(XcpError::Spec {
            spec: spec.to_string(),
            reason: "the transport is `udp:ADDR:PORT` (XCP on CAN is not built yet)".into(),
        }
        .into());
    };
    let a2l = a2l_text(hil, model)?.into_bytes();
    let info = SlaveInfo {
        max_cto: UDP_MAX_CTO,
        max_dto: UDP_MAX_DTO,
        ascii_id: format!("leafhil {}", hil.model_path.display()),
        a2l_name: A2L_NAME.into(),
        secret: hil.spec.xcp.secret.as_ref().map(|s| s.as_bytes().to_vec()),
        protect_daq: hil.spec.xcp.protect_daq,
        events: leafhil::xcp::daq::loop_events(model.step_ns()),
        a2l_at: u32::try_from(a2l.len())
            .ok()
            .filter(|n| *n > 0)
            .map(|n| (0, A2L, n)),
    };
    let mem = LoopMemory::new(reader, tuner, a2l, readonly).with_daq(feed.layout(), feed.clock());
    let locked = info.secret.is_some();
    let slave = Slave::new(info, leafhil::xcp::kernel_seeds());
    let server = UdpServer::start(addr, slave, mem, Some(feed), loop_cpu, stop)?;
    eprintln!(
        "leafhil xcp: udp://{}{}",
        server.addr,
        if readonly {
            " (read-only)"
        } else if locked {
            " (calibration locked: seed and key)"
        } else {
            ""
        }
    );
    if !server.addr.ip().is_loopback() {
        eprintln!(
            "warning: the XCP slave listens on {}, beyond this machine: anyone who can reach it \
             measures the run{}",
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
    Ok(Xcp { server })
}
