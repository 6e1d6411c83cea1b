//! The streaming BLF writer: CAN and CAN FD messages gathered into zlib log containers, the
//! file header patched in at the end.

use std::io::{Seek, SeekFrom, Write};

use super::layout::{
    CAN_FD_MESSAGE, CAN_MESSAGE, CONTAINER_BYTES, EXT_FLAG, FILE_HEADER_SIZE, LOG_CONTAINER,
    dlc_of_len, systemtime_of_unix_ms,
};
use super::{BlfError, CanMessage};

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
