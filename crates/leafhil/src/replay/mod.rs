//! The rig controller's side: stimuli (load cases, traces), the player that sends them as rig
//! command frames tick by tick, and the records of runs.
//!
//! Owns what a rig would command and what was observed. It talks to the emulator only over a
//! [`crate::can::Bus`], as a real bench controller does; it never steps the model itself
//! (except `verify`, which recomputes a recorded run offline, and the plant's reference spring,
//! which measures the spring's own hysteresis on the motion the loop made).

pub mod columns;
pub mod export;
pub mod loadcase;
pub mod measured;
pub mod plant;
pub mod record;
pub mod rig;
pub mod road;
pub mod rpc;
pub mod session;
pub mod stimulus;
pub mod trace;
