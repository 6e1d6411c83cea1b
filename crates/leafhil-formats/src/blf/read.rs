//! The streaming BLF reader: the file header, the outer objects and their log containers
//! inflated one at a time, the inner objects read as one stream across containers and
//! decoded as far as a CAN replay cares. Holds one container's data plus one object's tail.

use std::io::{self, BufRead, Read};

use super::layout::{
    BASE, CAN_ERROR, CAN_ERROR_EXT, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64, CAN_MESSAGE, CAN_MESSAGE2,
    EXT_FLAG, FILE_HEADER_MIN, LOG_CONTAINER, MAX_OBJECT, dlc_of_len, le16, le32, le64,
    unix_ms_of_systemtime,
};
use super::{BlfError, CanMessage, FileHeader, Object};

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
        if !self.skip_padding()? {
            return Ok(false);
        }
        let (at, base, body) = self.read_outer()?;
        let size = le32(&base, 8);
        let kind = le32(&base, 12);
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
        self.inflate(at, size, &body)?;
        Ok(true)
    }

    /// Skips the zero padding between outer objects up to the next signature; `false` at the
    /// end of the file.
    fn skip_padding(&mut self) -> Result<bool, BlfError> {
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
                Some(_) => return Ok(true),
            }
        }
    }

    /// The outer object at the reader's offset, checked: (its file offset, its base header,
    /// the rest of it).
    fn read_outer(&mut self) -> Result<(u64, [u8; BASE], Vec<u8>), BlfError> {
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
        Ok((at, base, body))
    }

    /// Appends log container `body` (the container `size` bytes long at file byte `at`),
    /// inflated, to the inner stream.
    fn inflate(&mut self, at: u64, size: u32, body: &[u8]) -> Result<(), BlfError> {
        if body.len() < 16 {
            return Err(BlfError::Bad {
                offset: at,
                reason: format!("a log container of {size} bytes has no room for its header"),
            });
        }
        let method = le16(body, 0);
        let raw_size = le32(body, 8);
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
        Ok(())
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

    /// The inner object of `size` bytes at `p` in the stream buffer, its header `hs` bytes,
    /// of object type `kind`.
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
        let need = match kind {
            CAN_MESSAGE | CAN_MESSAGE2 => 16,
            CAN_FD_MESSAGE => 84,
            CAN_FD_MESSAGE_64 => 40,
            CAN_ERROR | CAN_ERROR_EXT => 2,
            object_type => return Ok(Object::Other { object_type }),
        };
        if body.len() < need {
            return Err(self.inner(
                p + hs,
                format!(
                    "object type {kind} needs {need} bytes after its header, it has {}",
                    body.len()
                ),
            ));
        }
        match kind {
            CAN_MESSAGE | CAN_MESSAGE2 => Ok(classic_message(t_ns, body)),
            CAN_FD_MESSAGE => {
                let flags = body[2];
                let fd_flags = body[13];
                self.fd_message(
                    p + hs + 14,
                    FdFields {
                        t_ns,
                        channel: le16(body, 0),
                        raw: le32(body, 4),
                        tx: flags & 1 != 0,
                        remote: flags & 0x80 != 0,
                        fd: fd_flags & 1 != 0,
                        brs: fd_flags & 2 != 0,
                        esi: fd_flags & 4 != 0,
                        valid: body[14],
                    },
                    &body[20..84],
                )
            }
            CAN_FD_MESSAGE_64 => self.fd64_message(p + hs + 2, hs, t_ns, body),
            _ => Ok(Object::Error {
                t_ns,
                channel: le16(body, 0),
            }),
        }
    }

    /// A CAN FD message of type 101 (its `body` after the `hs`-byte header, at least 40
    /// bytes), its valid-length field at stream byte `at`.
    fn fd64_message(
        &self,
        at: usize,
        hs: usize,
        t_ns: u64,
        body: &[u8],
    ) -> Result<Object, BlfError> {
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
            at,
            FdFields {
                t_ns,
                channel: u16::from(body[0]),
                raw: le32(body, 4),
                tx: body[36] != 0,
                remote: f & 0x10 != 0,
                fd: f & 0x1000 != 0,
                brs: f & 0x2000 != 0,
                esi: f & 0x4000 != 0,
                valid: body[2],
            },
            &field,
        )
    }

    /// The message of a CAN FD object's `fields` and data `field`, its valid length checked
    /// (at stream byte `at`) against the frame's kind.
    fn fd_message(&self, at: usize, m: FdFields, field: &[u8]) -> Result<Object, BlfError> {
        let len = if m.remote { 0 } else { m.valid };
        let ok = if m.fd {
            dlc_of_len(usize::from(len)).is_some()
        } else {
            len <= 8
        };
        if !ok {
            return Err(self.inner(
                at,
                format!(
                    "{len} valid data bytes is not a {} data length",
                    if m.fd { "CAN FD" } else { "classic CAN" }
                ),
            ));
        }
        let mut data = [0u8; 64];
        data[..usize::from(len)].copy_from_slice(&field[..usize::from(len)]);
        Ok(Object::Can(CanMessage {
            t_ns: m.t_ns,
            channel: m.channel,
            id: m.raw & !EXT_FLAG,
            extended: m.raw & EXT_FLAG != 0,
            remote: m.remote,
            fd: m.fd,
            brs: m.brs,
            esi: m.esi,
            tx: m.tx,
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

/// The fields of a CAN FD object (types 100 and 101) a message is made of.
#[derive(Debug, Clone, Copy)]
struct FdFields {
    /// Time since the measurement start \[ns\].
    t_ns: u64,
    channel: u16,
    /// The ID with bit 31 set for a 29-bit ID.
    raw: u32,
    tx: bool,
    remote: bool,
    /// A CAN FD frame (else classic CAN in an FD object).
    fd: bool,
    brs: bool,
    esi: bool,
    /// Valid data bytes.
    valid: u8,
}

/// A classic CAN message (types 1 and 86) of `body`, at least 16 bytes.
fn classic_message(t_ns: u64, body: &[u8]) -> Object {
    let flags = body[2];
    let raw = le32(body, 4);
    let remote = flags & 0x80 != 0;
    let len = if remote { 0 } else { body[3].min(8) };
    let mut data = [0u8; 64];
    data[..usize::from(len)].copy_from_slice(&body[8..8 + usize::from(len)]);
    Object::Can(CanMessage {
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
    })
}
