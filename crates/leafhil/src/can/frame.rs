//! A small `Copy` CAN frame (classic or FD), like socketcan-rs's, with `embedded-can` and
//! `TryFrom` conversions that say what was wrong.

use embedded_can::{ExtendedId, Id, StandardId};
use thiserror::Error;

/// Largest payload (CAN FD).
pub(crate) const MAX_DATA: usize = 64;

/// The payload length \[bytes\] of each DLC code 0…15 (ISO 11898-1): 0…8, then CAN FD's 12…64.
/// The one table of these lengths in this crate.
pub(crate) const DLC_LENGTHS: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The CAN FD payload lengths above 8 bytes (DLC codes 9…15).
pub const FD_LENGTHS: &[u8] = DLC_LENGTHS.split_at(9).1;

/// The DLC code of a payload of `len` bytes, if a frame can carry exactly that many.
pub(crate) fn dlc_of_len(len: usize) -> Option<u8> {
    DLC_LENGTHS
        .iter()
        .position(|&l| usize::from(l) == len)
        .and_then(|c| u8::try_from(c).ok())
}

/// Why a frame cannot be made.
#[derive(Debug, Error, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// The ID (first) does not fit the bits (second) of a standard or extended frame.
    #[error("CAN ID {0:#x} does not fit {1} bits")]
    IdOutOfRange(u32, u8),
    /// More payload bytes than a frame carries.
    #[error("payload of {0} bytes is too long (classic CAN 8, CAN FD 64)")]
    TooLong(usize),
    /// A remote or error frame was asked to become a data frame.
    #[error("remote and error frames carry no signals")]
    NotData,
}

/// A CAN or CAN FD data frame, `Copy` and at most 64 bytes: what leafhil sends and reads.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    id: u32,
    extended: bool,
    fd: bool,
    len: u8,
    data: [u8; MAX_DATA],
    /// Kernel receive time [ns since the Unix epoch], 0 where the interface gave none.
    pub timestamp_ns: u64,
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", crate::can::frame::candump_text(self))
    }
}

/// `123#DEADBEEF` (classic) or `123##0DEADBEEF` (FD), the can-utils notation.
pub fn candump_text(f: &Frame) -> String {
    let mut s = if f.extended {
        format!("{:08X}#", f.id)
    } else {
        format!("{:03X}#", f.id)
    };
    if f.fd {
        s.push_str("#0");
    }
    for b in f.data() {
        s.push_str(&format!("{b:02X}"));
    }
    s
}

impl Frame {
    /// A data frame; `fd` allows up to 64 bytes.
    pub fn new(id: u32, extended: bool, data: &[u8]) -> Result<Self, FrameError> {
        let max_id = if extended { 0x1FFF_FFFF } else { 0x7FF };
        if id > max_id {
            return Err(FrameError::IdOutOfRange(id, if extended { 29 } else { 11 }));
        }
        if data.len() > MAX_DATA {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut d = [0u8; MAX_DATA];
        d[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            fd: data.len() > 8,
            len: u8::try_from(data.len()).map_err(|_| FrameError::TooLong(data.len()))?,
            data: d,
            timestamp_ns: 0,
        })
    }

    /// A CAN FD data frame, whatever its length (a short FD frame is still FD on the wire:
    /// XCP on CAN FD answers in FD frames).
    pub(crate) fn new_fd(id: u32, extended: bool, data: &[u8]) -> Result<Self, FrameError> {
        let mut f = Self::new(id, extended, data)?;
        f.fd = true;
        Ok(f)
    }

    /// The CAN ID: 11 bits, or 29 bits when [`Self::is_extended`].
    pub fn raw_id(&self) -> u32 {
        self.id
    }
    /// A 29-bit ID.
    pub fn is_extended(&self) -> bool {
        self.extended
    }
    /// A CAN FD frame (payloads up to 64 bytes).
    pub fn is_fd(&self) -> bool {
        self.fd
    }
    /// The payload.
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
    /// The payload, to write signals into.
    pub(crate) fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..self.len as usize]
    }
}

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        let (raw, ext) = match id.into() {
            Id::Standard(s) => (s.as_raw() as u32, false),
            Id::Extended(e) => (e.as_raw(), true),
        };
        if data.len() > 8 {
            return None;
        }
        Frame::new(raw, ext, data).ok()
    }
    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }
    fn is_extended(&self) -> bool {
        self.extended
    }
    fn is_remote_frame(&self) -> bool {
        false
    }
    fn id(&self) -> Id {
        if self.extended {
            ExtendedId::new(self.id).map_or(Id::Standard(StandardId::ZERO), Id::Extended)
        } else {
            u16::try_from(self.id)
                .ok()
                .and_then(StandardId::new)
                .map_or(Id::Standard(StandardId::ZERO), Id::Standard)
        }
    }
    fn dlc(&self) -> usize {
        self.len as usize
    }
    fn data(&self) -> &[u8] {
        Frame::data(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_ids_and_lengths() {
        assert_eq!(
            Frame::new(0x800, false, &[]),
            Err(FrameError::IdOutOfRange(0x800, 11))
        );
        assert!(Frame::new(0x800, true, &[]).is_ok());
        assert_eq!(Frame::new(1, false, &[0; 65]), Err(FrameError::TooLong(65)));
        let f = Frame::new(0x123, false, &[0xDE, 0xAD]).unwrap();
        assert_eq!(candump_text(&f), "123#DEAD");
        assert_eq!(<Frame as embedded_can::Frame>::dlc(&f), 2);
    }
}
