//! ASAM MDF 4.10 (`.mf4`), the measurement file asammdf, CANape, INCA and DIAdem open: a
//! streaming writer of sorted data groups — one channel group per data group, each with a
//! float64 time master — with names, units and comments, an optional bus-logging source
//! (ASAM MDF bus logging: a `CAN_DataFrame` byte-array channel composed of its
//! `.BusChannel`, `.ID`, `.IDE`, `.DLC`, `.DataLength`, `.DataBytes`, `.Dir` … members), and
//! events (markers) on the time axis.
//!
//! The records stream into one `##DT` block per group whose length is patched when the group
//! ends; the blocks that describe them (`##DG`, `##CG`, `##CN`, `##TX`, `##MD`, `##SI`,
//! `##EV`, `##FH`) are written after the data, and the header's links last. One group's
//! record in memory at a time. No compression (`##DZ`), no reading: asammdf and mdfreader
//! are the readers, in CI.
//!
//! Owns: the bytes. Must not: know ports, the DBC or the record's files.

use std::io::{self, Seek, SeekFrom, Write};

use thiserror::Error;

/// Why an MF4 file could not be written.
#[derive(Debug, Error)]
pub enum Mf4Error {
    /// The sink refused.
    #[error("byte {offset}: {cause}")]
    Io {
        /// Where in the file.
        offset: u64,
        /// The operating system's error.
        cause: io::Error,
    },
    /// The writer was used out of order or given a record of the wrong size.
    #[error("{0}")]
    Invalid(String),
}

/// A channel's stored type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// IEEE float64, little-endian.
    F64,
    /// Unsigned integer of 1, 2, 4 or 8 bytes, little-endian.
    Uint(u8),
    /// A byte array of this many bytes.
    Bytes(u32),
}

impl Kind {
    /// Bytes in a record.
    pub fn size(self) -> u32 {
        match self {
            Self::F64 => 8,
            Self::Uint(n) => u32::from(n),
            Self::Bytes(n) => n,
        }
    }
    fn code(self) -> u8 {
        match self {
            Self::F64 => 4,
            Self::Uint(_) => 0,
            Self::Bytes(_) => 10,
        }
    }
}

/// One channel of a group: its place in the record is its order (members of a composed
/// channel lie inside the parent's bytes, in order).
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Its name.
    pub name: String,
    /// Its unit (empty for none).
    pub unit: String,
    /// A comment for the reader (empty for none).
    pub comment: String,
    /// How it is stored.
    pub kind: Kind,
    /// For a composed byte array (`CAN_DataFrame`): the members, whose sizes add up to the
    /// parent's.
    pub members: Vec<Channel>,
}

impl Channel {
    /// A channel without members.
    pub fn new(name: &str, unit: &str, comment: &str, kind: Kind) -> Self {
        Self {
            name: name.into(),
            unit: unit.into(),
            comment: comment.into(),
            kind,
            members: Vec::new(),
        }
    }
}

/// Where a group's data came from, when it is a bus.
#[derive(Debug, Clone, PartialEq)]
pub struct BusSource {
    /// The bus's name (`CAN1`).
    pub name: String,
    /// Its path (the interface, `vcan0`).
    pub path: String,
}

/// A channel group: the time master (float64 seconds) comes first and is implied.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// The acquisition name (what readers show as the group's name).
    pub name: String,
    /// A comment.
    pub comment: String,
    /// The time master's name (`t`, `Timestamp`).
    pub master: String,
    /// The other channels.
    pub channels: Vec<Channel>,
    /// A CAN bus: the group is flagged a (plain) bus event group with a CAN source.
    pub bus: Option<BusSource>,
}

impl Group {
    /// The record's size \[bytes\]: the master's 8 and every channel's.
    pub fn record_bytes(&self) -> u32 {
        8 + self.channels.iter().map(|c| c.kind.size()).sum::<u32>()
    }
}

struct Done {
    group: Group,
    dt_at: u64,
    cycles: u64,
}

struct Event {
    t_s: f64,
    name: String,
    comment: String,
}

/// A streaming MDF 4.10 writer.
pub struct Writer<W: Write + Seek> {
    w: W,
    start_ns: u64,
    comment: String,
    done: Vec<Done>,
    open: Option<(Group, u64, u64)>,
    events: Vec<Event>,
}

const HD_AT: u64 = 64;

fn io_at(at: u64) -> impl Fn(io::Error) -> Mf4Error {
    move |cause| Mf4Error::Io { offset: at, cause }
}

/// A block's bytes: header (`##XX`, length, link count), links, data; padded to 8.
fn block(id: &[u8; 2], links: &[u64], data: &[u8]) -> Vec<u8> {
    let len = 24 + 8 * links.len() + data.len();
    let mut b = Vec::with_capacity(len + 7);
    b.extend_from_slice(b"##");
    b.extend_from_slice(id);
    b.extend_from_slice(&[0u8; 4]);
    b.extend_from_slice(&(len as u64).to_le_bytes());
    b.extend_from_slice(&(links.len() as u64).to_le_bytes());
    for l in links {
        b.extend_from_slice(&l.to_le_bytes());
    }
    b.extend_from_slice(data);
    b.resize(len.div_ceil(8) * 8, 0);
    b
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl<W: Write + Seek> Writer<W> {
    /// Writes the identification block and a header whose links are patched by
    /// [`Self::finish`]; the measurement starts at Unix time `start_ns`.
    pub fn new(mut w: W, start_ns: u64, comment: &str) -> Result<Self, Mf4Error> {
        let mut id = Vec::with_capacity(64);
        id.extend_from_slice(b"MDF     4.10    leafhil ");
        id.extend_from_slice(&[0u8; 4]);
        id.extend_from_slice(&410u16.to_le_bytes());
        id.resize(64, 0);
        w.write_all(&id).map_err(io_at(0))?;
        let hd = Self::header(&[0; 6], start_ns);
        w.write_all(&hd).map_err(io_at(HD_AT))?;
        Ok(Self {
            w,
            start_ns,
            comment: comment.into(),
            done: Vec::new(),
            open: None,
            events: Vec::new(),
        })
    }

    fn header(links: &[u64; 6], start_ns: u64) -> Vec<u8> {
        let mut d = Vec::with_capacity(32);
        d.extend_from_slice(&start_ns.to_le_bytes());
        // UTC, no offsets, no time class, no angle or distance.
        d.extend_from_slice(&[0u8; 8]);
        d.extend_from_slice(&0f64.to_le_bytes());
        d.extend_from_slice(&0f64.to_le_bytes());
        block(b"HD", links, &d)
    }

    fn pos(&mut self) -> Result<u64, Mf4Error> {
        self.w.stream_position().map_err(io_at(0))
    }

    /// Starts a group: its records follow, each [`Group::record_bytes`] long.
    pub fn begin(&mut self, group: Group) -> Result<(), Mf4Error> {
        if self.open.is_some() {
            return Err(Mf4Error::Invalid("a group is already open".into()));
        }
        for c in &group.channels {
            let inner: u32 = c.members.iter().map(|m| m.kind.size()).sum();
            if !c.members.is_empty() && inner != c.kind.size() {
                return Err(Mf4Error::Invalid(format!(
                    "channel `{}`: members of {inner} bytes in {}",
                    c.name,
                    c.kind.size()
                )));
            }
        }
        let at = self.pos()?;
        // A data block of unknown length: patched in `end`.
        self.w
            .write_all(&block(b"DT", &[], &[])[..24])
            .map_err(io_at(at))?;
        self.open = Some((group, at, 0));
        Ok(())
    }

    /// Appends one record of the open group.
    pub fn record(&mut self, rec: &[u8]) -> Result<(), Mf4Error> {
        let Some((g, at, n)) = &mut self.open else {
            return Err(Mf4Error::Invalid("no group is open".into()));
        };
        if rec.len() != g.record_bytes() as usize {
            return Err(Mf4Error::Invalid(format!(
                "a record of {} bytes for group `{}`'s {}",
                rec.len(),
                g.name,
                g.record_bytes()
            )));
        }
        self.w.write_all(rec).map_err(io_at(*at))?;
        *n += 1;
        Ok(())
    }

    /// Ends the open group: patches its data block's length.
    pub fn end(&mut self) -> Result<(), Mf4Error> {
        let Some((group, at, cycles)) = self.open.take() else {
            return Err(Mf4Error::Invalid("no group is open".into()));
        };
        let end = self.pos()?;
        let len = end - at;
        self.w.seek(SeekFrom::Start(at + 8)).map_err(io_at(at))?;
        self.w.write_all(&len.to_le_bytes()).map_err(io_at(at))?;
        self.w.seek(SeekFrom::Start(end)).map_err(io_at(end))?;
        let pad = (8 - len % 8) % 8;
        self.w
            .write_all(&[0u8; 8][..pad as usize])
            .map_err(io_at(end))?;
        self.done.push(Done {
            group,
            dt_at: at,
            cycles,
        });
        Ok(())
    }

    /// A marker at `t_s` seconds from the start, with a name and a comment.
    pub fn event(&mut self, t_s: f64, name: &str, comment: &str) {
        self.events.push(Event {
            t_s,
            name: name.into(),
            comment: comment.into(),
        });
    }

    fn put(&mut self, b: &[u8]) -> Result<u64, Mf4Error> {
        let at = self.pos()?;
        self.w.write_all(b).map_err(io_at(at))?;
        Ok(at)
    }

    fn tx(&mut self, s: &str) -> Result<u64, Mf4Error> {
        if s.is_empty() {
            return Ok(0);
        }
        let mut d = s.as_bytes().to_vec();
        d.push(0);
        self.put(&block(b"TX", &[], &d))
    }

    fn md(&mut self, xml: &str) -> Result<u64, Mf4Error> {
        let mut d = xml.as_bytes().to_vec();
        d.push(0);
        self.put(&block(b"MD", &[], &d))
    }

    /// A comment as plain text (`##TX`, which the standard allows wherever an `##MD` may be,
    /// and every reader shows as it is).
    fn comment(&mut self, s: &str) -> Result<u64, Mf4Error> {
        self.tx(s)
    }

    /// Writes a chain of channels (last first, so each links its next) starting at byte
    /// `offset` of the record; returns the first's address.
    fn channels(&mut self, chans: &[Channel], mut offset: u32) -> Result<u64, Mf4Error> {
        let mut offsets = Vec::with_capacity(chans.len());
        for c in chans {
            offsets.push(offset);
            offset += c.kind.size();
        }
        let mut next = 0u64;
        for (c, &off) in chans.iter().zip(&offsets).rev() {
            let composition = if c.members.is_empty() {
                0
            } else {
                self.channels(&c.members, off)?
            };
            let name = self.tx(&c.name)?;
            let unit = self.tx(&c.unit)?;
            let comment = self.comment(&c.comment)?;
            let mut d = Vec::with_capacity(72);
            d.extend_from_slice(&[0, 0, c.kind.code(), 0]); // fixed length, no sync, type, bit 0
            d.extend_from_slice(&off.to_le_bytes());
            d.extend_from_slice(&(c.kind.size() * 8).to_le_bytes());
            d.extend_from_slice(&0u32.to_le_bytes()); // flags
            d.extend_from_slice(&0u32.to_le_bytes()); // invalidation bit
            d.extend_from_slice(&[0, 0, 0, 0]); // precision, reserved, attachments
            d.extend_from_slice(&[0u8; 48]); // value ranges and limits (flags say: unset)
            next = self.put(&block(
                b"CN",
                &[next, composition, name, 0, 0, 0, unit, comment],
                &d,
            ))?;
        }
        Ok(next)
    }

    fn master(&mut self, name: &str, next: u64) -> Result<u64, Mf4Error> {
        let name = self.tx(name)?;
        let unit = self.tx("s")?;
        let mut d = Vec::with_capacity(72);
        d.extend_from_slice(&[2, 1, 4, 0]); // master, time sync, float LE, bit 0
        d.extend_from_slice(&0u32.to_le_bytes());
        d.extend_from_slice(&64u32.to_le_bytes());
        d.extend_from_slice(&[0u8; 12]);
        d.extend_from_slice(&[0u8; 48]);
        self.put(&block(b"CN", &[next, 0, name, 0, 0, 0, unit, 0], &d))
    }

    /// Writes every describing block and the header's links; returns the sink.
    pub fn finish(mut self) -> Result<W, Mf4Error> {
        if self.open.is_some() {
            return Err(Mf4Error::Invalid("a group is still open".into()));
        }
        let done = std::mem::take(&mut self.done);
        let mut next_dg = 0u64;
        for d in done.iter().rev() {
            let g = &d.group;
            let first = self.channels(&g.channels, 8)?;
            let cn = self.master(&g.master, first)?;
            let acq = self.tx(&g.name)?;
            let comment = self.comment(&g.comment)?;
            let (si, flags) = match &g.bus {
                Some(b) => {
                    let n = self.tx(&b.name)?;
                    let p = self.tx(&b.path)?;
                    // Bus source, CAN, no flags.
                    let si = self.put(&block(b"SI", &[n, p, 0], &[2, 2, 0, 0, 0, 0, 0, 0]))?;
                    // Bus event and plain bus event group (ASAM MDF bus logging).
                    (si, 0x0006u16)
                }
                None => (0, 0),
            };
            let mut c = Vec::with_capacity(32);
            c.extend_from_slice(&0u64.to_le_bytes()); // record ID
            c.extend_from_slice(&d.cycles.to_le_bytes());
            c.extend_from_slice(&flags.to_le_bytes());
            c.extend_from_slice(&u16::from(b'.').to_le_bytes());
            c.extend_from_slice(&[0u8; 4]);
            c.extend_from_slice(&g.record_bytes().to_le_bytes());
            c.extend_from_slice(&0u32.to_le_bytes());
            let cg = self.put(&block(b"CG", &[0, cn, acq, si, 0, comment], &c))?;
            next_dg = self.put(&block(b"DG", &[next_dg, cg, d.dt_at, 0], &[0u8; 8]))?;
        }
        let fh_md = self.md(&format!(
            "<FHcomment xmlns=\"http://www.asam.net/mdf/v4\"><TX>{}</TX><tool_id>leafhil</tool_id>\
             <tool_vendor>leafhil</tool_vendor><tool_version>{}</tool_version></FHcomment>",
            xml_escape(&self.comment),
            env!("CARGO_PKG_VERSION")
        ))?;
        let mut f = Vec::with_capacity(16);
        f.extend_from_slice(&self.start_ns.to_le_bytes());
        f.extend_from_slice(&[0u8; 8]);
        let fh = self.put(&block(b"FH", &[0, fh_md], &f))?;
        let events = std::mem::take(&mut self.events);
        let mut next_ev = 0u64;
        for e in events.iter().rev() {
            let name = self.tx(&e.name)?;
            let comment = self.comment(&e.comment)?;
            let mut d = Vec::with_capacity(32);
            // Marker, synchronised on time, a point, caused by a tool; no scope, no attachments.
            d.extend_from_slice(&[6, 1, 0, 2, 0, 0, 0, 0]);
            d.extend_from_slice(&0u32.to_le_bytes());
            d.extend_from_slice(&0u16.to_le_bytes());
            d.extend_from_slice(&0u16.to_le_bytes());
            #[allow(clippy::cast_possible_truncation)]
            let ns = (e.t_s * 1e9).round() as i64;
            d.extend_from_slice(&ns.to_le_bytes());
            d.extend_from_slice(&1e-9f64.to_le_bytes());
            next_ev = self.put(&block(b"EV", &[next_ev, 0, 0, name, comment], &d))?;
        }
        let end = self.pos()?;
        let hd = Self::header(&[next_dg, fh, 0, 0, next_ev, 0], self.start_ns);
        self.w.seek(SeekFrom::Start(HD_AT)).map_err(io_at(HD_AT))?;
        self.w.write_all(&hd).map_err(io_at(HD_AT))?;
        self.w.seek(SeekFrom::Start(end)).map_err(io_at(end))?;
        self.w.flush().map_err(io_at(end))?;
        Ok(self.w)
    }
}

#[cfg(test)]
#[allow(clippy::cast_possible_truncation)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn le64(b: &[u8], at: usize) -> u64 {
        u64::from_le_bytes(b[at..at + 8].try_into().unwrap())
    }

    #[test]
    fn blocks_link_where_they_say_and_data_lengths_are_patched() {
        let mut w =
            Writer::new(Cursor::new(Vec::new()), 1_797_285_806_000_000_000, "test").unwrap();
        let g = Group {
            name: "loop".into(),
            comment: String::new(),
            master: "t".into(),
            channels: vec![Channel::new("x", "mm", "a port", Kind::F64)],
            bus: None,
        };
        w.begin(g).unwrap();
        for i in 0..3u64 {
            let mut r = (i as f64 * 1e-3).to_le_bytes().to_vec();
            r.extend_from_slice(&(i as f64).to_le_bytes());
            w.record(&r).unwrap();
        }
        assert!(w.record(&[0; 3]).is_err());
        w.end().unwrap();
        w.event(0.001, "tune", "k 1 → 2");
        let b = w.finish().unwrap().into_inner();
        assert_eq!(&b[0..8], b"MDF     ");
        assert_eq!(&b[64..68], b"##HD");
        // The DT block after the header: 24 + 3 × 16 bytes.
        let dt = 64 + 104;
        assert_eq!(&b[dt..dt + 4], b"##DT");
        assert_eq!(le64(&b, dt + 8), 24 + 48);
        // HD → DG → CG (3 cycles, 16-byte records) → CN (master) → CN `x`.
        let dg = le64(&b, 64 + 24) as usize;
        assert_eq!(&b[dg..dg + 4], b"##DG");
        assert_eq!(le64(&b, dg + 40), dt as u64);
        let cg = le64(&b, dg + 32) as usize;
        assert_eq!(&b[cg..cg + 4], b"##CG");
        assert_eq!(le64(&b, cg + 80), 3);
        let ev = le64(&b, 64 + 24 + 32) as usize;
        assert_eq!(&b[ev..ev + 4], b"##EV");
    }
}
