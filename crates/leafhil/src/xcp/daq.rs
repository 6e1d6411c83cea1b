//! Dynamic DAQ: the lists a master allocates and fills (FREE_DAQ … WRITE_DAQ), their modes,
//! start and stop, and the data packets (DTOs) each sample of the loop's feed produces.
//! Transport-free and clock-free like [`super::protocol`], whose [`super::protocol::Slave`]
//! hands it the DAQ commands.
//!
//! What [`processor_info`](Daq) and the resolution report is what this does: dynamic
//! configuration only, absolute ODT numbers as the packet identifier (one byte, so at most
//! [`MAX_ODTS`] ODTs over all lists), byte granularity, address extension 0 for every entry,
//! prescalers, optional timestamps of [`TIMESTAMP_BYTES`] bytes in microseconds of the
//! loop's own deadline clock — the `t_ns` of `loop.csv`, so a DAQ sample lines up with its
//! row — and `EV_DAQ_OVERLOAD` when the feed dropped a sample. No STIM, no PID_OFF, no
//! bitwise entries, no RESUME.
//!
//! A running list sends each of its ODTs once per firing of its event channel (divided by
//! its prescaler): ODT 0 carries the timestamp when the list's mode asks for it.

use super::{ErrorCode, Memory, u16_at, u32_at};
use crate::rt::feed::Sample;

/// DAQ command codes.
pub mod cmd {
    /// `CLEAR_DAQ_LIST`.
    pub(crate) const CLEAR_DAQ_LIST: u8 = 0xE3;
    /// `SET_DAQ_PTR`.
    pub const SET_DAQ_PTR: u8 = 0xE2;
    /// `WRITE_DAQ`.
    pub const WRITE_DAQ: u8 = 0xE1;
    /// `SET_DAQ_LIST_MODE`.
    pub const SET_DAQ_LIST_MODE: u8 = 0xE0;
    /// `GET_DAQ_LIST_MODE`.
    pub(crate) const GET_DAQ_LIST_MODE: u8 = 0xDF;
    /// `START_STOP_DAQ_LIST`.
    pub const START_STOP_DAQ_LIST: u8 = 0xDE;
    /// `START_STOP_SYNCH`.
    pub(crate) const START_STOP_SYNCH: u8 = 0xDD;
    /// `GET_DAQ_CLOCK`.
    pub(crate) const GET_DAQ_CLOCK: u8 = 0xDC;
    /// `GET_DAQ_PROCESSOR_INFO`.
    pub(crate) const GET_DAQ_PROCESSOR_INFO: u8 = 0xDA;
    /// `GET_DAQ_RESOLUTION_INFO`.
    pub(crate) const GET_DAQ_RESOLUTION_INFO: u8 = 0xD9;
    /// `GET_DAQ_LIST_INFO`.
    pub(crate) const GET_DAQ_LIST_INFO: u8 = 0xD8;
    /// `GET_DAQ_EVENT_INFO`.
    pub const GET_DAQ_EVENT_INFO: u8 = 0xD7;
    /// `FREE_DAQ`.
    pub(crate) const FREE_DAQ: u8 = 0xD6;
    /// `ALLOC_DAQ`.
    pub const ALLOC_DAQ: u8 = 0xD5;
    /// `ALLOC_ODT`.
    pub const ALLOC_ODT: u8 = 0xD4;
    /// `ALLOC_ODT_ENTRY`.
    pub const ALLOC_ODT_ENTRY: u8 = 0xD3;

    /// Whether `code` is one of the DAQ commands above.
    pub(crate) fn is_daq(code: u8) -> bool {
        matches!(code, 0xD3..=0xDA | 0xDC..=0xE3)
    }
}

/// `EV_DAQ_OVERLOAD`: samples were lost between two DTOs.
pub const EV_DAQ_OVERLOAD: u8 = 0x06;
/// The most dynamic DAQ lists.
pub(crate) const MAX_DAQ: u16 = 16;
/// The most ODTs over all lists: the absolute ODT number is one byte below the packet
/// identifiers of responses, errors, events and service requests (0xFC…0xFF).
pub const MAX_ODTS: usize = 0xFC;
/// The most ODT entries over all lists.
pub(crate) const MAX_ENTRIES: usize = 4096;
/// Bytes of a DTO's timestamp.
pub const TIMESTAMP_BYTES: usize = 4;
/// One timestamp tick \[ns\].
pub(crate) const TIMESTAMP_TICK_NS: u64 = 1_000;

/// `SET_DAQ_LIST_MODE` / `GET_DAQ_LIST_MODE` mode bits.
const MODE_SELECTED: u8 = 0x01;
const MODE_DIRECTION_STIM: u8 = 0x02;
const MODE_TIMESTAMP: u8 = 0x10;
const MODE_PID_OFF: u8 = 0x20;
const MODE_RUNNING: u8 = 0x40;
const MODE_ALTERNATING: u8 = 0x01;

/// An event channel: a cycle of the loop on which DAQ lists sample.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EventChannel {
    /// Its name (`GET_DAQ_EVENT_INFO`, the A2L's EVENT).
    pub name: String,
    /// It fires on every cycle whose number is a multiple of this (1: every cycle).
    pub every: u64,
    /// Its period \[ns\]: `every` loop steps.
    pub cycle_ns: u64,
}

impl EventChannel {
    /// The period as XCP states it: (cycle, unit) with unit the power of ten of
    /// nanoseconds (0: 1 ns … 9: 1 s), the coarsest that states it exactly (1 ms is (1, 6));
    /// (0, 0) — "not cyclic" — for a period no byte can state exactly.
    pub(crate) fn time_cycle(&self) -> (u8, u8) {
        let (mut n, mut unit) = (self.cycle_ns, 0u8);
        while unit < 9 && n >= 10 && n.is_multiple_of(10) {
            n /= 10;
            unit += 1;
        }
        match u8::try_from(n) {
            Ok(c) if c > 0 => (c, unit),
            _ => (0, 0),
        }
    }
}

/// The largest ODT entry for DTOs of `max_dto` bytes \[bytes\]: a byte's range, within one
/// DTO after its identifier (`GET_DAQ_RESOLUTION_INFO` and the A2L's DAQ say it).
pub(crate) fn max_entry_size(max_dto: usize) -> u8 {
    u8::try_from(max_dto.saturating_sub(1)).unwrap_or(u8::MAX)
}

/// The channels of a loop of step `step_ns`: every cycle, and every tenth.
pub fn loop_events(step_ns: u64) -> Vec<EventChannel> {
    vec![
        EventChannel {
            name: "cycle".into(),
            every: 1,
            cycle_ns: step_ns,
        },
        EventChannel {
            name: "cycle_10".into(),
            every: 10,
            cycle_ns: step_ns.saturating_mul(10),
        },
    ]
}

/// An ODT entry as written: where its bytes lie in a sample's image, and how many.
#[derive(Debug, Clone, Copy, Default)]
struct Entry {
    offset: usize,
    len: usize,
}

#[derive(Debug, Default)]
struct Odt {
    /// Allocated entries; an unwritten one has length 0 and adds nothing.
    entries: Vec<Entry>,
    allocated: bool,
}

impl Odt {
    fn bytes(&self) -> usize {
        self.entries.iter().map(|e| e.len).sum()
    }
}

/// One DAQ list as the master configured it.
#[derive(Debug, Default)]
pub(crate) struct List {
    odts: Vec<Odt>,
    first_pid: u8,
    event: Option<u16>,
    prescaler: u8,
    priority: u8,
    timestamp: bool,
    selected: bool,
    running: bool,
    /// Firings of its event since it last sent.
    count: u8,
}

/// How far the allocation sequence (FREE_DAQ, ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY) got.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Stage {
    Freed,
    Lists,
    Odts,
    Entries,
}

/// The DAQ lists of a session and what they sent.
pub struct Daq {
    events: Vec<EventChannel>,
    max_dto: usize,
    lists: Vec<List>,
    stage: Stage,
    ptr: Option<(usize, usize, usize)>,
    /// The sample's values as little-endian bytes, what entries point into.
    image: Vec<u8>,
    packet: Vec<u8>,
    last_cycle: Option<u64>,
    /// The most data packets a second the lists may send (XCP on CAN's share of the bus).
    budget_per_s: Option<f64>,
    /// Data packets sent.
    pub dtos: u64,
    /// Gaps in the feed reported by `EV_DAQ_OVERLOAD`.
    pub overloads: u64,
    /// Starts refused because the lists would send more than the budget.
    pub load_refusals: u64,
    /// The last such refusal: (packets a second the lists would send, the budget).
    pub last_load_refusal: Option<(f64, f64)>,
}

impl Daq {
    /// DAQ on `events`, its DTOs at most `max_dto` bytes.
    pub fn new(events: Vec<EventChannel>, max_dto: u16) -> Self {
        Self {
            events,
            max_dto: usize::from(max_dto),
            lists: Vec::new(),
            stage: Stage::Freed,
            ptr: None,
            image: Vec::new(),
            packet: Vec::with_capacity(usize::from(max_dto)),
            last_cycle: None,
            budget_per_s: None,
            dtos: 0,
            overloads: 0,
            load_refusals: 0,
            last_load_refusal: None,
        }
    }

    /// Limits the lists to `per_s` data packets a second: a start that would send more is
    /// refused with `ERR_DAQ_CONFIG` (XCP on CAN, where DTOs share the rig's bus).
    pub(crate) fn with_budget(mut self, per_s: f64) -> Self {
        self.budget_per_s = Some(per_s);
        self
    }

    /// Data packets a second the lists running, and those `also` picks, send: each list's
    /// ODTs at its event's rate over its prescaler.
    pub(crate) fn packets_per_s(&self, also: impl Fn(usize, &List) -> bool) -> f64 {
        self.lists
            .iter()
            .enumerate()
            .filter(|(i, l)| l.running || also(*i, l))
            .filter_map(|(_, l)| {
                let ev = self.events.get(usize::from(l.event?))?;
                let hz = 1e9 / ev.cycle_ns.max(1) as f64;
                Some(l.odts.len() as f64 * hz / f64::from(l.prescaler.max(1)))
            })
            .sum()
    }

    /// `ERR_DAQ_CONFIG` if the lists running and those `also` picks would pass the budget.
    fn within_budget(&mut self, also: impl Fn(usize, &List) -> bool) -> Result<(), ErrorCode> {
        let Some(budget) = self.budget_per_s else {
            return Ok(());
        };
        let need = self.packets_per_s(also);
        // A hair of slack: rates are sums of quotients.
        if need > budget * (1.0 + 1e-9) {
            self.load_refusals += 1;
            self.last_load_refusal = Some((need, budget));
            return Err(ErrorCode::DaqConfig);
        }
        Ok(())
    }

    /// The event channels.
    pub fn events(&self) -> &[EventChannel] {
        &self.events
    }

    /// Whether any list runs (the feed must be armed).
    pub fn running(&self) -> bool {
        self.lists.iter().any(|l| l.running)
    }

    /// Stops and frees every list (CONNECT, DISCONNECT).
    pub fn reset(&mut self) {
        self.lists.clear();
        self.stage = Stage::Freed;
        self.ptr = None;
        self.last_cycle = None;
    }

    fn max_entry(&self) -> usize {
        usize::from(max_entry_size(self.max_dto))
    }

    fn list(&mut self, p: &[u8], at: usize) -> Result<&mut List, ErrorCode> {
        let i = usize::from(u16_at(p, at));
        self.lists.get_mut(i).ok_or(ErrorCode::OutOfRange)
    }

    /// Processes DAQ command `code` (its packet `p`) into `out` (which holds the `RES`
    /// already); `now_ns` is the loop's clock for `GET_DAQ_CLOCK`. One method a command.
    pub fn command(
        &mut self,
        code: u8,
        p: &[u8],
        mem: &mut dyn Memory,
        now_ns: u64,
        out: &mut Vec<u8>,
    ) -> Result<(), ErrorCode> {
        match code {
            cmd::GET_DAQ_PROCESSOR_INFO => self.get_daq_processor_info(out),
            cmd::GET_DAQ_RESOLUTION_INFO => self.get_daq_resolution_info(out),
            cmd::GET_DAQ_EVENT_INFO => self.get_daq_event_info(p, out),
            cmd::GET_DAQ_CLOCK => self.get_daq_clock(now_ns, out),
            cmd::FREE_DAQ => self.free_daq(),
            cmd::ALLOC_DAQ => self.alloc_daq(p),
            cmd::ALLOC_ODT => self.alloc_odt(p),
            cmd::ALLOC_ODT_ENTRY => self.alloc_odt_entry(p),
            cmd::SET_DAQ_PTR => self.set_daq_ptr(p),
            cmd::WRITE_DAQ => self.write_daq(p, mem),
            cmd::CLEAR_DAQ_LIST => self.clear_daq_list(p),
            cmd::SET_DAQ_LIST_MODE => self.set_daq_list_mode(p),
            cmd::GET_DAQ_LIST_MODE => self.get_daq_list_mode(p, out),
            cmd::GET_DAQ_LIST_INFO => self.get_daq_list_info(p, out),
            cmd::START_STOP_DAQ_LIST => self.start_stop_daq_list(p, out),
            cmd::START_STOP_SYNCH => self.start_stop_synch(p),
            _ => Err(ErrorCode::CmdUnknown),
        }
    }

    /// `GET_DAQ_PROCESSOR_INFO`.
    fn get_daq_processor_info(&mut self, out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        // DYNAMIC | PRESCALER_SUPPORTED | TIMESTAMP_SUPPORTED | OVERLOAD_EVENT.
        let props = 0x01 | 0x02 | 0x10 | 0x80;
        let [a, b] = MAX_DAQ.to_le_bytes();
        let [c, d] = u16::try_from(self.events.len())
            .unwrap_or(u16::MAX)
            .to_le_bytes();
        // MIN_DAQ 0 (no predefined lists); key byte: absolute ODT number, one address
        // extension for all DAQ (0b11 << 4), default optimisation.
        out.extend_from_slice(&[props, a, b, c, d, 0x00, 0x30]);
        Ok(())
    }

    /// `GET_DAQ_RESOLUTION_INFO`.
    fn get_daq_resolution_info(&mut self, out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        let e = u8::try_from(self.max_entry()).unwrap_or(u8::MAX);
        // Timestamp mode: unit 1 µs (3 << 4), not fixed, four bytes (0b100); one tick.
        out.extend_from_slice(&[1, e, 1, 0, 0x34, 1, 0]);
        Ok(())
    }

    /// `GET_DAQ_EVENT_INFO`.
    fn get_daq_event_info(&mut self, p: &[u8], out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        super::need(p, 4)?;
        let ev = self
            .events
            .get(usize::from(u16_at(p, 2)))
            .ok_or(ErrorCode::OutOfRange)?;
        let (cycle, unit) = ev.time_cycle();
        let name_len = u8::try_from(ev.name.len()).unwrap_or(0);
        // DAQ direction, consistency per DAQ list (one sample fills all its ODTs);
        // any number of lists; priority 0.
        out.extend_from_slice(&[0x04 | 0x40, 0xFF, name_len, cycle, unit, 0]);
        Ok(())
    }

    /// `GET_DAQ_CLOCK`.
    fn get_daq_clock(&mut self, now_ns: u64, out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        out.extend_from_slice(&[0, 0, 0]);
        out.extend_from_slice(&ticks(now_ns).to_le_bytes());
        Ok(())
    }

    /// `FREE_DAQ`.
    fn free_daq(&mut self) -> Result<(), ErrorCode> {
        self.stop_all()?;
        self.reset();
        Ok(())
    }

    /// `ALLOC_DAQ`.
    fn alloc_daq(&mut self, p: &[u8]) -> Result<(), ErrorCode> {
        super::need(p, 4)?;
        self.stop_all()?;
        if self.stage != Stage::Freed {
            return Err(ErrorCode::Sequence);
        }
        let n = u16_at(p, 2);
        if n > MAX_DAQ {
            return Err(ErrorCode::MemoryOverflow);
        }
        self.lists = (0..n).map(|_| List::default()).collect();
        self.stage = Stage::Lists;
        Ok(())
    }

    /// `ALLOC_ODT`.
    fn alloc_odt(&mut self, p: &[u8]) -> Result<(), ErrorCode> {
        super::need(p, 5)?;
        self.stop_all()?;
        if !matches!(self.stage, Stage::Lists | Stage::Odts) {
            return Err(ErrorCode::Sequence);
        }
        let n = usize::from(p[4]);
        let used: usize = self.lists.iter().map(|l| l.odts.len()).sum();
        let l = self.list(p, 2)?;
        if !l.odts.is_empty() {
            return Err(ErrorCode::Sequence);
        }
        if used + n > MAX_ODTS {
            return Err(ErrorCode::MemoryOverflow);
        }
        l.odts = (0..n).map(|_| Odt::default()).collect();
        // Absolute ODT numbers: the lists' ODTs numbered one after the other.
        let mut pid = 0usize;
        for l in &mut self.lists {
            l.first_pid = u8::try_from(pid).unwrap_or(0);
            pid += l.odts.len();
        }
        self.stage = Stage::Odts;
        Ok(())
    }

    /// `ALLOC_ODT_ENTRY`.
    fn alloc_odt_entry(&mut self, p: &[u8]) -> Result<(), ErrorCode> {
        super::need(p, 6)?;
        self.stop_all()?;
        if !matches!(self.stage, Stage::Odts | Stage::Entries) {
            return Err(ErrorCode::Sequence);
        }
        let n = usize::from(p[5]);
        let used: usize = self
            .lists
            .iter()
            .flat_map(|l| &l.odts)
            .map(|o| o.entries.len())
            .sum();
        let odt = usize::from(p[4]);
        let o = self
            .list(p, 2)?
            .odts
            .get_mut(odt)
            .ok_or(ErrorCode::OutOfRange)?;
        if o.allocated {
            return Err(ErrorCode::Sequence);
        }
        if used + n > MAX_ENTRIES {
            return Err(ErrorCode::MemoryOverflow);
        }
        o.entries = vec![Entry::default(); n];
        o.allocated = true;
        self.stage = Stage::Entries;
        Ok(())
    }

    /// `SET_DAQ_PTR`.
    fn set_daq_ptr(&mut self, p: &[u8]) -> Result<(), ErrorCode> {
        super::need(p, 6)?;
        let (odt, entry) = (usize::from(p[4]), usize::from(p[5]));
        let daq = usize::from(u16_at(p, 2));
        let l = self.list(p, 2)?;
        if l.running {
            return Err(ErrorCode::DaqActive);
        }
        let o = l.odts.get(odt).ok_or(ErrorCode::OutOfRange)?;
        if entry >= o.entries.len() {
            return Err(ErrorCode::OutOfRange);
        }
        self.ptr = Some((daq, odt, entry));
        Ok(())
    }

    /// `WRITE_DAQ`.
    fn write_daq(&mut self, p: &[u8], mem: &mut dyn Memory) -> Result<(), ErrorCode> {
        super::need(p, 8)?;
        let (bit, size, ext, addr) = (p[1], usize::from(p[2]), p[3], u32_at(p, 4));
        let (daq, odt, entry) = self.ptr.ok_or(ErrorCode::Sequence)?;
        // Bitwise entries (a bit offset other than 0xFF) are not supported.
        if bit != 0xFF || size == 0 || size > self.max_entry() {
            return Err(ErrorCode::OutOfRange);
        }
        let max_dto = self.max_dto;
        let o = self
            .lists
            .get_mut(daq)
            .and_then(|l| l.odts.get_mut(odt))
            .ok_or(ErrorCode::OutOfRange)?;
        if entry >= o.entries.len() {
            return Err(ErrorCode::OutOfRange);
        }
        // The ODT must still fit one DTO behind its identifier.
        if 1 + o.bytes() - o.entries[entry].len + size > max_dto {
            return Err(ErrorCode::OutOfRange);
        }
        let offset = mem
            .daq_offset(ext, addr, size)
            .ok_or(ErrorCode::AccessDenied)?;
        o.entries[entry] = Entry { offset, len: size };
        self.ptr = Some((daq, odt, entry + 1));
        Ok(())
    }

    /// `CLEAR_DAQ_LIST`.
    fn clear_daq_list(&mut self, p: &[u8]) -> Result<(), ErrorCode> {
        super::need(p, 4)?;
        let l = self.list(p, 2)?;
        if l.running {
            return Err(ErrorCode::DaqActive);
        }
        for o in &mut l.odts {
            o.entries.iter_mut().for_each(|e| *e = Entry::default());
        }
        Ok(())
    }

    /// `SET_DAQ_LIST_MODE`.
    fn set_daq_list_mode(&mut self, p: &[u8]) -> Result<(), ErrorCode> {
        super::need(p, 8)?;
        let (mode, event, prescaler, priority) = (p[1], u16_at(p, 4), p[6], p[7]);
        if mode & (MODE_DIRECTION_STIM | MODE_PID_OFF | MODE_ALTERNATING) != 0 {
            return Err(ErrorCode::ModeNotValid);
        }
        if usize::from(event) >= self.events.len() || prescaler == 0 {
            return Err(ErrorCode::OutOfRange);
        }
        let l = self.list(p, 2)?;
        if l.running {
            return Err(ErrorCode::DaqActive);
        }
        l.event = Some(event);
        l.prescaler = prescaler;
        l.priority = priority;
        l.timestamp = mode & MODE_TIMESTAMP != 0;
        Ok(())
    }

    /// `GET_DAQ_LIST_MODE`.
    fn get_daq_list_mode(&mut self, p: &[u8], out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        super::need(p, 4)?;
        let l = self.list(p, 2)?;
        let bit = |on: bool, b: u8| if on { b } else { 0 };
        let mode = bit(l.selected, MODE_SELECTED)
            | bit(l.timestamp, MODE_TIMESTAMP)
            | bit(l.running, MODE_RUNNING);
        let [e0, e1] = l.event.unwrap_or(0).to_le_bytes();
        out.extend_from_slice(&[mode, 0, 0, e0, e1, l.prescaler, l.priority]);
        Ok(())
    }

    /// `GET_DAQ_LIST_INFO`.
    fn get_daq_list_info(&mut self, p: &[u8], out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        super::need(p, 4)?;
        let l = self.list(p, 2)?;
        let odts = u8::try_from(l.odts.len()).unwrap_or(u8::MAX);
        let entries = l.odts.iter().map(|o| o.entries.len()).max().unwrap_or(0);
        let entries = u8::try_from(entries).unwrap_or(u8::MAX);
        // A DAQ-only list, its event free to choose.
        out.extend_from_slice(&[0x04, odts, entries, 0, 0]);
        Ok(())
    }

    /// `START_STOP_DAQ_LIST`.
    fn start_stop_daq_list(&mut self, p: &[u8], out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        super::need(p, 4)?;
        let mode = p[1];
        let max_dto = self.max_dto;
        let daq = usize::from(u16_at(p, 2));
        if mode == 1 && self.lists.get(daq).is_some() {
            self.within_budget(|i, _| i == daq)?;
        }
        let l = self.list(p, 2)?;
        match mode {
            0 => l.running = false,
            1 | 2 => {
                check(l, max_dto)?;
                if mode == 1 {
                    l.running = true;
                    l.count = 0;
                } else {
                    l.selected = true;
                }
            }
            _ => return Err(ErrorCode::ModeNotValid),
        }
        out.push(l.first_pid);
        if !self.running() {
            self.last_cycle = None;
        }
        Ok(())
    }

    /// `START_STOP_SYNCH`.
    fn start_stop_synch(&mut self, p: &[u8]) -> Result<(), ErrorCode> {
        super::need(p, 2)?;
        match p[1] {
            0 => self.lists.iter_mut().for_each(|l| l.running = false),
            1 | 2 => {
                let start = p[1] == 1;
                if start {
                    self.within_budget(|_, l| l.selected)?;
                }
                for l in self.lists.iter_mut().filter(|l| l.selected) {
                    l.running = start;
                    l.count = 0;
                    l.selected = false;
                }
            }
            _ => return Err(ErrorCode::ModeNotValid),
        }
        if !self.running() {
            self.last_cycle = None;
        }
        Ok(())
    }

    /// Reconfiguring while lists run is refused, as the standard allows.
    fn stop_all(&self) -> Result<(), ErrorCode> {
        if self.running() {
            Err(ErrorCode::DaqActive)
        } else {
            Ok(())
        }
    }

    /// The DTOs of one sample, each handed to `emit` (and an `EV_DAQ_OVERLOAD` first when
    /// samples went missing since the last).
    pub fn sample(&mut self, s: &Sample<'_>, emit: &mut dyn FnMut(&[u8])) {
        if !self.running() {
            return;
        }
        if self.last_cycle.is_some_and(|c| s.cycle > c + 1) {
            self.overloads += 1;
            emit(&[super::pid::EV, EV_DAQ_OVERLOAD]);
        }
        self.last_cycle = Some(s.cycle);
        self.image.resize(s.values.len() * 8, 0);
        for (b, v) in self.image.chunks_exact_mut(8).zip(s.values) {
            b.copy_from_slice(&v.to_le_bytes());
        }
        let ts = ticks(s.t_ns).to_le_bytes();
        for l in self.lists.iter_mut().filter(|l| l.running) {
            let Some(ev) = l.event.and_then(|e| self.events.get(usize::from(e))) else {
                continue;
            };
            if !s.cycle.is_multiple_of(ev.every.max(1)) {
                continue;
            }
            l.count = l.count.saturating_add(1);
            if l.count < l.prescaler {
                continue;
            }
            l.count = 0;
            for (j, o) in l.odts.iter().enumerate() {
                self.packet.clear();
                self.packet
                    .push(l.first_pid.wrapping_add(u8::try_from(j).unwrap_or(0)));
                if j == 0 && l.timestamp {
                    self.packet.extend_from_slice(&ts);
                }
                for e in o.entries.iter().filter(|e| e.len > 0) {
                    match self.image.get(e.offset..e.offset + e.len) {
                        Some(b) => self.packet.extend_from_slice(b),
                        // A layout narrower than the entry (never, from the loop's feed):
                        // the bytes are there, zero, so the packet keeps its shape.
                        None => self.packet.resize(self.packet.len() + e.len, 0),
                    }
                }
                emit(&self.packet);
                self.dtos += 1;
            }
        }
    }
}

/// Whether a list can start: an event, at least one ODT, each fitting one DTO with its
/// identifier and (ODT 0) the timestamp.
fn check(l: &List, max_dto: usize) -> Result<(), ErrorCode> {
    if l.event.is_none() || l.odts.is_empty() {
        return Err(ErrorCode::DaqConfig);
    }
    for (j, o) in l.odts.iter().enumerate() {
        let ts = if j == 0 && l.timestamp {
            TIMESTAMP_BYTES
        } else {
            0
        };
        if 1 + ts + o.bytes() > max_dto {
            return Err(ErrorCode::DaqConfig);
        }
    }
    Ok(())
}

/// The DAQ clock at `ns`: microseconds, wrapping at 32 bits as the four-byte timestamp does.
pub fn ticks(ns: u64) -> u32 {
    // The timestamp is a wrapping counter by definition: its low 32 bits are its value.
    ((ns / TIMESTAMP_TICK_NS) & 0xFFFF_FFFF) as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::xcp::protocol::{RESOURCE_DAQ, Slave, SlaveInfo, key_for};

    /// Eight float64 values at 0x1000 (the sample's image, one for one); nothing writable.
    struct Image;

    impl Memory for Image {
        fn read(&mut self, _: u8, _: u32, _: &mut [u8]) -> Result<(), ErrorCode> {
            Err(ErrorCode::AccessDenied)
        }
        fn write(&mut self, _: u8, _: u32, _: &[u8]) -> Result<(), ErrorCode> {
            Err(ErrorCode::AccessDenied)
        }
        fn daq_offset(&self, ext: u8, addr: u32, len: usize) -> Option<usize> {
            let off = usize::try_from(addr.checked_sub(0x1000)?).ok()?;
            (ext == 0 && off + len <= 64).then_some(off)
        }
        fn daq_clock_ns(&self) -> u64 {
            7_000_123_456
        }
    }

    fn slave(max_dto: u16, secret: Option<&[u8]>, protect_daq: bool) -> Slave {
        Slave::new(
            SlaveInfo {
                secret: secret.map(<[u8]>::to_vec),
                protect_daq,
                ..SlaveInfo::plain(8, max_dto, loop_events(1_000_000))
            },
            Box::new(|b: &mut [u8]| {
                b.fill(3);
                true
            }),
        )
    }

    fn ask(s: &mut Slave, p: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        assert!(s.handle(p, &mut Image, &mut out), "{p:02X?} answered");
        out
    }

    fn ok(s: &mut Slave, p: &[u8]) -> Vec<u8> {
        let r = ask(s, p);
        assert_eq!(r[0], 0xFF, "{p:02X?} → {r:02X?}");
        r
    }

    fn err(s: &mut Slave, p: &[u8]) -> u8 {
        let r = ask(s, p);
        assert_eq!(r[0], 0xFE, "{p:02X?} → {r:02X?}");
        r[1]
    }

    /// Values 0.5, 1.5, … 7.5, the cycle's number in the last.
    fn sample(s: &mut Slave, cycle: u64) -> Vec<Vec<u8>> {
        let mut v: Vec<f64> = (0..8).map(|i| i as f64 + 0.5).collect();
        v[7] = cycle as f64;
        let mut dtos = Vec::new();
        s.daq_sample(
            &Sample {
                cycle,
                t_ns: cycle * 1_000_000,
                values: &v,
            },
            &mut |d| dtos.push(d.to_vec()),
        );
        dtos
    }

    /// One list of two ODTs: [value 1, the low half of value 2], [value 7].
    fn configure(s: &mut Slave, mode: u8, event: u8, prescaler: u8) {
        ok(s, &[cmd::FREE_DAQ]);
        ok(s, &[cmd::ALLOC_DAQ, 0, 1, 0]);
        ok(s, &[cmd::ALLOC_ODT, 0, 0, 0, 2]);
        ok(s, &[cmd::ALLOC_ODT_ENTRY, 0, 0, 0, 0, 2]);
        ok(s, &[cmd::ALLOC_ODT_ENTRY, 0, 0, 0, 1, 1]);
        ok(s, &[cmd::SET_DAQ_PTR, 0, 0, 0, 0, 0]);
        ok(s, &[cmd::WRITE_DAQ, 0xFF, 8, 0, 0x08, 0x10, 0, 0]);
        ok(s, &[cmd::WRITE_DAQ, 0xFF, 4, 0, 0x10, 0x10, 0, 0]);
        ok(s, &[cmd::SET_DAQ_PTR, 0, 0, 0, 1, 0]);
        ok(s, &[cmd::WRITE_DAQ, 0xFF, 8, 0, 0x38, 0x10, 0, 0]);
        ok(
            s,
            &[cmd::SET_DAQ_LIST_MODE, mode, 0, 0, event, 0, prescaler, 0],
        );
    }

    #[test]
    fn the_slave_reports_its_daq_as_the_standard_lays_it_out() {
        let mut s = slave(8, None, false);
        // RESOURCE: CAL/PAG and DAQ.
        assert_eq!(ok(&mut s, &[0xFF, 0])[1], 0x05);
        // DYNAMIC, PRESCALER, TIMESTAMP, OVERLOAD_EVENT; MAX_DAQ 16; two events; MIN_DAQ 0;
        // absolute ODT numbers, one address extension for all.
        assert_eq!(
            ok(&mut s, &[cmd::GET_DAQ_PROCESSOR_INFO]),
            [0xFF, 0x93, 16, 0, 2, 0, 0, 0x30]
        );
        // Byte granularity, entries up to MAX_DTO − 1 (CAN: 7), no STIM, 4-byte timestamps
        // in 1 µs, one tick.
        assert_eq!(
            ok(&mut s, &[cmd::GET_DAQ_RESOLUTION_INFO]),
            [0xFF, 1, 7, 1, 0, 0x34, 1, 0]
        );
        // Event 1: every tenth 1 ms cycle, 10 ms as (1, 10^7 ns); its name by upload.
        assert_eq!(
            ok(&mut s, &[cmd::GET_DAQ_EVENT_INFO, 0, 1, 0]),
            [0xFF, 0x44, 0xFF, 8, 1, 7, 0]
        );
        assert_eq!(&ok(&mut s, &[0xF5, 7])[1..], b"cycle_1");
        assert_eq!(&ok(&mut s, &[0xF5, 1])[1..], b"0");
        assert_eq!(err(&mut s, &[0xF5, 1]), 0x24, "past the name");
        assert_eq!(
            ok(&mut s, &[cmd::GET_DAQ_EVENT_INFO, 0, 0, 0])[3..6],
            [5, 1, 6],
            "event 0: 'cycle', 1 ms as (1, 10^6 ns)"
        );
        assert_eq!(err(&mut s, &[cmd::GET_DAQ_EVENT_INFO, 0, 2, 0]), 0x22);
        // The DAQ clock: the loop's, in µs.
        let r = ok(&mut s, &[cmd::GET_DAQ_CLOCK]);
        assert_eq!(r[4..8], ticks(7_000_123_456).to_le_bytes());
        assert_eq!(ticks(7_000_123_456), 7_000_123);
    }

    #[test]
    fn a_running_list_sends_its_odts_each_cycle_with_the_loops_timestamp() {
        let mut s = slave(32, None, false);
        ok(&mut s, &[0xFF, 0]);
        configure(&mut s, 0x10, 0, 1);
        assert!(sample(&mut s, 1).is_empty(), "nothing before it starts");
        // Select, then start the selected: the first PID is 0.
        assert_eq!(ok(&mut s, &[cmd::START_STOP_DAQ_LIST, 2, 0, 0]), [0xFF, 0]);
        assert!(!s.daq_running());
        ok(&mut s, &[cmd::START_STOP_SYNCH, 1]);
        assert!(s.daq_running());
        assert_eq!(ok(&mut s, &[0xFD])[1], 0x40, "GET_STATUS: DAQ running");
        assert_eq!(
            ok(&mut s, &[cmd::GET_DAQ_LIST_MODE, 0, 0, 0]),
            [0xFF, 0x50, 0, 0, 0, 0, 1, 0]
        );
        let d = sample(&mut s, 42);
        assert_eq!(d.len(), 2);
        let mut odt0 = vec![0x00];
        odt0.extend_from_slice(&42_000u32.to_le_bytes());
        odt0.extend_from_slice(&1.5f64.to_le_bytes());
        odt0.extend_from_slice(&2.5f64.to_le_bytes()[..4]);
        assert_eq!(
            d[0], odt0,
            "PID 0, the timestamp in µs, value 1, half of value 2"
        );
        let mut odt1 = vec![0x01];
        odt1.extend_from_slice(&42.0f64.to_le_bytes());
        assert_eq!(d[1], odt1);
        assert_eq!(s.daq().dtos, 2);
        // Reconfiguring a running list is refused; stopping all ends the DTOs.
        assert_eq!(err(&mut s, &[cmd::FREE_DAQ]), 0x11, "ERR_DAQ_ACTIVE");
        assert_eq!(err(&mut s, &[cmd::SET_DAQ_PTR, 0, 0, 0, 0, 0]), 0x11);
        ok(&mut s, &[cmd::START_STOP_SYNCH, 0]);
        assert!(sample(&mut s, 43).is_empty());
        // DISCONNECT frees the lists.
        ok(&mut s, &[cmd::START_STOP_DAQ_LIST, 1, 0, 0]);
        ok(&mut s, &[0xFE]);
        ok(&mut s, &[0xFF, 0]);
        assert_eq!(err(&mut s, &[cmd::START_STOP_DAQ_LIST, 1, 0, 0]), 0x22);
    }

    #[test]
    fn events_prescalers_and_a_gap_in_the_feed() {
        let mut s = slave(16, None, false);
        ok(&mut s, &[0xFF, 0]);
        // Every tenth cycle, prescaler 2: cycles 0, 20, 40 …; no timestamp.
        configure(&mut s, 0x00, 1, 2);
        ok(&mut s, &[cmd::START_STOP_DAQ_LIST, 1, 0, 0]);
        let sent: Vec<u64> = (0..50).filter(|c| !sample(&mut s, *c).is_empty()).collect();
        assert_eq!(sent, [10, 30]);
        assert_eq!(sample(&mut s, 50)[0].len(), 1 + 8 + 4, "no timestamp");
        // A missing cycle: EV_DAQ_OVERLOAD before the next DTOs.
        let d = sample(&mut s, 70);
        assert_eq!(d[0], [0xFD, EV_DAQ_OVERLOAD]);
        assert_eq!(s.daq().overloads, 1);
    }

    #[test]
    fn what_the_slave_cannot_do_is_refused_with_the_standards_code() {
        let mut s = slave(16, None, false);
        ok(&mut s, &[0xFF, 0]);
        assert_eq!(
            err(&mut s, &[cmd::ALLOC_ODT, 0, 0, 0, 1]),
            0x29,
            "no lists yet"
        );
        assert_eq!(
            err(&mut s, &[cmd::ALLOC_DAQ, 0, 17, 0]),
            0x30,
            "past MAX_DAQ"
        );
        ok(&mut s, &[cmd::ALLOC_DAQ, 0, 2, 0]);
        assert_eq!(err(&mut s, &[cmd::ALLOC_DAQ, 0, 1, 0]), 0x29, "twice");
        assert_eq!(err(&mut s, &[cmd::ALLOC_ODT_ENTRY, 0, 0, 0, 0, 1]), 0x29);
        assert_eq!(
            err(&mut s, &[cmd::ALLOC_ODT, 0, 2, 0, 1]),
            0x22,
            "no list 2"
        );
        assert_eq!(
            err(&mut s, &[cmd::ALLOC_ODT, 0, 0, 0, 253]),
            0x30,
            "past 252 ODTs"
        );
        ok(&mut s, &[cmd::ALLOC_ODT, 0, 0, 0, 1]);
        ok(&mut s, &[cmd::ALLOC_ODT, 0, 1, 0, 1]);
        assert_eq!(
            err(&mut s, &[cmd::START_STOP_DAQ_LIST, 2, 1, 0]),
            0x2A,
            "no event: ERR_DAQ_CONFIG"
        );
        ok(&mut s, &[cmd::ALLOC_ODT_ENTRY, 0, 0, 0, 0, 3]);
        assert_eq!(
            err(&mut s, &[cmd::WRITE_DAQ, 0xFF, 8, 0, 0, 0, 1, 0]),
            0x29,
            "no pointer"
        );
        ok(&mut s, &[cmd::SET_DAQ_PTR, 0, 0, 0, 0, 1]);
        assert_eq!(err(&mut s, &[cmd::SET_DAQ_PTR, 0, 0, 0, 0, 3]), 0x22);
        assert_eq!(
            err(&mut s, &[cmd::WRITE_DAQ, 0, 1, 0, 0, 0x10, 0, 0]),
            0x22,
            "a bit"
        );
        assert_eq!(
            err(&mut s, &[cmd::WRITE_DAQ, 0xFF, 16, 0, 0, 0x10, 0, 0]),
            0x22
        );
        assert_eq!(
            err(&mut s, &[cmd::WRITE_DAQ, 0xFF, 8, 0, 0, 0x20, 0, 0]),
            0x24,
            "not measurable"
        );
        ok(&mut s, &[cmd::WRITE_DAQ, 0xFF, 8, 0, 0, 0x10, 0, 0]);
        ok(&mut s, &[cmd::WRITE_DAQ, 0xFF, 7, 0, 8, 0x10, 0, 0]);
        assert_eq!(
            err(&mut s, &[cmd::WRITE_DAQ, 0xFF, 1, 0, 0, 0x10, 0, 0]),
            0x22,
            "the ODT would not fit MAX_DTO 16"
        );
        assert_eq!(
            err(&mut s, &[cmd::SET_DAQ_LIST_MODE, 0x02, 0, 0, 0, 0, 1, 0]),
            0x27,
            "STIM"
        );
        assert_eq!(
            err(&mut s, &[cmd::SET_DAQ_LIST_MODE, 0, 0, 0, 2, 0, 1, 0]),
            0x22,
            "event 2"
        );
        assert_eq!(
            err(&mut s, &[cmd::SET_DAQ_LIST_MODE, 0, 0, 0, 0, 0, 0, 0]),
            0x22
        );
        ok(&mut s, &[cmd::SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0]);
        assert_eq!(
            err(&mut s, &[cmd::START_STOP_DAQ_LIST, 1, 0, 0]),
            0x2A,
            "15 bytes and a timestamp do not fit 16"
        );
        assert_eq!(err(&mut s, &[cmd::ALLOC_DAQ, 0]), 0x21, "short");
    }

    #[test]
    fn protected_daq_needs_its_own_key_and_without_events_there_is_no_daq() {
        let secret = b"sixteen chars ok";
        let mut s = slave(16, Some(secret), true);
        ok(&mut s, &[0xFF, 0]);
        assert_eq!(ok(&mut s, &[0xFD])[2], 0x05, "CAL/PAG and DAQ protected");
        assert_eq!(err(&mut s, &[cmd::GET_DAQ_PROCESSOR_INFO]), 0x25);
        let r = ok(&mut s, &[0xF8, 0, RESOURCE_DAQ]);
        let mut unlock = vec![0xF7, 16];
        unlock.extend_from_slice(&key_for(secret, &r[2..]));
        assert_eq!(
            ok(&mut s, &unlock),
            [0xFF, 0x01],
            "DAQ unlocked, CAL/PAG still locked"
        );
        ok(&mut s, &[cmd::GET_DAQ_PROCESSOR_INFO]);
        assert_eq!(err(&mut s, &[0xF8, 0, 0x05]), 0x22, "one resource a seed");

        let mut none = Slave::new(
            SlaveInfo {
                events: Vec::new(),
                ..s.info().clone()
            },
            Box::new(|_: &mut [u8]| true),
        );
        let mut out = Vec::new();
        none.handle(&[0xFF, 0], &mut Image, &mut out);
        assert_eq!(out[1], 0x01, "CAL/PAG only");
        assert_eq!(err(&mut none, &[cmd::GET_DAQ_PROCESSOR_INFO]), 0x20);
        assert_eq!(err(&mut none, &[0xF8, 0, RESOURCE_DAQ]), 0x22);
    }

    #[test]
    fn periods_are_stated_exactly_in_the_coarsest_unit() {
        let ev = |ns| EventChannel {
            name: String::new(),
            every: 1,
            cycle_ns: ns,
        };
        assert_eq!(ev(1_000_000).time_cycle(), (1, 6));
        assert_eq!(ev(250_000).time_cycle(), (25, 4));
        assert_eq!(ev(10_000_000_000).time_cycle(), (10, 9));
        assert_eq!(ev(2_500_000).time_cycle(), (25, 5));
        assert_eq!(ev(255).time_cycle(), (255, 0));
        assert_eq!(ev(1_000_000_001).time_cycle(), (0, 0));
    }
}
