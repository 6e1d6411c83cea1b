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

#![forbid(unsafe_code)]

pub mod blf;
pub mod mf4;
pub mod rpc3;
pub mod time;

/// A field read whole from the file, or why not: the file ended (`Eof`, with the message the
/// formats share) or the system failed (`Io`); each format's error takes it `From` this.
pub(crate) enum Short {
    /// The file ended inside the field.
    Eof {
        /// Where it ended \[bytes from the file's start\].
        offset: u64,
        /// `truncated: the file ends N bytes into WHAT of M bytes`.
        reason: String,
    },
    /// The read failed.
    Io {
        /// Where \[bytes from the file's start\].
        offset: u64,
        /// The operating system's error.
        cause: std::io::Error,
    },
}

/// Fills `buf` from `r`, whose next byte is the file's byte `at`; `what` names the field.
pub(crate) fn read_exact_at(
    r: &mut impl std::io::Read,
    buf: &mut [u8],
    at: u64,
    what: &str,
) -> Result<(), Short> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => {
                return Err(Short::Eof {
                    offset: at + got as u64,
                    reason: format!(
                        "truncated: the file ends {got} bytes into {what} of {} bytes",
                        buf.len()
                    ),
                });
            }
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(cause) => {
                return Err(Short::Io {
                    offset: at + got as u64,
                    cause,
                });
            }
        }
    }
    Ok(())
}
