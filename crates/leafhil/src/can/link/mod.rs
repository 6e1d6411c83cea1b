//! The CAN link itself, as the kernel describes it over rtnetlink: up or down, bitrate and
//! sample point, CAN FD data bitrate, controller state and error counters, bus-off count,
//! `restart-ms`, `txqueuelen`, driver — and what a HIL config needs of it.
//!
//! Three rooms: this module holds the link's vocabulary ([`LinkInfo`] and its parts, read from
//! the kernel's structs); `netlink` the wire format (the `RTM_GETLINK` request, the parser of
//! its answer, the query); [`mod@check`] the comparison with a [`Need`] and the fixes it proposes.
//! The parser is a pure function over the bytes of a netlink datagram, so it is tested against
//! messages laid out as the kernel's CAN driver layer writes them
//! (`drivers/net/can/dev/netlink.c`: `can_fill_info`, `can_fill_xstats`) without hardware.
//! A query is several syscalls: it must never run on the real-time thread (the bus's link
//! watcher and the command line call it).

pub mod check;
mod netlink;

pub use check::{
    DEFAULT_DATA_BITRATE, DEFAULT_RESTART_MS, Finding, LinkVerdict, Need, QUEUE_BRIDGE_MS,
    Severity, check, describe, queue_needed,
};
pub use netlink::{parse_answer, query, request};

use serde::Serialize;
use thiserror::Error;

/// Why a link could not be read.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The kernel knows no interface of that name (`ENODEV`).
    #[error("no network interface {iface}")]
    NoSuchDevice {
        /// The interface asked for.
        iface: String,
    },
    /// The netlink socket failed (open, send or receive).
    #[error("netlink query of {iface}: {cause}")]
    Io {
        /// The interface asked for.
        iface: String,
        /// The system call's error.
        cause: std::io::Error,
    },
    /// The answer does not parse as `RTM_NEWLINK` attributes.
    #[error("netlink answer for {iface} is malformed: {what}")]
    Malformed {
        /// The interface asked for.
        iface: String,
        /// What in the answer is wrong.
        what: &'static str,
    },
}

/// `struct can_bittiming` (linux/can/netlink.h).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct BitTiming {
    /// [bit/s]; 0 when the link has not been given one.
    pub bitrate: u32,
    /// Sample point [‰] (the kernel's "tenths of a percent").
    pub sample_point_permille: u32,
    /// Time quantum \[ns\].
    pub tq_ns: u32,
    /// Propagation segment \[tq\].
    pub prop_seg: u32,
    /// Phase segment 1 \[tq\].
    pub phase_seg1: u32,
    /// Phase segment 2 \[tq\].
    pub phase_seg2: u32,
    /// Synchronisation jump width \[tq\].
    pub sjw: u32,
    /// Bitrate prescaler.
    pub brp: u32,
}

/// `enum can_state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CanState {
    /// Both error counters below 96: the controller takes part in the bus.
    ErrorActive,
    /// An error counter at 96 or above.
    ErrorWarning,
    /// An error counter at 128 or above: the controller sends passive error flags only.
    ErrorPassive,
    /// The transmit error counter passed 255: the controller is off the bus until restarted.
    BusOff,
    /// The interface is down.
    Stopped,
    /// The controller sleeps (low-power mode).
    Sleeping,
}

impl CanState {
    /// The state of the kernel's `enum can_state` value `v`; `None` for a value it does not define.
    pub fn from_code(v: u32) -> Option<Self> {
        Some(match v {
            0 => CanState::ErrorActive,
            1 => CanState::ErrorWarning,
            2 => CanState::ErrorPassive,
            3 => CanState::BusOff,
            4 => CanState::Stopped,
            5 => CanState::Sleeping,
            _ => return None,
        })
    }
    /// The code `EMU_DIAG.CAN_STATE` carries: 0 active, 1 warning, 2 passive, 3 bus-off or not
    /// on the bus (stopped, sleeping).
    pub(crate) fn diag_code(self) -> u8 {
        match self {
            CanState::ErrorActive => 0,
            CanState::ErrorWarning => 1,
            CanState::ErrorPassive => 2,
            CanState::BusOff | CanState::Stopped | CanState::Sleeping => 3,
        }
    }
    /// The name `ip -details link` prints for the state.
    pub fn name(self) -> &'static str {
        match self {
            CanState::ErrorActive => "error-active",
            CanState::ErrorWarning => "error-warning",
            CanState::ErrorPassive => "error-passive",
            CanState::BusOff => "bus-off",
            CanState::Stopped => "stopped",
            CanState::Sleeping => "sleeping",
        }
    }
}

/// The state an error frame reports (linux/can/error.h), if it reports one: the `class`
/// bits of its ID and its payload (`data[1]` carries the controller status).
pub(crate) fn state_from_error_frame(class: u32, data: &[u8]) -> Option<CanState> {
    const CAN_ERR_CRTL: u32 = 0x004;
    const CAN_ERR_BUSOFF: u32 = 0x040;
    const CAN_ERR_RESTARTED: u32 = 0x100;
    const CRTL_WARNING: u8 = 0x04 | 0x08; // RX_WARNING | TX_WARNING
    const CRTL_PASSIVE: u8 = 0x10 | 0x20; // RX_PASSIVE | TX_PASSIVE
    const CRTL_ACTIVE: u8 = 0x40;
    if class & CAN_ERR_BUSOFF != 0 {
        return Some(CanState::BusOff);
    }
    if class & CAN_ERR_CRTL != 0 {
        let st = data.get(1).copied().unwrap_or(0);
        if st & CRTL_PASSIVE != 0 {
            return Some(CanState::ErrorPassive);
        }
        if st & CRTL_WARNING != 0 {
            return Some(CanState::ErrorWarning);
        }
        if st & CRTL_ACTIVE != 0 {
            return Some(CanState::ErrorActive);
        }
    }
    if class & CAN_ERR_RESTARTED != 0 {
        return Some(CanState::ErrorActive);
    }
    None
}

/// `struct can_device_stats`: counts since the driver was loaded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DeviceStats {
    /// Bus errors (bit, stuff, form, CRC, ACK).
    pub bus_error: u32,
    /// Changes into error-warning.
    pub error_warning: u32,
    /// Changes into error-passive.
    pub error_passive: u32,
    /// Changes into bus-off.
    pub bus_off: u32,
    /// Arbitrations lost.
    pub arbitration_lost: u32,
    /// Restarts after bus-off.
    pub restarts: u32,
}

/// What a real CAN controller's driver reports (`IFLA_INFO_DATA` of kind `can`).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct CanParams {
    /// Nominal (arbitration) bit timing.
    pub bittiming: Option<BitTiming>,
    /// CAN FD data-phase bit timing, on a controller that has one.
    pub data_bittiming: Option<BitTiming>,
    /// Controller name from its bit-timing constants (`mcp251x`, `sja1000`, …).
    pub controller: Option<String>,
    /// Controller clock \[Hz\].
    pub clock_hz: Option<u32>,
    /// Controller state.
    pub state: Option<CanState>,
    /// `CAN_CTRLMODE_*` flags set.
    pub ctrlmode: Option<u32>,
    /// 0: a bus-off controller stays off until restarted by hand.
    pub restart_ms: Option<u32>,
    /// Transmit error counter.
    pub tx_errors: Option<u16>,
    /// Receive error counter.
    pub rx_errors: Option<u16>,
    /// Counts since the driver was loaded (`IFLA_INFO_XSTATS`).
    pub stats: Option<DeviceStats>,
}

/// `CAN_CTRLMODE_FD`: the controller sends and receives CAN FD frames.
pub(crate) const CAN_CTRLMODE_FD: u32 = 0x20;
/// `CAN_CTRLMODE_LISTENONLY`: the controller never sends, not even an ACK.
pub(crate) const CAN_CTRLMODE_LISTENONLY: u32 = 0x02;
/// `CANFD_MTU`: a link that carries CAN FD frames.
pub const CANFD_MTU: u32 = 72;

/// One interface as `RTM_NEWLINK` describes it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct LinkInfo {
    /// Interface name (`can0`, `vcan0`).
    pub name: String,
    /// Interface index (`if_nametoindex`).
    pub index: i32,
    /// Administratively up (`IFF_UP`).
    pub up: bool,
    /// Carrier: the driver says the link works (`IFF_LOWER_UP`).
    pub lower_up: bool,
    /// `IFLA_MTU` \[bytes\]: 16 for classic CAN, 72 ([`CANFD_MTU`]) for CAN FD.
    pub mtu: Option<u32>,
    /// `IFLA_TXQLEN` \[frames\]: the queue in front of the driver.
    pub txqueuelen: Option<u32>,
    /// `IFLA_INFO_KIND`: `can` for a real controller, `vcan`, `vxcan`.
    pub kind: Option<String>,
    /// What a real controller's driver reports; `None` for a virtual link.
    pub can: Option<CanParams>,
    /// Kernel driver bound to the device (`/sys/class/net/IFACE/device/driver`).
    pub driver: Option<String>,
}

impl LinkInfo {
    /// A software link: no bitrate, no controller, frames looped back at once.
    pub fn is_virtual(&self) -> bool {
        matches!(self.kind.as_deref(), Some("vcan") | Some("vxcan"))
    }
    /// The controller state, where the driver reports one.
    pub fn state(&self) -> Option<CanState> {
        self.can.as_ref().and_then(|c| c.state)
    }
}

#[cfg(test)]
mod tests;
