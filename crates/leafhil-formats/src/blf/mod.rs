//! Vector BLF (binary logging format), the CAN log CANoe, CANalyzer and python-can write: a
//! 144-byte file header (`LOGG`), then objects (`LOBJ`), nearly all of them log containers
//! whose zlib-deflated data is a stream of inner objects — CAN messages (types 1 and 86),
//! CAN FD messages (100, 101), error frames (2, 73) and many more.
//!
//! No official specification is public; the layout here is the one python-can's
//! `can.io.blf` and Toby Lorenz's `vector_blf` implement, and python-can's reader and writer
//! are the referees in CI. An inner object may continue in the next container (python-can's
//! writer cuts containers at 128 KiB regardless of objects), so the inner objects are read as
//! one stream across containers.
//!
//! Owns: the bytes. Must not: know the DBC, the model, or hold more than one container's
//! data (plus one object's tail) in memory.
//!
//! Its rooms: `layout` (the object types, sizes and byte fields), `read` (the streaming
//! [`Reader`]), `write` (the streaming [`Writer`]).

use std::io;

use thiserror::Error;

mod layout;
mod read;
#[cfg(test)]
mod tests;
mod write;

use layout::dlc_of_len;
pub use layout::{
    CAN_ERROR, CAN_ERROR_EXT, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64, CAN_MESSAGE, CAN_MESSAGE2,
    CONTAINER_BYTES, FILE_HEADER_SIZE, LOG_CONTAINER, MAX_OBJECT,
};
pub use read::Reader;
pub use write::Writer;

/// Why a BLF file could not be read or written. Offsets are bytes from the file's start or,
/// inside log containers, of the inflated object stream.
#[derive(Debug, Error)]
pub enum BlfError {
    /// A field of the file (outside any container) is wrong.
    #[error("byte {offset}: {reason}")]
    Bad {
        /// Bytes from the start of the file.
        offset: u64,
        /// What is wrong, with the value.
        reason: String,
    },
    /// An inner object (inside the log containers) is wrong.
    #[error(
        "byte {offset} of the inflated object stream (container at file byte {container}): {reason}"
    )]
    Inner {
        /// Bytes from the start of the inflated stream of inner objects.
        offset: u64,
        /// The file offset of the container the stream was last fed from.
        container: u64,
        /// What is wrong, with the value.
        reason: String,
    },
    /// The file could not be read or written.
    #[error("byte {offset}: {cause}")]
    Io {
        /// Bytes from the start of the file where it happened.
        offset: u64,
        /// The operating system's error.
        cause: io::Error,
    },
    /// A message the writer was given cannot be written (its length is not a CAN length).
    #[error("{0}")]
    Invalid(String),
}

/// A CAN or CAN FD message as BLF logs it. `Copy`, like a frame: 64 bytes of data inline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanMessage {
    /// Time since the file's measurement start (the header's start time, in whole ms) \[ns\].
    pub t_ns: u64,
    /// Vector channel number, from 1.
    pub channel: u16,
    /// The identifier, without the 29-bit flag.
    pub id: u32,
    /// A 29-bit identifier.
    pub extended: bool,
    /// A remote (RTR) frame: no data.
    pub remote: bool,
    /// A CAN FD frame (EDL).
    pub fd: bool,
    /// CAN FD bit-rate switch.
    pub brs: bool,
    /// CAN FD error state indicator.
    pub esi: bool,
    /// Sent by the logging node (Tx) rather than received (Rx).
    pub tx: bool,
    len: u8,
    data: [u8; 64],
}

impl CanMessage {
    /// A data frame: `data` must be at most 8 bytes for classic CAN, a CAN FD length for
    /// FD; the identifier within 11 or 29 bits.
    pub fn new(
        t_ns: u64,
        channel: u16,
        (id, extended): (u32, bool),
        fd: bool,
        data: &[u8],
    ) -> Result<Self, BlfError> {
        let max_id = if extended { 0x1FFF_FFFF } else { 0x7FF };
        if id > max_id {
            return Err(BlfError::Invalid(format!(
                "CAN ID {id:#X} does not fit {} bits",
                if extended { 29 } else { 11 }
            )));
        }
        if (!fd && data.len() > 8) || dlc_of_len(data.len()).is_none() {
            return Err(BlfError::Invalid(format!(
                "{} bytes is not a {} data length",
                data.len(),
                if fd { "CAN FD" } else { "classic CAN" }
            )));
        }
        let mut d = [0u8; 64];
        d[..data.len()].copy_from_slice(data);
        Ok(Self {
            t_ns,
            channel,
            id,
            extended,
            remote: false,
            fd,
            brs: fd,
            esi: false,
            tx: true,
            // At most 64 by the check above.
            len: u8::try_from(data.len()).unwrap_or(64),
            data: d,
        })
    }

    /// The data bytes (none for a remote frame).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// One object of the file, as far as a CAN replay cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Object {
    /// A CAN or CAN FD message (data or remote).
    Can(CanMessage),
    /// An error frame.
    Error {
        /// Time since the measurement start \[ns\].
        t_ns: u64,
        /// Vector channel number.
        channel: u16,
    },
    /// Any other object (markers, texts, statistics, other buses): counted, not decoded.
    Other {
        /// The BLF object type.
        object_type: u32,
    },
}

/// What the file header says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FileHeader {
    /// The header's own size \[bytes\].
    pub header_size: u32,
    /// The writing application's ID (5 = python-can, 1 = CANalyzer, …).
    pub application_id: u8,
    /// The file size the writer recorded \[bytes\]; 0 when it never finished.
    pub file_size: u64,
    /// The inner objects the writer counted.
    pub object_count: u32,
    /// Measurement start, Unix time \[ms\]; `None` when the header holds no date.
    pub start_unix_ms: Option<u64>,
}
impl From<crate::Short> for BlfError {
    fn from(s: crate::Short) -> Self {
        match s {
            crate::Short::Eof { offset, reason } => Self::Bad { offset, reason },
            crate::Short::Io { offset, cause } => Self::Io { offset, cause },
        }
    }
}
