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

use std::io::{self, BufRead, Read, Seek, SeekFrom, Write};

use thiserror::Error;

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
const FILE_HEADER_MIN: usize = 72;
/// An object's base header \[bytes\].
const BASE: usize = 16;
/// The largest object (or container) a reader accepts \[bytes\]: Vector writes 128 KiB
/// containers; this bounds what one object may make it allocate.
pub const MAX_OBJECT: u32 = 64 << 20;
/// Uncompressed data the writer gathers before it deflates a container \[bytes\].
pub const CONTAINER_BYTES: usize = 128 << 10;
/// Bit 31 of a BLF CAN ID: the ID is 29-bit.
const EXT_FLAG: u32 = 0x8000_0000;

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

/// The valid CAN FD data lengths, by DLC code 0–15.
const FD_LEN: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The DLC code of a data length, if it is a CAN FD length.
fn dlc_of_len(len: usize) -> Option<u8> {
    FD_LEN
        .iter()
        .position(|&l| usize::from(l) == len)
        .and_then(|p| u8::try_from(p).ok())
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

fn le16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn le64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Unix ms of a `SYSTEMTIME` (year, month, day of week, day, hour, minute, second, ms), if
/// it is a date at all.
fn unix_ms_of_systemtime(st: &[u16; 8]) -> Option<u64> {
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
fn systemtime_of_unix_ms(ms: u64) -> [u16; 8] {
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

/// Where a whole inner object lies in the stream buffer: (start, header size, header
/// version, object size, object type).
type InnerAt = (usize, usize, u16, usize, u32);

/// A streaming BLF reader: an iterator of [`Object`]s, one container inflated at a time.
pub struct Reader<R: BufRead> {
    r: R,
    /// What the file header says.
    pub header: FileHeader,
    /// File offset of the next outer object.
    off: u64,
    /// Inflated inner-object bytes not yet consumed (from `pos`).
    buf: Vec<u8>,
    pos: usize,
    /// Stream offset of `buf[0]`.
    stream_base: u64,
    /// File offset of the container last inflated.
    container: u64,
    /// Inner objects read so far.
    objects: u64,
    done: bool,
}

impl<R: BufRead> Reader<R> {
    /// Reads and checks the file header.
    pub fn new(mut r: R) -> Result<Self, BlfError> {
        let mut h = [0u8; FILE_HEADER_MIN];
        crate::read_exact_at(&mut r, &mut h, 0, "the file header")?;
        if &h[0..4] != b"LOGG" {
            return Err(BlfError::Bad {
                offset: 0,
                reason: format!(
                    "not a BLF file: it starts with {:?}, not `LOGG`",
                    String::from_utf8_lossy(&h[0..4])
                ),
            });
        }
        let header_size = le32(&h, 4);
        if !(72..=4096).contains(&header_size) {
            return Err(BlfError::Bad {
                offset: 4,
                reason: format!("header size {header_size}: expected 72–4096 (Vector writes 144)"),
            });
        }
        // The rest of the header is reserved.
        let rest = u64::from(header_size) - 72;
        let skipped = io::copy(&mut (&mut r).take(rest), &mut io::sink())
            .map_err(|cause| BlfError::Io { offset: 72, cause })?;
        if skipped != rest {
            return Err(BlfError::Bad {
                offset: 72 + skipped,
                reason: format!("truncated: the header is {header_size} bytes long"),
            });
        }
        let mut st = [0u16; 8];
        for (i, v) in st.iter_mut().enumerate() {
            *v = le16(&h, 40 + 2 * i);
        }
        let header = FileHeader {
            header_size,
            application_id: h[8],
            file_size: le64(&h, 16),
            object_count: le32(&h, 32),
            start_unix_ms: unix_ms_of_systemtime(&st),
        };
        Ok(Self {
            r,
            header,
            off: u64::from(header_size),
            buf: Vec::new(),
            pos: 0,
            stream_base: 0,
            container: 0,
            objects: 0,
            done: false,
        })
    }

    /// Inner objects read so far (the header's `object_count` says how many the writer
    /// wrote).
    pub fn objects_read(&self) -> u64 {
        self.objects
    }

    fn inner(&self, at: usize, reason: String) -> BlfError {
        BlfError::Inner {
            offset: self.stream_base + at as u64,
            container: self.container,
            reason,
        }
    }

    /// Reads the next outer object into the inner stream. `false` at the end of the file.
    fn feed(&mut self) -> Result<bool, BlfError> {
        // Padding between outer objects: zero bytes until the next signature.
        loop {
            let peek = self.r.fill_buf().map_err(|cause| BlfError::Io {
                offset: self.off,
                cause,
            })?;
            match peek.first() {
                None => return Ok(false),
                Some(0) => {
                    self.r.consume(1);
                    self.off += 1;
                }
                Some(_) => break,
            }
        }
        let at = self.off;
        let mut base = [0u8; BASE];
        crate::read_exact_at(&mut self.r, &mut base, at, "an object header")?;
        if &base[0..4] != b"LOBJ" {
            return Err(BlfError::Bad {
                offset: at,
                reason: format!(
                    "no object signature `LOBJ` here (found {:02X?})",
                    &base[0..4]
                ),
            });
        }
        let header_size = usize::from(le16(&base, 4));
        let size = le32(&base, 8);
        let kind = le32(&base, 12);
        if size > MAX_OBJECT || (size as usize) < BASE.max(header_size) {
            return Err(BlfError::Bad {
                offset: at + 8,
                reason: format!(
                    "object size {size}: expected {}–{MAX_OBJECT} bytes",
                    BASE.max(header_size)
                ),
            });
        }
        let mut body = vec![0u8; size as usize - BASE];
        crate::read_exact_at(
            &mut self.r,
            &mut body,
            at + BASE as u64,
            &format!("the object at byte {at}"),
        )?;
        self.off = at + u64::from(size);
        // Drop what is consumed, keep a partial object's bytes for the next container.
        self.buf.drain(..self.pos);
        self.stream_base += self.pos as u64;
        self.pos = 0;
        if kind != LOG_CONTAINER {
            // An object outside any container: the stream continues with it whole.
            if !self.buf.is_empty() {
                return Err(BlfError::Bad {
                    offset: at,
                    reason: "an object outside a container interrupts one cut across containers"
                        .into(),
                });
            }
            self.buf.extend_from_slice(&base);
            self.buf.extend_from_slice(&body);
            self.container = at;
            return Ok(true);
        }
        if body.len() < 16 {
            return Err(BlfError::Bad {
                offset: at,
                reason: format!("a log container of {size} bytes has no room for its header"),
            });
        }
        let method = le16(&body, 0);
        let raw_size = le32(&body, 8);
        if raw_size > MAX_OBJECT {
            return Err(BlfError::Bad {
                offset: at + 24,
                reason: format!("container of {raw_size} bytes uncompressed: at most {MAX_OBJECT}"),
            });
        }
        let data = &body[16..];
        self.container = at;
        match method {
            0 => self.buf.extend_from_slice(data),
            2 => {
                let start = self.buf.len();
                let mut z = flate2::read::ZlibDecoder::new(data).take(u64::from(raw_size) + 1);
                z.read_to_end(&mut self.buf).map_err(|e| BlfError::Bad {
                    offset: at + 32,
                    reason: format!("the container's zlib data does not inflate: {e}"),
                })?;
                let got = self.buf.len() - start;
                if got != raw_size as usize {
                    return Err(BlfError::Bad {
                        offset: at + 24,
                        reason: format!(
                            "the container says {raw_size} bytes uncompressed, its data inflates to {}{}",
                            if got > raw_size as usize {
                                "more than "
                            } else {
                                ""
                            },
                            got.min(raw_size as usize + 1)
                        ),
                    });
                }
            }
            m => {
                return Err(BlfError::Bad {
                    offset: at + 16,
                    reason: format!("compression method {m}: only 0 (none) and 2 (zlib) exist"),
                });
            }
        }
        Ok(true)
    }

    /// The next inner object whole in `buf`, as (start, header size, header version, size,
    /// type); `None` when more bytes are needed.
    fn next_in_buf(&mut self) -> Result<Option<InnerAt>, BlfError> {
        // Inner padding: python-can pads by the data's length mod 4, Vector by the object's.
        let mut p = self.pos;
        while p < self.buf.len() && self.buf[p] == 0 && p - self.pos < 8 {
            p += 1;
        }
        if self.buf.len() - p < BASE {
            return Ok(None);
        }
        let b = &self.buf[p..];
        if &b[0..4] != b"LOBJ" {
            return Err(self.inner(
                p,
                format!("no object signature `LOBJ` here (found {:02X?})", &b[0..4]),
            ));
        }
        let hs = usize::from(le16(b, 4));
        let ver = le16(b, 6);
        let size = le32(b, 8);
        let kind = le32(b, 12);
        let need = match ver {
            1 => 32,
            2 => 40,
            v => {
                return Err(self.inner(
                    p + 6,
                    format!("object header version {v}: only 1 and 2 exist"),
                ));
            }
        };
        if hs < need || size > MAX_OBJECT || (size as usize) < hs {
            return Err(self.inner(
                p + 4,
                format!(
                    "header size {hs} and object size {size}: a version-{ver} header is at least \
                     {need} bytes and the object at least its header"
                ),
            ));
        }
        if self.buf.len() - p < size as usize {
            return Ok(None);
        }
        if kind == LOG_CONTAINER {
            return Err(self.inner(p + 12, "a log container inside a log container".into()));
        }
        Ok(Some((p, hs, ver, size as usize, kind)))
    }

    fn decode(&self, p: usize, hs: usize, size: usize, kind: u32) -> Result<Object, BlfError> {
        let o = &self.buf[p..p + size];
        // Header versions 1 and 2 both hold the flags at 16 and the time stamp at 24.
        let flags = le32(o, 16);
        let ts = le64(o, 24);
        let t_ns = match flags {
            1 => ts.checked_mul(10_000),
            2 => Some(ts),
            f => {
                return Err(self.inner(
                    p + 16,
                    format!("time stamp flags {f:#X}: neither 10 µs (1) nor 1 ns (2)"),
                ));
            }
        }
        .ok_or_else(|| self.inner(p + 24, format!("time stamp {ts} × 10 µs overflows")))?;
        let body = &o[hs..];
        let short = |need: usize| {
            self.inner(
                p + hs,
                format!(
                    "object type {kind} needs {need} bytes after its header, it has {}",
                    body.len()
                ),
            )
        };
        match kind {
            CAN_MESSAGE | CAN_MESSAGE2 => {
                if body.len() < 16 {
                    return Err(short(16));
                }
                let flags = body[2];
                let raw = le32(body, 4);
                let remote = flags & 0x80 != 0;
                let len = if remote { 0 } else { body[3].min(8) };
                let mut data = [0u8; 64];
                data[..usize::from(len)].copy_from_slice(&body[8..8 + usize::from(len)]);
                Ok(Object::Can(CanMessage {
                    t_ns,
                    channel: le16(body, 0),
                    id: raw & !EXT_FLAG,
                    extended: raw & EXT_FLAG != 0,
                    remote,
                    fd: false,
                    brs: false,
                    esi: false,
                    tx: flags & 1 != 0,
                    len,
                    data,
                }))
            }
            CAN_FD_MESSAGE => {
                if body.len() < 84 {
                    return Err(short(84));
                }
                let flags = body[2];
                let raw = le32(body, 4);
                let fd_flags = body[13];
                let valid = body[14];
                let remote = flags & 0x80 != 0;
                self.fd_message(
                    p + hs + 14,
                    t_ns,
                    (le16(body, 0), raw, flags & 1 != 0, remote),
                    (fd_flags & 1 != 0, fd_flags & 2 != 0, fd_flags & 4 != 0),
                    valid,
                    &body[20..84],
                )
            }
            CAN_FD_MESSAGE_64 => {
                if body.len() < 40 {
                    return Err(short(40));
                }
                let valid = body[2];
                let raw = le32(body, 4);
                let f = le32(body, 12);
                let ext_off = usize::from(body[37]);
                // The data field ends where extended data begins, or with the object.
                let end = if ext_off == 0 {
                    body.len()
                } else {
                    ext_off.saturating_sub(hs).clamp(40, body.len())
                };
                let mut field = [0u8; 64];
                let n = (end - 40).min(64);
                field[..n].copy_from_slice(&body[40..40 + n]);
                self.fd_message(
                    p + hs + 2,
                    t_ns,
                    (u16::from(body[0]), raw, body[36] != 0, f & 0x10 != 0),
                    (f & 0x1000 != 0, f & 0x2000 != 0, f & 0x4000 != 0),
                    valid,
                    &field,
                )
            }
            CAN_ERROR | CAN_ERROR_EXT => {
                if body.len() < 2 {
                    return Err(short(2));
                }
                Ok(Object::Error {
                    t_ns,
                    channel: le16(body, 0),
                })
            }
            object_type => Ok(Object::Other { object_type }),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn fd_message(
        &self,
        at: usize,
        t_ns: u64,
        (channel, raw, tx, remote): (u16, u32, bool, bool),
        (fd, brs, esi): (bool, bool, bool),
        valid: u8,
        field: &[u8],
    ) -> Result<Object, BlfError> {
        let len = if remote { 0 } else { valid };
        let ok = if fd {
            dlc_of_len(usize::from(len)).is_some()
        } else {
            len <= 8
        };
        if !ok {
            return Err(self.inner(
                at,
                format!(
                    "{len} valid data bytes is not a {} data length",
                    if fd { "CAN FD" } else { "classic CAN" }
                ),
            ));
        }
        let mut data = [0u8; 64];
        data[..usize::from(len)].copy_from_slice(&field[..usize::from(len)]);
        Ok(Object::Can(CanMessage {
            t_ns,
            channel,
            id: raw & !EXT_FLAG,
            extended: raw & EXT_FLAG != 0,
            remote,
            fd,
            brs,
            esi,
            tx,
            len,
            data,
        }))
    }

    fn next_object(&mut self) -> Result<Option<Object>, BlfError> {
        loop {
            if let Some((p, hs, _ver, size, kind)) = self.next_in_buf()? {
                let o = self.decode(p, hs, size, kind)?;
                self.pos = p + size;
                self.objects += 1;
                return Ok(Some(o));
            }
            if !self.feed()? {
                let rest = &self.buf[self.pos..];
                if let Some(i) = rest.iter().position(|&b| b != 0) {
                    return Err(self.inner(
                        self.pos + i,
                        format!(
                            "truncated: {} bytes of an object, and the file ends",
                            rest.len() - i
                        ),
                    ));
                }
                return Ok(None);
            }
        }
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<Object, BlfError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.next_object() {
            Ok(Some(o)) => Some(Ok(o)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

impl From<crate::Short> for BlfError {
    fn from(s: crate::Short) -> Self {
        match s {
            crate::Short::Eof { offset, reason } => Self::Bad { offset, reason },
            crate::Short::Io { offset, cause } => Self::Io { offset, cause },
        }
    }
}

/// A streaming BLF writer: CAN messages as object types 1 and 100 (what python-can writes
/// and every Vector tool reads), 1 ns time stamps, zlib containers of about 128 KiB; the
/// header's sizes, counts and stop time are patched in by [`Writer::finish`].
pub struct Writer<W: Write + Seek> {
    w: W,
    start_ms: u64,
    buf: Vec<u8>,
    zbuf: Vec<u8>,
    objects: u32,
    uncompressed: u64,
    last_ns: u64,
}

impl<W: Write + Seek> Writer<W> {
    /// A writer whose measurement starts at Unix time `start_unix_ms`; each message's `t_ns`
    /// is counted from there.
    pub fn new(mut w: W, start_unix_ms: u64) -> Result<Self, BlfError> {
        w.write_all(&[0u8; FILE_HEADER_SIZE as usize])
            .map_err(|cause| BlfError::Io { offset: 0, cause })?;
        Ok(Self {
            w,
            start_ms: start_unix_ms,
            buf: Vec::with_capacity(CONTAINER_BYTES + 256),
            zbuf: Vec::new(),
            objects: 0,
            uncompressed: u64::from(FILE_HEADER_SIZE),
            last_ns: 0,
        })
    }

    /// Appends one message (its `t_ns` since the start).
    pub fn push(&mut self, m: &CanMessage) -> Result<(), BlfError> {
        let id = m.id | if m.extended { EXT_FLAG } else { 0 };
        let flags = u8::from(m.tx) | if m.remote { 0x80 } else { 0 };
        let (kind, body_len) = if m.fd {
            (CAN_FD_MESSAGE, 84u32)
        } else {
            (CAN_MESSAGE, 16)
        };
        let size = 32 + body_len;
        let dlc = dlc_of_len(m.data().len())
            .ok_or_else(|| BlfError::Invalid(format!("{} data bytes", m.data().len())))?;
        let b = &mut self.buf;
        b.extend_from_slice(b"LOBJ");
        b.extend_from_slice(&32u16.to_le_bytes());
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&size.to_le_bytes());
        b.extend_from_slice(&kind.to_le_bytes());
        b.extend_from_slice(&2u32.to_le_bytes()); // 1 ns time stamps
        b.extend_from_slice(&[0u8; 4]); // client index, object version
        b.extend_from_slice(&m.t_ns.to_le_bytes());
        b.extend_from_slice(&m.channel.to_le_bytes());
        b.push(flags);
        b.push(dlc);
        b.extend_from_slice(&id.to_le_bytes());
        if m.fd {
            b.extend_from_slice(&[0u8; 5]); // frame length (4), bit count
            b.push(1 | if m.brs { 2 } else { 0 } | if m.esi { 4 } else { 0 });
            b.push(m.len);
            b.extend_from_slice(&[0u8; 5]);
            b.extend_from_slice(&m.data);
        } else {
            b.extend_from_slice(&m.data[..8]);
        }
        self.objects = self.objects.saturating_add(1);
        self.last_ns = self.last_ns.max(m.t_ns);
        if self.buf.len() >= CONTAINER_BYTES {
            self.flush_container()?;
        }
        Ok(())
    }

    fn flush_container(&mut self) -> Result<(), BlfError> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let at = self.w.stream_position().unwrap_or(0);
        let io = |cause| BlfError::Io { offset: at, cause };
        self.zbuf.clear();
        let mut z = flate2::write::ZlibEncoder::new(&mut self.zbuf, flate2::Compression::default());
        z.write_all(&self.buf).map_err(io)?;
        z.finish().map_err(io)?;
        let raw =
            u32::try_from(self.buf.len()).map_err(|_| BlfError::Invalid("container".into()))?;
        let size = u32::try_from(32 + self.zbuf.len())
            .map_err(|_| BlfError::Invalid("container".into()))?;
        let mut h = Vec::with_capacity(32);
        h.extend_from_slice(b"LOBJ");
        h.extend_from_slice(&16u16.to_le_bytes());
        h.extend_from_slice(&1u16.to_le_bytes());
        h.extend_from_slice(&size.to_le_bytes());
        h.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
        h.extend_from_slice(&2u16.to_le_bytes()); // zlib
        h.extend_from_slice(&[0u8; 6]);
        h.extend_from_slice(&raw.to_le_bytes());
        h.extend_from_slice(&[0u8; 4]);
        self.w.write_all(&h).map_err(io)?;
        self.w.write_all(&self.zbuf).map_err(io)?;
        let pad = size as usize % 4;
        self.w.write_all(&[0u8; 4][..pad]).map_err(io)?;
        self.uncompressed += 32 + u64::from(raw);
        self.buf.clear();
        Ok(())
    }

    /// Writes the last container and the header; returns the sink and the message count.
    pub fn finish(mut self) -> Result<(W, u32), BlfError> {
        self.flush_container()?;
        let end = self
            .w
            .stream_position()
            .map_err(|cause| BlfError::Io { offset: 0, cause })?;
        let mut h = Vec::with_capacity(FILE_HEADER_SIZE as usize);
        h.extend_from_slice(b"LOGG");
        h.extend_from_slice(&FILE_HEADER_SIZE.to_le_bytes());
        // Application "other" (0), version 0; binlog library version 2.6.8.1 as python-can.
        h.extend_from_slice(&[0, 0, 0, 0, 2, 6, 8, 1]);
        h.extend_from_slice(&end.to_le_bytes());
        h.extend_from_slice(&self.uncompressed.to_le_bytes());
        h.extend_from_slice(&self.objects.to_le_bytes());
        h.extend_from_slice(&0u32.to_le_bytes());
        let stop_ms = self.start_ms + self.last_ns / 1_000_000;
        for v in systemtime_of_unix_ms(self.start_ms)
            .iter()
            .chain(systemtime_of_unix_ms(stop_ms).iter())
        {
            h.extend_from_slice(&v.to_le_bytes());
        }
        h.resize(FILE_HEADER_SIZE as usize, 0);
        let io = |cause| BlfError::Io { offset: 0, cause };
        self.w.seek(SeekFrom::Start(0)).map_err(io)?;
        self.w.write_all(&h).map_err(io)?;
        self.w.seek(SeekFrom::Start(end)).map_err(io)?;
        self.w.flush().map_err(io)?;
        Ok((self.w, self.objects))
    }
}

#[cfg(test)]
#[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn msgs(n: u64) -> Vec<CanMessage> {
        (0..n)
            .map(|i| {
                let fd = i % 3 == 0;
                let len = if fd { 64 } else { (i % 9) as usize };
                let data: Vec<u8> = (0..len).map(|j| (i as u8).wrapping_add(j as u8)).collect();
                CanMessage::new(
                    i * 1_000_000 + 7,
                    1,
                    (0x100 + (i as u32 % 5), i % 7 == 0),
                    fd,
                    &data,
                )
                .unwrap()
            })
            .collect()
    }

    fn write(ms: &[CanMessage]) -> Vec<u8> {
        let mut w = Writer::new(Cursor::new(Vec::new()), 1_797_285_806_500).unwrap();
        for m in ms {
            w.push(m).unwrap();
        }
        w.finish().unwrap().0.into_inner()
    }

    #[test]
    fn what_is_written_reads_back_across_containers() {
        // 5000 messages: several 128 KiB containers.
        let ms = msgs(5000);
        let bytes = write(&ms);
        let r = Reader::new(Cursor::new(&bytes)).unwrap();
        assert_eq!(r.header.start_unix_ms, Some(1_797_285_806_500));
        assert_eq!(r.header.file_size, bytes.len() as u64);
        assert_eq!(r.header.object_count, 5000);
        let back: Vec<Object> = r.map(Result::unwrap).collect();
        assert_eq!(back, ms.iter().map(|m| Object::Can(*m)).collect::<Vec<_>>());
    }

    #[test]
    fn an_object_cut_across_two_containers_is_joined() {
        // Two uncompressed containers, the second object split between them.
        let ms = msgs(2);
        let one = write(&ms);
        let inner = inflate_all(&one);
        let cut = 48 + 20;
        let mut f = one[..FILE_HEADER_SIZE as usize].to_vec();
        for part in [&inner[..cut], &inner[cut..]] {
            let size = (32 + part.len()) as u32;
            f.extend_from_slice(b"LOBJ");
            f.extend_from_slice(&16u16.to_le_bytes());
            f.extend_from_slice(&1u16.to_le_bytes());
            f.extend_from_slice(&size.to_le_bytes());
            f.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
            f.extend_from_slice(&0u16.to_le_bytes());
            f.extend_from_slice(&[0u8; 6]);
            f.extend_from_slice(&(part.len() as u32).to_le_bytes());
            f.extend_from_slice(&[0u8; 4]);
            f.extend_from_slice(part);
            f.extend_from_slice(&[0u8; 4][..size as usize % 4]);
        }
        let back: Vec<Object> = Reader::new(Cursor::new(&f))
            .unwrap()
            .map(Result::unwrap)
            .collect();
        assert_eq!(back, ms.iter().map(|m| Object::Can(*m)).collect::<Vec<_>>());
    }

    fn inflate_all(file: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut at = FILE_HEADER_SIZE as usize;
        while at + 32 <= file.len() {
            let size = le32(file, at + 8) as usize;
            let mut z = flate2::read::ZlibDecoder::new(&file[at + 32..at + size]);
            z.read_to_end(&mut out).unwrap();
            at += size + size % 4;
        }
        out
    }

    fn err_of(bytes: &[u8]) -> String {
        match Reader::new(Cursor::new(bytes)) {
            Err(e) => e.to_string(),
            Ok(r) => {
                let e = r.filter_map(Result::err).next();
                e.map(|e| e.to_string())
                    .unwrap_or_else(|| "no error".into())
            }
        }
    }

    #[test]
    fn bad_files_say_where() {
        let good = write(&msgs(50));
        assert_eq!(err_of(&good), "no error");
        let mut magic = good.clone();
        magic[0] = b'X';
        assert!(
            err_of(&magic).starts_with("byte 0: not a BLF file"),
            "{}",
            err_of(&magic)
        );
        assert!(err_of(&good[..40]).contains("truncated"));
        let cut = &good[..good.len() - 10];
        let e = err_of(cut);
        assert!(
            e.contains("truncated: the file ends") && e.contains("into the object at byte 144 of"),
            "{e}"
        );
        // A container whose deflated data is garbage.
        let mut z = good.clone();
        for b in &mut z[180..200] {
            *b ^= 0x5A;
        }
        let e = err_of(&z);
        assert!(
            e.contains("does not inflate") || e.contains("inflates to"),
            "{e}"
        );
        // A container that lies about its uncompressed size.
        let mut lie = good.clone();
        lie[144 + 24] ^= 1;
        let e = err_of(&lie);
        assert!(e.starts_with("byte 168: the container says"), "{e}");
        // An object size past the bound.
        let mut big = good.clone();
        big[144 + 8..144 + 12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(
            err_of(&big).starts_with("byte 152: object size"),
            "{}",
            err_of(&big)
        );
    }

    #[test]
    fn systemtime_round_trips() {
        let ms = 1_797_285_806_500;
        let st = systemtime_of_unix_ms(ms);
        assert_eq!(st, [2026, 12, 1, 14, 22, 3, 26, 500]);
        assert_eq!(unix_ms_of_systemtime(&st), Some(ms));
        assert_eq!(unix_ms_of_systemtime(&[0; 8]), None);
    }

    #[test]
    fn lengths_and_ids_are_checked_on_write() {
        assert!(CanMessage::new(0, 1, (0x800, false), false, &[]).is_err());
        assert!(CanMessage::new(0, 1, (0x2000_0000, true), false, &[]).is_err());
        assert!(CanMessage::new(0, 1, (1, false), false, &[0; 9]).is_err());
        assert!(CanMessage::new(0, 1, (1, false), true, &[0; 13]).is_err());
        assert!(CanMessage::new(0, 1, (1, false), true, &[0; 12]).is_ok());
    }
}
