//! The BLF object layout: object types, header sizes and the little-endian fields, the
//! `SYSTEMTIME` dates of the file header, the CAN FD length table. Bytes only: no I/O.

/// Object type of a classic CAN message.
pub const CAN_MESSAGE: u32 = 1;
/// Object type of a CAN error frame (short form).
pub const CAN_ERROR: u32 = 2;
/// Object type of a log container.
pub const LOG_CONTAINER: u32 = 10;
/// Object type of an extended CAN error frame.
pub const CAN_ERROR_EXT: u32 = 73;
/// Object type of a classic CAN message with frame length and bit count.
pub const CAN_MESSAGE2: u32 = 86;
/// Object type of a CAN FD message (64-byte data field).
pub const CAN_FD_MESSAGE: u32 = 100;
/// Object type of a CAN FD message with bit timings (variable data field).
pub const CAN_FD_MESSAGE_64: u32 = 101;

/// The file header's size as Vector and python-can write it \[bytes\].
pub const FILE_HEADER_SIZE: u32 = 144;
/// The fixed part of the file header a reader needs \[bytes\].
pub(super) const FILE_HEADER_MIN: usize = 72;
/// An object's base header \[bytes\].
pub(super) const BASE: usize = 16;
/// The largest object (or container) a reader accepts \[bytes\]: Vector writes 128 KiB
/// containers; this bounds what one object may make it allocate.
pub const MAX_OBJECT: u32 = 64 << 20;
/// Uncompressed data the writer gathers before it deflates a container \[bytes\].
pub const CONTAINER_BYTES: usize = 128 << 10;
/// Bit 31 of a BLF CAN ID: the ID is 29-bit.
pub(super) const EXT_FLAG: u32 = 0x8000_0000;
/// The valid CAN FD data lengths, by DLC code 0–15.
const FD_LEN: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The DLC code of a data length, if it is a CAN FD length.
pub(super) fn dlc_of_len(len: usize) -> Option<u8> {
    FD_LEN
        .iter()
        .position(|&l| usize::from(l) == len)
        .and_then(|p| u8::try_from(p).ok())
}
/// The little-endian `u16` at byte `at` of `b`.
pub(super) fn le16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
/// The little-endian `u32` at byte `at` of `b`.
pub(super) fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
/// The little-endian `u64` at byte `at` of `b`.
pub(super) fn le64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Unix ms of a `SYSTEMTIME` (year, month, day of week, day, hour, minute, second, ms), if
/// it is a date at all.
pub(super) fn unix_ms_of_systemtime(st: &[u16; 8]) -> Option<u64> {
    let [y, mo, _, d, h, mi, s, ms] = *st;
    if y < 1970 || !(1..=12).contains(&mo) || !(1..=31).contains(&d) {
        return None;
    }
    if h > 23 || mi > 59 || s > 60 || ms > 999 {
        return None;
    }
    let days = crate::time::days_of_civil(i64::from(y), u32::from(mo), u32::from(d));
    let secs = u64::try_from(days).ok()? * 86_400
        + u64::from(h) * 3600
        + u64::from(mi) * 60
        + u64::from(s);
    Some(secs * 1000 + u64::from(ms))
}

/// The `SYSTEMTIME` of Unix time `ms` (all zero past year 65535).
pub(super) fn systemtime_of_unix_ms(ms: u64) -> [u16; 8] {
    let secs = ms / 1000;
    let days = i64::try_from(secs / 86_400).unwrap_or(0);
    let sod = secs % 86_400;
    let (y, m, d) = crate::time::civil_of_days(days);
    let Ok(y) = u16::try_from(y) else {
        return [0; 8];
    };
    let small = |v: u64| u16::try_from(v).unwrap_or(0);
    [
        y,
        small(u64::from(m)),
        // 1970-01-01 was a Thursday (4); Sunday is 0.
        small((u64::try_from(days).unwrap_or(0) + 4) % 7),
        small(u64::from(d)),
        small(sod / 3600),
        small((sod / 60) % 60),
        small(sod % 60),
        small(ms % 1000),
    ]
}
