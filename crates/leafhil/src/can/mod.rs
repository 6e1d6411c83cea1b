//! CAN I/O: frames, the DBC signal map, AUTOSAR-style E2E protection and the bus backends.
//!
//! Owns everything that touches bits on the wire. It knows nothing about springs: it moves
//! numbers between frames and named ports. It must not read clocks (timestamps arrive on
//! frames or are handed in) and nothing on its per-cycle path allocates or blocks.

mod bus;
pub mod dbc;
pub mod e2e;
pub mod frame;
pub mod link;
pub mod map;
pub mod sim;
pub mod socket;

pub use bus::{Bus, BusError, BusStats, Received, Sent};
pub use frame::{Frame, FrameError};

/// The bus an interface name names: `sim`, a node of a fresh in-process bus (1024 frames of
/// queue); any other name, a SocketCAN socket on that interface — CAN FD where `fd`.
pub fn open_bus(iface: &str, fd: bool) -> Result<Box<dyn Bus>, BusError> {
    if iface == "sim" {
        let mut nodes = sim::bus(1, 1024);
        Ok(Box::new(nodes.remove(0)))
    } else if fd {
        Ok(Box::new(socket::SocketCanBus::open_fd(iface)?))
    } else {
        Ok(Box::new(socket::SocketCanBus::open(iface)?))
    }
}
