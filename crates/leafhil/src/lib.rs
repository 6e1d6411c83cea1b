//! leafhil: a real-time hardware-in-the-loop emulator of truck leaf-spring suspensions — the
//! library a rig integrator embeds.
//!
//! Rooms: [`model`] (the physics, its own crate `leafhil-model`: no I/O, no clock, no CAN),
//! [`can`] (frames, DBC, buses, the link), [`rt`] (the loop), [`replay`] (the rig's side,
//! records), [`config`] (files into models and maps), [`study`] (a design's task: a case played straight
//! into its model, or the bench). The command line, the console's web
//! server, progress bars and the report's plots live in the `leafhil` binary (the workspace's
//! root package), with `anyhow`: this library has none of them.

pub use leafhil_fit as fit;
pub use leafhil_model as model;

pub mod can;
pub mod config;
pub(crate) mod files;
pub use leafhil_model::num;
pub mod replay;
pub mod rt;
pub mod study;
pub mod xcp;
