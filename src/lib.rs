//! leafhil: a real-time hardware-in-the-loop emulator of truck leaf-spring suspensions.
//!
//! Rooms: [`model`] (pure physics), [`can`] (frames, DBC, buses, the link), [`rt`] (the loop),
//! [`replay`] (the rig's side, records), [`config`] (files into models and maps). The command
//! line lives in the binary (`src/main.rs`, `src/cli/`), with `anyhow`: the library has none.

pub mod can;
pub mod config;
pub mod files;
pub mod model;
pub mod replay;
pub mod rt;
