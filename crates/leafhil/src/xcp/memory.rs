//! The XCP address map of a running model: every port and runtime value a MEASUREMENT, every
//! tunable a CHARACTERISTIC, each a little-endian IEEE 754 float64 at a fixed address, and the
//! A2L file's text readable for `GET_ID`. Reads come from the loop's newest snapshot (one
//! snapshot per read, so a multi-value upload is one cycle's values); a write goes through
//! the [`Tuner`], the console's path: range-checked, applied at a cycle boundary, an event in
//! the record under `who = xcp`.
//!
//! | extension 0, address | what | access |
//! |---|---|---|
//! | `0x0001_0000 + 8·i` | input port i | read |
//! | `0x0002_0000 + 8·i` | output port i | read |
//! | `0x0003_0000 + 8·i` | runtime value i ([`crate::rt::hil::runtime_names`]) | read |
//! | `0x0004_0000 + 8·i` | tunable i | read, write (one whole value, or its parts in order) |
//! | `0x0010_0000` | the A2L text | read |
//!
//! A value too long for one command (classic CAN: a DOWNLOAD carries 6 bytes) comes in
//! parts: each the most a command carries ([`LoopMemory::with_max_write`]), in order from
//! the value's first byte. The bytes wait until the last part lands; then the value is
//! range-checked and applied whole, or refused whole. Any other partial write is refused.
//!
//! DAQ measures the inputs, outputs and runtime values, from the loop's feed (every cycle,
//! [`crate::rt::feed`]); the tunables and the A2L are read by upload only.

use std::sync::{Arc, Mutex};

use super::{ErrorCode, Memory};
use crate::rt::feed::{FeedClock, Layout};
use crate::rt::requests::{Tuner, WHO_XCP};
use crate::rt::tap::TapReader;

/// Base address of the input ports.
pub(crate) const INPUTS: u32 = 0x0001_0000;
/// Base address of the output ports.
pub const OUTPUTS: u32 = 0x0002_0000;
/// Base address of the runtime values.
pub const RUNTIME: u32 = 0x0003_0000;
/// Base address of the tunables.
pub const TUNABLES: u32 = 0x0004_0000;
/// Address of the A2L file's text.
pub const A2L: u32 = 0x0010_0000;
/// Bytes of one value.
pub(crate) const VALUE_BYTES: u32 = 8;
/// The most values a region holds (its address range).
pub(crate) const REGION_VALUES: u32 = 0x1_0000 / VALUE_BYTES;

/// A region of the map, by its base address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Region {
    /// Input ports.
    Inputs,
    /// Output ports.
    Outputs,
    /// Runtime values.
    Runtime,
    /// Tunables.
    Tunables,
}

impl Region {
    /// The region's base address.
    pub fn base(self) -> u32 {
        match self {
            Region::Inputs => INPUTS,
            Region::Outputs => OUTPUTS,
            Region::Runtime => RUNTIME,
            Region::Tunables => TUNABLES,
        }
    }

    /// The address of value `index` of the region; `None` past the region's range.
    pub fn address(self, index: usize) -> Option<u32> {
        let i = u32::try_from(index).ok().filter(|i| *i < REGION_VALUES)?;
        Some(self.base() + i * VALUE_BYTES)
    }

    fn of(addr: u32) -> Option<Self> {
        [
            Region::Inputs,
            Region::Outputs,
            Region::Runtime,
            Region::Tunables,
        ]
        .into_iter()
        .find(|s| addr >= s.base() && addr - s.base() < REGION_VALUES * VALUE_BYTES)
    }
}

/// The loop's memory as an XCP master sees it.
pub struct LoopMemory {
    reader: Arc<Mutex<TapReader>>,
    tuner: Tuner,
    a2l: Vec<u8>,
    readonly: bool,
    /// Writes refused (read-only, outside a characteristic, a bad value).
    pub writes_refused: u64,
    /// Tunables changed.
    pub writes_applied: u64,
    values: Vec<f64>,
    daq: Option<(Layout, FeedClock)>,
    /// The most bytes one write carries (a DOWNLOAD's `MAX_CTO` − 2).
    max_write: usize,
    /// A value coming in parts: its index, its bytes so far, the offset of the next part.
    staged: Option<(usize, [u8; 8], usize)>,
}

impl LoopMemory {
    /// The map over the loop's snapshots and the tuner; `a2l` is the A2L text; `readonly`
    /// refuses every write.
    pub fn new(reader: Arc<Mutex<TapReader>>, tuner: Tuner, a2l: Vec<u8>, readonly: bool) -> Self {
        Self {
            reader,
            tuner,
            a2l,
            readonly,
            writes_refused: 0,
            writes_applied: 0,
            values: Vec::new(),
            daq: None,
            max_write: 8,
            staged: None,
        }
    }

    /// The most bytes one write carries on this transport (`MAX_CTO` − 2); below 8 a value
    /// comes in parts of this length. Default 8: whole values only.
    pub fn with_max_write(mut self, n: usize) -> Self {
        self.max_write = n.max(1);
        self
    }

    /// Takes `data` at byte `at` of tunable `index` as a part of its value; the whole value
    /// once its last byte is in.
    fn part(&mut self, index: usize, at: usize, data: &[u8]) -> Result<Option<[u8; 8]>, ErrorCode> {
        let end = at + data.len();
        let staged = self.staged.take();
        // Parts are the most a command carries, except the last, in order from byte 0.
        if end > 8 || (end < 8 && data.len() != self.max_write) {
            return Err(ErrorCode::OutOfRange);
        }
        let mut bytes = match staged {
            _ if at == 0 => [0u8; 8],
            Some((i, b, next)) if i == index && next == at => b,
            _ => return Err(ErrorCode::OutOfRange),
        };
        bytes[at..end].copy_from_slice(data);
        if end == 8 {
            return Ok(Some(bytes));
        }
        self.staged = Some((index, bytes, end));
        Ok(None)
    }

    /// DAQ over the loop's feed: samples laid out as `layout`, its clock `clock`.
    pub fn with_daq(mut self, layout: Layout, clock: FeedClock) -> Self {
        self.daq = Some((layout, clock));
        self
    }

    /// The values of `seg` now, in index order.
    fn region_values(&mut self, seg: Region) {
        self.values.clear();
        match seg {
            Region::Tunables => self.values.extend(self.tuner.values()),
            _ => {
                let mut r = self.reader.lock().unwrap_or_else(|p| p.into_inner());
                let s = r.latest();
                let v = match seg {
                    Region::Inputs => &s.inputs,
                    Region::Outputs => &s.outputs,
                    _ => &s.runtime,
                };
                self.values.extend_from_slice(v);
            }
        }
    }
}

impl Memory for LoopMemory {
    fn read(&mut self, ext: u8, addr: u32, out: &mut [u8]) -> Result<(), ErrorCode> {
        if ext != 0 {
            return Err(ErrorCode::AccessDenied);
        }
        if addr >= A2L {
            let i = usize::try_from(addr - A2L).map_err(|_| ErrorCode::AccessDenied)?;
            let text = self
                .a2l
                .get(i..i + out.len())
                .ok_or(ErrorCode::AccessDenied)?;
            out.copy_from_slice(text);
            return Ok(());
        }
        let seg = Region::of(addr).ok_or(ErrorCode::AccessDenied)?;
        self.region_values(seg);
        // The whole block within the region's values, or nothing.
        let off = usize::try_from(addr - seg.base()).map_err(|_| ErrorCode::AccessDenied)?;
        if off + out.len() > self.values.len() * 8 {
            return Err(ErrorCode::AccessDenied);
        }
        for (k, b) in out.iter_mut().enumerate() {
            let at = off + k;
            *b = self.values[at / 8].to_le_bytes()[at % 8];
        }
        Ok(())
    }

    fn daq_offset(&self, ext: u8, addr: u32, len: usize) -> Option<usize> {
        let (l, _) = self.daq.as_ref()?;
        let region = Region::of(addr).filter(|_| ext == 0)?;
        // The sample's image: inputs, outputs, runtime, 8 bytes each.
        let (before, count) = match region {
            Region::Inputs => (0, l.inputs),
            Region::Outputs => (l.inputs, l.outputs),
            Region::Runtime => (l.inputs + l.outputs, l.runtime),
            Region::Tunables => return None,
        };
        let off = usize::try_from(addr - region.base()).ok()?;
        (len > 0 && off + len <= count * 8).then_some(before * 8 + off)
    }

    fn daq_clock_ns(&self) -> u64 {
        self.daq.as_ref().map_or(0, |(_, c)| c.now_ns())
    }

    fn write(&mut self, ext: u8, addr: u32, data: &[u8]) -> Result<(), ErrorCode> {
        let refuse = |m: &mut Self, e| {
            m.writes_refused += 1;
            Err(e)
        };
        if self.readonly {
            return refuse(self, ErrorCode::AccessDenied);
        }
        if ext != 0 || Region::of(addr) != Some(Region::Tunables) {
            return refuse(self, ErrorCode::AccessDenied);
        }
        let off = addr - TUNABLES;
        let Ok(index) = usize::try_from(off / VALUE_BYTES) else {
            return refuse(self, ErrorCode::AccessDenied);
        };
        if index >= self.tuner.tunables().len() {
            return refuse(self, ErrorCode::AccessDenied);
        }
        // A whole value, or a part of one: a partial float is no value to range-check, so
        // parts wait for the rest.
        let Ok(at) = usize::try_from(off % VALUE_BYTES) else {
            return refuse(self, ErrorCode::AccessDenied);
        };
        let bytes = match <[u8; 8]>::try_from(data) {
            Ok(b) if at == 0 => {
                self.staged = None;
                b
            }
            _ => match self.part(index, at, data) {
                Ok(Some(b)) => b,
                Ok(None) => return Ok(()),
                Err(e) => return refuse(self, e),
            },
        };
        match self.tuner.set(index, f64::from_le_bytes(bytes), WHO_XCP) {
            Ok(_) => {
                self.writes_applied += 1;
                Ok(())
            }
            Err(crate::rt::requests::TuneRefused::Busy) => refuse(self, ErrorCode::CmdBusy),
            Err(_) => refuse(self, ErrorCode::OutOfRange),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Tunable;

    /// A map of two tunables in 0 … 100, writes of at most 6 bytes (classic CAN); the
    /// receiver sees what reaches the loop.
    fn mem() -> (
        LoopMemory,
        crossbeam_channel::Receiver<crate::rt::requests::TuneRequest>,
    ) {
        let t = |name: &str| Tunable {
            name: name.into(),
            unit: "N",
            min: 0.0,
            max: 100.0,
            value: 1.0,
            doc: "",
        };
        let (tx, rx) = crate::rt::requests::tune_channel();
        let tuner = Tuner::new(tx, vec![t("a"), t("b")]);
        let (_w, r) = crate::rt::tap::tap(1, 1, 1, 1);
        let m =
            LoopMemory::new(Arc::new(Mutex::new(r)), tuner, Vec::new(), false).with_max_write(6);
        (m, rx)
    }

    #[test]
    fn a_value_in_parts_applies_whole_when_its_last_byte_lands() {
        let (mut m, rx) = mem();
        let b = TUNABLES + 8;
        let v = 42.5f64.to_le_bytes();
        assert_eq!(m.write(0, b, &v[..6]), Ok(()));
        assert!(
            rx.try_recv().is_err(),
            "nothing reaches the loop before the last part"
        );
        assert_eq!(m.write(0, b + 6, &v[6..]), Ok(()));
        let r = rx.try_recv().unwrap();
        assert_eq!((r.index, r.value, r.who), (1, 42.5, WHO_XCP));
        assert_eq!(m.writes_applied, 1);
        // Whole values still go at once.
        assert_eq!(m.write(0, TUNABLES, &7.0f64.to_le_bytes()), Ok(()));
        assert_eq!(rx.try_recv().unwrap().value, 7.0);
    }

    #[test]
    fn parts_out_of_order_short_or_out_of_limits_change_nothing() {
        let (mut m, rx) = mem();
        let v = 42.5f64.to_le_bytes();
        // The second part first, a short first part, a part of another value in between.
        assert_eq!(
            m.write(0, TUNABLES + 6, &v[6..]),
            Err(ErrorCode::OutOfRange)
        );
        assert_eq!(m.write(0, TUNABLES, &v[..4]), Err(ErrorCode::OutOfRange));
        assert_eq!(m.write(0, TUNABLES, &v[..6]), Ok(()));
        assert_eq!(m.write(0, TUNABLES + 8, &v[..6]), Ok(()));
        assert_eq!(
            m.write(0, TUNABLES + 6, &v[6..]),
            Err(ErrorCode::OutOfRange),
            "tunable 0's first part was dropped by tunable 1's"
        );
        // A whole value outside the limits, in parts: refused at the last.
        let big = 1e6f64.to_le_bytes();
        assert_eq!(m.write(0, TUNABLES, &big[..6]), Ok(()));
        assert_eq!(
            m.write(0, TUNABLES + 6, &big[6..]),
            Err(ErrorCode::OutOfRange)
        );
        assert_eq!(
            m.write(0, TUNABLES + 2, &v),
            Err(ErrorCode::OutOfRange),
            "unaligned"
        );
        assert!(rx.try_recv().is_err(), "nothing reached the loop");
        assert_eq!((m.writes_applied, m.writes_refused), (0, 5));
    }
}
