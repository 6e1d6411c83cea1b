//! The rig controller's side: stimuli (load cases, traces), the player that sends them as rig
//! command frames tick by tick, and the records of runs.
//!
//! Owns what a rig would command and what was observed. It talks to the emulator only over a
//! [`crate::can::Bus`], as a real bench controller does; it never steps the model itself
//! (except `verify`, which recomputes a recorded run offline).

pub mod columns;
pub mod export;
pub mod loadcase;
pub mod measured;
pub mod record;
pub mod rig;
pub mod road;
pub mod rpc;
pub mod session;
pub mod trace;
