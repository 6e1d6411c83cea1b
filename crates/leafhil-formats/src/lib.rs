//! The binary file formats the rest of a rig's software reads and writes, as leafhil speaks
//! them: [`blf`] (Vector's binary CAN log: zlib log containers of CAN and CAN FD objects),
//! [`rpc3`] (MTS RPC-III time histories: drive, response and `.tim` files of int16 or float
//! channels) and [`mf4`] (ASAM MDF 4.10 measurement files, with ASAM bus logging; written only).
//!
//! This crate owns the bytes and nothing else: no DBC, no model, no clock, no CAN socket. A
//! reader streams (one container or one data group in memory at a time), range-checks every
//! field it reads before it uses it, and names the byte offset of what is wrong; a writer
//! streams too and patches its header's counts at the end. Readers never panic on input:
//! the fuzz harness feeds them garbage.

#![deny(clippy::cast_possible_truncation, clippy::cast_sign_loss)]

pub mod blf;
pub mod mf4;
pub mod rpc3;
mod time;
