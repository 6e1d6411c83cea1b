//! The real-time side: the 1 kHz loop, the clocks it runs on, real-time scheduling set-up,
//! the state machine with its watchdogs, and the jitter log.
//!
//! Owns time. It drives a [`crate::model::Model`] through its ports and a
//! [`crate::can::Bus`] through the [`crate::can::map::CanMap`]; it never knows which spring
//! it runs. Inside the loop nothing allocates, locks or blocks except the sleep and the CAN
//! calls; logging leaves the loop over a bounded channel that drops rather than waits.

pub mod clock;
pub mod fault;
pub mod feed;
pub mod hil;
pub mod histogram;
pub mod jitter;
pub mod requests;
pub mod sched;
pub mod status;
pub mod tap;

pub use clock::{Clock, MockClock, MonotonicClock, SpinClock};

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

/// What a client of a running loop (the operator's console, an XCP slave) holds: the loop's
/// snapshots, its tuner, the core it runs on (a client's threads keep off it) and the run's
/// stop flag. Cheap to clone: one for each client.
#[derive(Clone)]
pub struct LoopClients {
    /// The loop's snapshots, shared by every reader.
    pub reader: Arc<Mutex<tap::TapReader>>,
    /// Tuning requests into the loop, validated.
    pub tuner: requests::Tuner,
    /// The core the loop is pinned to, if it is.
    pub loop_cpu: Option<usize>,
    /// Set when the run ends; every client's thread ends with it.
    pub stop: Arc<AtomicBool>,
}
