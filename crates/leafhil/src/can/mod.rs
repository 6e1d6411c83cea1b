//! CAN I/O: frames, the DBC signal map, AUTOSAR-style E2E protection and the bus backends.
//!
//! Owns everything that touches bits on the wire. It knows nothing about springs: it moves
//! numbers between frames and named ports. It must not read clocks (timestamps arrive on
//! frames or are handed in) and nothing on its per-cycle path allocates or blocks.

pub mod bus;
pub mod dbc;
pub mod e2e;
pub mod frame;
pub mod link;
pub mod map;
pub mod sim;
pub mod socket;

pub use bus::{Bus, BusError, BusStats, Received, Sent};
pub use frame::{Frame, FrameError};
