//! The bus seam: a non-blocking send and receive over [`Frame`]s, with counters. Errors
//! carry the interface name as a shared `Arc<str>`, so the loop's error path allocates
//! nothing.

use std::sync::Arc;

use thiserror::Error;

use super::Frame;
use super::link::CanState;

/// Why a bus call failed; every variant names the interface.
#[derive(Debug, Error)]
pub enum BusError {
    /// The socket could not be opened or bound (no such interface, no CAN support).
    #[error("cannot open CAN interface {iface}: {cause}")]
    Open {
        /// The interface.
        iface: Arc<str>,
        /// The system call's error.
        cause: std::io::Error,
    },
    /// The interface went down (`ENETDOWN`): the link watcher brings it back.
    #[error("CAN interface {iface} is down: {cause}")]
    Down {
        /// The interface.
        iface: Arc<str>,
        /// The system call's error.
        cause: std::io::Error,
    },
    /// Any other read or write failure.
    #[error("CAN I/O on {iface}: {cause}")]
    Io {
        /// The interface.
        iface: Arc<str>,
        /// The system call's error.
        cause: std::io::Error,
    },
}

/// The bus-off class bit of an error frame (linux/can/error.h `CAN_ERR_BUSOFF`).
pub(crate) const CAN_ERR_BUSOFF: u32 = 0x040;

/// Error frames by cause (linux/can/error.h classes), and what the backend dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct BusStats {
    /// Frames sent.
    pub tx_frames: u64,
    /// Data frames received.
    pub rx_frames: u64,
    /// Frames the backend could not queue (transmit buffer full, peer queue full).
    pub tx_dropped: u64,
    /// `CAN_ERR_TX_TIMEOUT`: a send timed out in the driver.
    pub err_tx_timeout: u64,
    /// `CAN_ERR_LOSTARB`: arbitration lost.
    pub err_lost_arbitration: u64,
    /// `CAN_ERR_CRTL`: controller problems (error-warning, error-passive, overflows).
    pub err_controller: u64,
    /// `CAN_ERR_PROT`: protocol violations (bit, form, stuff errors).
    pub err_protocol: u64,
    /// `CAN_ERR_TRX`: transceiver status.
    pub err_transceiver: u64,
    /// `CAN_ERR_ACK`: no one acknowledged a frame (alone on the bus, or the rig is off).
    pub err_no_ack: u64,
    /// `CAN_ERR_BUSOFF`: the controller went bus-off.
    pub err_bus_off: u64,
    /// `CAN_ERR_BUSERROR`: bus errors.
    pub err_bus_error: u64,
    /// `CAN_ERR_RESTARTED`: the controller restarted after bus-off.
    pub err_restarted: u64,
    /// Remote (RTR) frames received: they carry no signals and are read and counted.
    pub rx_remote: u64,
    /// Error frames received (by class above).
    pub rx_error_frames: u64,
    /// Times the interface was reopened after going down.
    pub reopens: u64,
    /// Frames the kernel dropped because this endpoint's receive queue was full
    /// (SO_RXQ_OVFL): data the rig sent that never reached the loop.
    pub kernel_drops: u64,
    /// The controller's state as last reported (error frames, netlink); `None` on a link
    /// that has no controller (vcan, the in-process bus) or before any report.
    pub controller: Option<CanState>,
    /// Times the controller state changed.
    pub controller_changes: u64,
}

impl BusStats {
    /// Takes a state report; counts a change.
    pub(crate) fn set_controller(&mut self, s: CanState) {
        if self.controller != Some(s) {
            if self.controller.is_some() {
                self.controller_changes += 1;
            }
            self.controller = Some(s);
        }
    }

    /// Counts an error frame by its class bits.
    pub(crate) fn count_error_class(&mut self, class: u32) {
        let pairs: [(u32, &mut u64); 9] = [
            (0x001, &mut self.err_tx_timeout),
            (0x002, &mut self.err_lost_arbitration),
            (0x004, &mut self.err_controller),
            (0x008, &mut self.err_protocol),
            (0x010, &mut self.err_transceiver),
            (0x020, &mut self.err_no_ack),
            (CAN_ERR_BUSOFF, &mut self.err_bus_off),
            (0x080, &mut self.err_bus_error),
            (0x100, &mut self.err_restarted),
        ];
        for (bit, c) in pairs {
            if class & bit != 0 {
                *c += 1;
            }
        }
    }
}

/// What became of a frame handed to [`Bus::send`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    /// The kernel (or the in-process wire) took it.
    Queued,
    /// The transmit queue was full (`ENOBUFS`, would-block): dropped and counted, never
    /// waited for.
    Dropped,
}

/// One read from the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// A data frame.
    Data(Frame),
    /// A remote, error or otherwise signal-less frame, counted in [`BusStats`]: returned so
    /// the reader counts it against its per-cycle budget (a flood of them cannot hold the
    /// loop inside one call).
    Other,
}

/// A CAN bus endpoint. Every call returns at once: the loop must never block on the bus.
pub trait Bus: Send {
    /// Queues a frame; a full queue is [`Sent::Dropped`] rather than a wait.
    fn send(&mut self, frame: &Frame) -> Result<Sent, BusError>;
    /// The next frame read, or `None` if nothing is waiting.
    fn recv(&mut self) -> Result<Option<Received>, BusError>;
    /// The next data frame, skipping others (for readers without a per-cycle budget).
    fn try_recv(&mut self) -> Result<Option<Frame>, BusError> {
        loop {
            match self.recv()? {
                Some(Received::Data(f)) => return Ok(Some(f)),
                Some(Received::Other) => continue,
                None => return Ok(None),
            }
        }
    }
    /// The counters since the endpoint was opened.
    fn stats(&self) -> BusStats;
    /// Tries to bring the endpoint back after an error; `Ok(true)` if it is up again.
    fn reopen(&mut self) -> Result<bool, BusError>;
    /// The interface's name (`vcan0`, `sim`).
    fn name(&self) -> &str;
}
