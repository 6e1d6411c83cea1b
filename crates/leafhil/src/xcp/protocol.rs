//! The XCP command processor: one command packet (CTO) in, at most one response out, over a
//! [`Memory`]. Transport-free and clock-free, so every command's bytes are tested as the
//! standard lays them out. Byte order Intel, address granularity one byte, no block mode, no
//! page switching, no programming.
//!
//! What `CONNECT` and `GET_COMM_MODE_INFO` report is what this processor does: a command it
//! does not implement answers `ERR_CMD_UNKNOWN`, a packet too short for its command
//! `ERR_CMD_SYNTAX`; before `CONNECT` every other command goes unanswered, as the standard asks.
//!
//! Seed and key: with a secret, calibration (CAL/PAG) — and DAQ, if the config says so — is
//! locked at every `CONNECT`. `GET_SEED` hands out [`SEED_LEN`] fresh bytes for one resource;
//! `UNLOCK` takes the key HMAC-SHA256(secret, seed), its first [`KEY_LEN`] bytes, compared in
//! constant time, and unlocks that resource. A wrong key is counted and ends the session (the
//! standard's rule), so each guess costs a new `CONNECT` and a new seed.
//!
//! DAQ (with event channels in [`SlaveInfo`]) is [`super::daq`]'s; the event channels' names
//! are uploaded from address extension [`EXT_SLAVE_TEXT`], which `GET_DAQ_EVENT_INFO` points
//! the MTA at.

use hmac::{Hmac, Mac};
use sha2::Sha256;

use super::daq::{self, Daq, EventChannel};
use super::{ErrorCode, Memory, cmd, pid, u32_at};
use crate::rt::feed::Sample;

/// The address extension of the slave's own texts (event channel names), 256 bytes each.
pub const EXT_SLAVE_TEXT: u8 = 0xFF;

/// What the slave says of itself at `CONNECT`.
#[derive(Debug, Clone)]
pub struct SlaveInfo {
    /// Largest command or response packet \[bytes\] (8 on classic CAN, up to 255).
    pub max_cto: u8,
    /// Largest data packet \[bytes\].
    pub max_dto: u16,
    /// `GET_ID` type 0: a line of text naming the slave.
    pub ascii_id: String,
    /// `GET_ID` type 1: the A2L file's name without path or extension.
    pub a2l_name: String,
    /// Where the A2L file's text lies in the memory, and its length, for `GET_ID` type 4
    /// (the master uploads it); `None` when the slave carries none.
    pub a2l_at: Option<(u8, u32, u32)>,
    /// The seed-and-key secret: `Some` locks calibration at every `CONNECT`.
    pub secret: Option<Vec<u8>>,
    /// With a secret: lock DAQ as well.
    pub protect_daq: bool,
    /// DAQ's event channels; none: the slave has no DAQ (CONNECT says so).
    pub events: Vec<EventChannel>,
    /// The most DTOs a second DAQ may send (XCP on CAN's share of the bus); `None`: no limit.
    pub daq_budget_per_s: Option<f64>,
}

impl SlaveInfo {
    /// A slave of packets up to `max_cto` / `max_dto` bytes with DAQ on `events` (none: no
    /// DAQ), named `leafhil`, carrying no A2L, no secret, no bus budget; set what differs.
    pub fn plain(max_cto: u8, max_dto: u16, events: Vec<EventChannel>) -> Self {
        Self {
            max_cto,
            max_dto,
            ascii_id: "leafhil".into(),
            a2l_name: "leafhil".into(),
            a2l_at: None,
            secret: None,
            protect_daq: false,
            events,
            daq_budget_per_s: None,
        }
    }
}

/// Bytes of a seed.
pub const SEED_LEN: usize = 16;
/// Bytes of a key: the first of HMAC-SHA256(secret, seed).
pub const KEY_LEN: usize = 16;
/// The CAL/PAG resource bit (`CONNECT`, `GET_STATUS`, `GET_SEED`, `UNLOCK`).
pub(crate) const RESOURCE_CALPAG: u8 = 0x01;
/// The DAQ resource bit.
pub(crate) const RESOURCE_DAQ: u8 = 0x04;
/// `GET_STATUS`'s session status bit: a DAQ list runs.
const STATUS_DAQ_RUNNING: u8 = 0x40;

/// The key for `seed` under `secret`: HMAC-SHA256, its first [`KEY_LEN`] bytes.
pub fn key_for(secret: &[u8], seed: &[u8]) -> [u8; KEY_LEN] {
    let mut out = [0u8; KEY_LEN];
    if let Ok(mut mac) = Hmac::<Sha256>::new_from_slice(secret) {
        mac.update(seed);
        out.copy_from_slice(&mac.finalize().into_bytes()[..KEY_LEN]);
    }
    out
}

/// Where seeds come from (the kernel's random bytes in a server, [`super::kernel_seeds`]; a
/// fixed sequence in a test); `false` when it has none to give.
pub(crate) type SeedSource = Box<dyn FnMut(&mut [u8]) -> bool + Send>;

/// `GET_ID` types (the standard's numbering).
const ID_ASCII: u8 = 0;
const ID_A2L_NAME: u8 = 1;
const ID_A2L_UPLOAD: u8 = 4;

/// `BUILD_CHECKSUM`'s type code for CRC-32 (IEEE 802.3, as zlib computes it).
pub(crate) const CHECKSUM_CRC32: u8 = 0x09;
/// The largest block `BUILD_CHECKSUM` sums \[bytes\]: past it, `ERR_OUT_OF_RANGE`.
pub(crate) const MAX_CHECKSUM_BLOCK: u32 = 16 << 20;

/// The slave's session: connected or not, the memory transfer address, what it counted.
pub struct Slave {
    info: SlaveInfo,
    connected: bool,
    mta: (u8, u32),
    /// The resources locked (a secret is set and no key for them has been given this
    /// session).
    locked: u8,
    /// The resource and seed of the last `GET_SEED`, until an `UNLOCK` uses it.
    seed: Option<(u8, [u8; SEED_LEN])>,
    seeds: SeedSource,
    daq: Daq,
    /// Wrong keys given.
    pub unlock_refused: u64,
    /// Commands answered positively.
    pub answered: u64,
    /// Error packets sent, by [`ErrorCode::ALL`] index.
    pub errors: [u64; ErrorCode::ALL.len()],
    /// Commands ignored before `CONNECT`.
    pub ignored: u64,
}

impl Slave {
    /// A disconnected slave that will report `info`, its seeds from `seeds`.
    pub fn new(info: SlaveInfo, seeds: SeedSource) -> Self {
        let mut daq = Daq::new(info.events.clone(), info.max_dto);
        if let Some(b) = info.daq_budget_per_s {
            daq = daq.with_budget(b);
        }
        Self {
            info,
            connected: false,
            mta: (0, 0),
            locked: 0,
            seed: None,
            seeds,
            daq,
            unlock_refused: 0,
            answered: 0,
            errors: [0; ErrorCode::ALL.len()],
            ignored: 0,
        }
    }

    /// Whether a master is connected.
    pub fn connected(&self) -> bool {
        self.connected
    }

    /// What the slave reports of itself.
    pub fn info(&self) -> &SlaveInfo {
        &self.info
    }

    /// The DAQ lists and what they sent.
    pub fn daq(&self) -> &Daq {
        &self.daq
    }

    /// Whether a DAQ list runs: the transport should arm the loop's feed and hand its samples
    /// to [`Self::daq_sample`].
    pub fn daq_running(&self) -> bool {
        self.connected && self.daq.running()
    }

    /// The DTOs of one sample of the loop's feed, each handed to `emit`.
    pub fn daq_sample(&mut self, s: &Sample<'_>, emit: &mut dyn FnMut(&[u8])) {
        if self.connected {
            self.daq.sample(s, emit);
        }
    }

    /// The resources this slave has: CAL/PAG, and DAQ with event channels.
    fn resources(&self) -> u8 {
        RESOURCE_CALPAG
            | if self.info.events.is_empty() {
                0
            } else {
                RESOURCE_DAQ
            }
    }

    /// Processes one command packet; the response goes into `out` (cleared first). `false`:
    /// no response is due (a command before `CONNECT`, an empty packet).
    pub fn handle(&mut self, packet: &[u8], mem: &mut dyn Memory, out: &mut Vec<u8>) -> bool {
        out.clear();
        let Some(&code) = packet.first() else {
            self.ignored += 1;
            return false;
        };
        if !self.connected && code != cmd::CONNECT {
            self.ignored += 1;
            return false;
        }
        match self.command(code, packet, mem, out) {
            Ok(()) => {
                self.answered += 1;
            }
            Err(e) => {
                out.clear();
                out.extend_from_slice(&[pid::ERR, e as u8]);
                if let Some(i) = ErrorCode::ALL.iter().position(|c| *c == e) {
                    self.errors[i] += 1;
                }
            }
        }
        true
    }

    /// One command into `out` (which starts with `RES`): a dispatcher, each command its own
    /// method or a line.
    fn command(
        &mut self,
        code: u8,
        p: &[u8],
        mem: &mut dyn Memory,
        out: &mut Vec<u8>,
    ) -> Result<(), ErrorCode> {
        let need = |n: usize| super::need(p, n);
        out.push(pid::RES);
        match code {
            cmd::CONNECT => self.connect(p, out),
            cmd::DISCONNECT => {
                self.connected = false;
                self.daq.reset();
                Ok(())
            }
            cmd::GET_STATUS => {
                // Session status: DAQ running; the resources locked; state 0; configuration
                // id 0.
                let status = if self.daq.running() {
                    STATUS_DAQ_RUNNING
                } else {
                    0
                };
                out.extend_from_slice(&[status, self.locked, 0x00, 0x00, 0x00]);
                Ok(())
            }
            cmd::GET_SEED => need(3).and_then(|()| self.get_seed(p[1], p[2], out)),
            cmd::UNLOCK => {
                need(2)?;
                let n = usize::from(p[1]);
                need(2 + n)?;
                self.unlock(&p[2..2 + n], out)
            }
            cmd::SYNCH => Err(ErrorCode::CmdSynch),
            cmd::GET_COMM_MODE_INFO => {
                // No master block mode, no interleaving; driver version 1.0.
                out.extend_from_slice(&[0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x10]);
                Ok(())
            }
            cmd::GET_ID => need(2).and_then(|()| self.get_id(p[1], out)),
            cmd::SET_MTA => {
                need(8)?;
                self.mta = (p[3], u32_at(p, 4));
                Ok(())
            }
            cmd::UPLOAD => self.upload_cmd(p, false, mem, out),
            cmd::SHORT_UPLOAD => self.upload_cmd(p, true, mem, out),
            cmd::BUILD_CHECKSUM => self.build_checksum(p, mem, out),
            cmd::DOWNLOAD | cmd::SHORT_DOWNLOAD if self.locked & RESOURCE_CALPAG != 0 => {
                Err(ErrorCode::AccessLocked)
            }
            cmd::DOWNLOAD => self.download_cmd(p, false, mem),
            cmd::SHORT_DOWNLOAD => self.download_cmd(p, true, mem),
            c if daq::cmd::is_daq(c) => self.daq_cmd(c, p, mem, out),
            _ => Err(ErrorCode::CmdUnknown),
        }
    }

    /// `CONNECT`: a fresh session (locks as configured, DAQ freed).
    fn connect(&mut self, p: &[u8], out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        super::need(p, 2)?;
        self.connected = true;
        self.mta = (0, 0);
        self.daq.reset();
        self.locked = match &self.info.secret {
            None => 0,
            Some(_) if self.info.protect_daq => self.resources(),
            Some(_) => RESOURCE_CALPAG,
        };
        self.seed = None;
        // RESOURCE: calibration (CAL/PAG), DAQ if it has events; COMM_MODE_BASIC: Intel, byte
        // granularity, no slave block mode, GET_COMM_MODE_INFO available (OPTIONAL).
        let [dlo, dhi] = self.info.max_dto.to_le_bytes();
        let r = self.resources();
        out.extend_from_slice(&[r, 0x80, self.info.max_cto, dlo, dhi, 0x01, 0x01]);
        Ok(())
    }

    /// `UPLOAD` (from the MTA) or `SHORT_UPLOAD` (from the address it carries).
    fn upload_cmd(
        &mut self,
        p: &[u8],
        short: bool,
        mem: &mut dyn Memory,
        out: &mut Vec<u8>,
    ) -> Result<(), ErrorCode> {
        super::need(p, if short { 8 } else { 2 })?;
        let n = usize::from(p[1]);
        if n == 0 || n > usize::from(self.info.max_cto).saturating_sub(1) {
            return Err(ErrorCode::OutOfRange);
        }
        if short {
            self.mta = (p[3], u32_at(p, 4));
        }
        self.upload(n, mem, out)
    }

    /// `DOWNLOAD` (to the MTA) or `SHORT_DOWNLOAD` (to the address it carries).
    fn download_cmd(
        &mut self,
        p: &[u8],
        short: bool,
        mem: &mut dyn Memory,
    ) -> Result<(), ErrorCode> {
        let head = if short { 8 } else { 2 };
        super::need(p, head)?;
        let n = usize::from(p[1]);
        if n == 0 || n > usize::from(self.info.max_cto).saturating_sub(head) {
            return Err(ErrorCode::OutOfRange);
        }
        super::need(p, head + n)?;
        if short {
            self.mta = (p[3], u32_at(p, 4));
        }
        self.download(&p[head..head + n], mem)
    }

    /// `BUILD_CHECKSUM` over a block from the MTA: CRC-32.
    fn build_checksum(
        &mut self,
        p: &[u8],
        mem: &mut dyn Memory,
        out: &mut Vec<u8>,
    ) -> Result<(), ErrorCode> {
        super::need(p, 8)?;
        let size = u32_at(p, 4);
        if size == 0 || size > MAX_CHECKSUM_BLOCK {
            return Err(ErrorCode::OutOfRange);
        }
        let crc = self.checksum(size, mem)?;
        out.extend_from_slice(&[CHECKSUM_CRC32, 0x00, 0x00]);
        out.extend_from_slice(&crc.to_le_bytes());
        Ok(())
    }

    /// A DAQ command: unknown without events, refused while DAQ is locked, else the DAQ
    /// lists'.
    fn daq_cmd(
        &mut self,
        c: u8,
        p: &[u8],
        mem: &mut dyn Memory,
        out: &mut Vec<u8>,
    ) -> Result<(), ErrorCode> {
        if self.info.events.is_empty() {
            return Err(ErrorCode::CmdUnknown);
        }
        if self.locked & RESOURCE_DAQ != 0 {
            return Err(ErrorCode::AccessLocked);
        }
        let now = mem.daq_clock_ns();
        self.daq.command(c, p, mem, now, out)?;
        if c == daq::cmd::GET_DAQ_EVENT_INFO {
            // The name is uploaded from here (the command checked the event exists).
            let ev = u32::from(super::u16_at(p, 2));
            self.mta = (EXT_SLAVE_TEXT, ev << 8);
        }
        Ok(())
    }

    /// Reads the slave's own texts (extension [`EXT_SLAVE_TEXT`]): event channel `addr >> 8`'s
    /// name from byte `addr & 0xFF`.
    fn read_text(&self, addr: u32, out: &mut [u8]) -> Result<(), ErrorCode> {
        let ev = usize::try_from(addr >> 8).map_err(|_| ErrorCode::AccessDenied)?;
        let at = usize::try_from(addr & 0xFF).map_err(|_| ErrorCode::AccessDenied)?;
        let name = self.info.events.get(ev).ok_or(ErrorCode::AccessDenied)?;
        let b = name
            .name
            .as_bytes()
            .get(at..at + out.len())
            .ok_or(ErrorCode::AccessDenied)?;
        out.copy_from_slice(b);
        Ok(())
    }

    fn get_seed(&mut self, mode: u8, resource: u8, out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        // The seed fits one packet: there is never a remaining part to ask for.
        if mode != 0 {
            return Err(ErrorCode::Sequence);
        }
        // One resource a seed, one this slave has.
        if resource.count_ones() != 1 || resource & self.resources() == 0 {
            return Err(ErrorCode::OutOfRange);
        }
        if self.locked & resource == 0 {
            // Length 0: the resource is not protected.
            out.push(0);
            return Ok(());
        }
        let mut seed = [0u8; SEED_LEN];
        // A seed that is not random would make the key guessable: none is given then.
        if !(self.seeds)(&mut seed) {
            return Err(ErrorCode::Generic);
        }
        self.seed = Some((resource, seed));
        out.push(u8::try_from(SEED_LEN).unwrap_or(u8::MAX));
        out.extend_from_slice(&seed);
        Ok(())
    }

    fn unlock(&mut self, key: &[u8], out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        let Some((resource, seed)) = self.seed.take() else {
            return Err(ErrorCode::Sequence);
        };
        let secret = self.info.secret.as_deref().unwrap_or(&[]);
        let ok = Hmac::<Sha256>::new_from_slice(secret)
            .map(|mut mac| {
                mac.update(&seed);
                key.len() == KEY_LEN && mac.verify_truncated_left(key).is_ok()
            })
            .unwrap_or(false);
        if !ok {
            self.unlock_refused += 1;
            self.connected = false;
            self.daq.reset();
            return Err(ErrorCode::AccessLocked);
        }
        self.locked &= !resource;
        out.push(self.locked);
        Ok(())
    }

    fn get_id(&mut self, kind: u8, out: &mut Vec<u8>) -> Result<(), ErrorCode> {
        let inline = |out: &mut Vec<u8>, text: &str, room: usize| {
            let b = text.as_bytes();
            // mode 1: the identification follows in this packet, if it fits.
            let n = b.len().min(room);
            out.extend_from_slice(&[0x01, 0x00, 0x00]);
            out.extend_from_slice(&u32::try_from(n).unwrap_or(0).to_le_bytes());
            out.extend_from_slice(&b[..n]);
        };
        let room = usize::from(self.info.max_cto).saturating_sub(8);
        match kind {
            ID_ASCII => inline(out, &self.info.ascii_id, room),
            ID_A2L_NAME => inline(out, &self.info.a2l_name, room),
            ID_A2L_UPLOAD => {
                // mode 0: the master uploads `length` bytes from the MTA set here.
                let (ext, addr, len) = self.info.a2l_at.unwrap_or((0, 0, 0));
                if len > 0 {
                    self.mta = (ext, addr);
                }
                out.extend_from_slice(&[0x00, 0x00, 0x00]);
                out.extend_from_slice(&len.to_le_bytes());
            }
            _ => {
                // An identification this slave does not have: length 0, as the standard
                // allows.
                out.extend_from_slice(&[0x00, 0x00, 0x00, 0, 0, 0, 0]);
            }
        }
        Ok(())
    }

    fn upload(
        &mut self,
        n: usize,
        mem: &mut dyn Memory,
        out: &mut Vec<u8>,
    ) -> Result<(), ErrorCode> {
        let (ext, addr) = self.mta;
        let end = addr_after(addr, n)?;
        let start = out.len();
        out.resize(start + n, 0);
        if ext == EXT_SLAVE_TEXT {
            self.read_text(addr, &mut out[start..])?;
        } else {
            mem.read(ext, addr, &mut out[start..])?;
        }
        self.mta = (ext, end);
        Ok(())
    }

    fn download(&mut self, data: &[u8], mem: &mut dyn Memory) -> Result<(), ErrorCode> {
        let (ext, addr) = self.mta;
        let end = addr_after(addr, data.len())?;
        mem.write(ext, addr, data)?;
        self.mta = (ext, end);
        Ok(())
    }

    fn checksum(&mut self, size: u32, mem: &mut dyn Memory) -> Result<u32, ErrorCode> {
        const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
        let (ext, addr) = self.mta;
        let n = usize::try_from(size).map_err(|_| ErrorCode::OutOfRange)?;
        let end = addr_after(addr, n)?;
        let mut digest = CRC.digest();
        let mut buf = [0u8; 256];
        let mut at = addr;
        let mut left = n;
        while left > 0 {
            let k = left.min(buf.len());
            mem.read(ext, at, &mut buf[..k])?;
            digest.update(&buf[..k]);
            at = addr_after(at, k)?;
            left -= k;
        }
        self.mta = (ext, end);
        Ok(digest.finalize())
    }
}

/// The address after `n` bytes from `addr`; a block past the 32-bit address space is out of
/// range, never wrapped.
fn addr_after(addr: u32, n: usize) -> Result<u32, ErrorCode> {
    u32::try_from(n)
        .ok()
        .and_then(|n| addr.checked_add(n))
        .ok_or(ErrorCode::OutOfRange)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 64 bytes at 0x1000 (byte i = i), the first 8 writable.
    struct Ram([u8; 64]);

    impl Memory for Ram {
        fn read(&mut self, ext: u8, addr: u32, out: &mut [u8]) -> Result<(), ErrorCode> {
            let i = addr.checked_sub(0x1000).ok_or(ErrorCode::AccessDenied)? as usize;
            if ext != 0 || i + out.len() > self.0.len() {
                return Err(ErrorCode::AccessDenied);
            }
            out.copy_from_slice(&self.0[i..i + out.len()]);
            Ok(())
        }
        fn write(&mut self, _: u8, addr: u32, data: &[u8]) -> Result<(), ErrorCode> {
            let i = addr.checked_sub(0x1000).ok_or(ErrorCode::AccessDenied)? as usize;
            if i + data.len() > 8 {
                return Err(ErrorCode::AccessDenied);
            }
            self.0[i..i + data.len()].copy_from_slice(data);
            Ok(())
        }
    }

    fn setup() -> (Slave, Ram) {
        let mut ram = [0u8; 64];
        for (i, b) in ram.iter_mut().enumerate() {
            *b = u8::try_from(i).unwrap();
        }
        (slave(None), Ram(ram))
    }

    fn slave(secret: Option<&[u8]>) -> Slave {
        let mut n = 0u8;
        Slave::new(
            SlaveInfo {
                ascii_id: "leafhil test".into(),
                a2l_at: Some((0, 0x1010, 20)),
                secret: secret.map(<[u8]>::to_vec),
                ..SlaveInfo::plain(255, 1024, Vec::new())
            },
            Box::new(move |b: &mut [u8]| {
                for x in b.iter_mut() {
                    n = n.wrapping_add(1);
                    *x = n;
                }
                true
            }),
        )
    }

    #[test]
    fn with_a_secret_calibration_is_locked_until_the_key_and_a_wrong_key_ends_the_session() {
        let secret = b"sixteen chars ok";
        let mut s = slave(Some(secret));
        let mut m = setup().1;
        assert_eq!(ask(&mut s, &mut m, &[cmd::CONNECT, 0]).unwrap()[0], 0xFF);
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::GET_STATUS]).unwrap(),
            [0xFF, 0, RESOURCE_CALPAG, 0, 0, 0],
            "CAL/PAG protected"
        );
        let write = [cmd::SHORT_DOWNLOAD, 1, 0, 0, 0x00, 0x10, 0, 0, 0x55];
        assert_eq!(ask(&mut s, &mut m, &write).unwrap(), [0xFE, 0x25]);
        assert_eq!(m.0[0], 0, "a locked write changes nothing");
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::UNLOCK, 16]).unwrap(),
            [0xFE, 0x21],
            "a key shorter than its count"
        );
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::UNLOCK, 1, 0]).unwrap(),
            [0xFE, 0x29],
            "UNLOCK without GET_SEED: ERR_SEQUENCE"
        );
        // A wrong key: ERR_ACCESS_LOCKED, counted, and the session is over.
        let r = ask(&mut s, &mut m, &[cmd::GET_SEED, 0, RESOURCE_CALPAG]).unwrap();
        assert_eq!(r[..2], [0xFF, u8::try_from(SEED_LEN).unwrap()]);
        let mut bad = vec![cmd::UNLOCK, u8::try_from(KEY_LEN).unwrap()];
        bad.extend_from_slice(&[0u8; KEY_LEN]);
        assert_eq!(ask(&mut s, &mut m, &bad).unwrap(), [0xFE, 0x25]);
        assert_eq!(s.unlock_refused, 1);
        assert!(!s.connected());
        // The right key for a fresh seed unlocks.
        ask(&mut s, &mut m, &[cmd::CONNECT, 0]);
        let r = ask(&mut s, &mut m, &[cmd::GET_SEED, 0, RESOURCE_CALPAG]).unwrap();
        let seed = &r[2..];
        assert_eq!(seed.len(), SEED_LEN);
        let mut good = vec![cmd::UNLOCK, u8::try_from(KEY_LEN).unwrap()];
        good.extend_from_slice(&key_for(secret, seed));
        assert_eq!(ask(&mut s, &mut m, &good).unwrap(), [0xFF, 0x00]);
        assert_eq!(ask(&mut s, &mut m, &write).unwrap(), [0xFF]);
        assert_eq!(m.0[0], 0x55);
        // Without a secret there is nothing to unlock: GET_SEED answers length 0.
        let (mut open, mut m) = setup();
        ask(&mut open, &mut m, &[cmd::CONNECT, 0]);
        assert_eq!(
            ask(&mut open, &mut m, &[cmd::GET_SEED, 0, RESOURCE_CALPAG]).unwrap(),
            [0xFF, 0]
        );
    }

    #[test]
    fn the_key_is_hmac_sha256_as_rfc_4231_computes_it() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?".
        let k = key_for(b"Jefe", b"what do ya want for nothing?");
        assert_eq!(
            k,
            [
                0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e, 0x6a, 0x04, 0x24, 0x26, 0x08, 0x95,
                0x75, 0xc7
            ]
        );
    }

    fn ask(s: &mut Slave, m: &mut Ram, p: &[u8]) -> Option<Vec<u8>> {
        let mut out = Vec::new();
        s.handle(p, m, &mut out).then_some(out)
    }

    /// The A2L's `OPTIONAL_CMD` list is what the processor answers: each listed command gets
    /// anything but `ERR_CMD_UNKNOWN` (a short packet is `ERR_CMD_SYNTAX`), every other code
    /// past the four basic commands gets `ERR_CMD_UNKNOWN`.
    #[test]
    fn the_optional_commands_listed_are_exactly_those_answered() {
        let (_, mut m) = setup();
        let mut s = slave(None);
        s.daq = Daq::new(daq::loop_events(1_000_000), 1024);
        s.info.events = daq::loop_events(1_000_000);
        ask(&mut s, &mut m, &[cmd::CONNECT, 0]).unwrap();
        let basic = [cmd::CONNECT, cmd::DISCONNECT, cmd::GET_STATUS, cmd::SYNCH];
        for code in 0..=u8::MAX {
            if basic.contains(&code) {
                continue;
            }
            let listed = cmd::OPTIONAL.iter().any(|(c, _)| *c == code);
            let r = ask(&mut s, &mut m, &[code]).expect("connected: every packet is answered");
            let unknown = r == [pid::ERR, ErrorCode::CmdUnknown as u8];
            assert_eq!(unknown, !listed, "{code:#04X}: {r:02X?}");
        }
    }

    #[test]
    fn nothing_is_answered_before_connect_and_connect_reports_what_the_slave_does() {
        let (mut s, mut m) = setup();
        assert_eq!(ask(&mut s, &mut m, &[cmd::GET_STATUS]), None);
        assert_eq!(ask(&mut s, &mut m, &[]), None);
        assert_eq!(s.ignored, 2);
        // RES, resource CAL/PAG, OPTIONAL + Intel + byte granularity, MAX_CTO 255, MAX_DTO
        // 1024 (Intel), protocol layer 1, transport layer 1.
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::CONNECT, 0]).unwrap(),
            [0xFF, 0x01, 0x80, 0xFF, 0x00, 0x04, 0x01, 0x01]
        );
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::GET_STATUS]).unwrap(),
            [0xFF, 0, 0, 0, 0, 0]
        );
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::SYNCH]).unwrap(),
            [0xFE, 0x00],
            "SYNCH answers ERR_CMD_SYNCH"
        );
        assert_eq!(
            ask(&mut s, &mut m, &[0xC0, 0x00]).unwrap(),
            [0xFE, 0x20],
            "an unimplemented command is ERR_CMD_UNKNOWN"
        );
        assert_eq!(ask(&mut s, &mut m, &[cmd::DISCONNECT]).unwrap(), [0xFF]);
        assert_eq!(ask(&mut s, &mut m, &[cmd::GET_STATUS]), None);
    }

    #[test]
    fn upload_and_download_move_the_mta_and_refusals_change_nothing() {
        let (mut s, mut m) = setup();
        ask(&mut s, &mut m, &[cmd::CONNECT, 0]);
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::SET_MTA, 0, 0, 0, 0x02, 0x10, 0, 0]).unwrap(),
            [0xFF]
        );
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::UPLOAD, 3]).unwrap(),
            [0xFF, 2, 3, 4]
        );
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::UPLOAD, 2]).unwrap(),
            [0xFF, 5, 6],
            "UPLOAD continues where the last ended"
        );
        assert_eq!(
            ask(
                &mut s,
                &mut m,
                &[cmd::SHORT_UPLOAD, 1, 0, 0, 0x3F, 0x10, 0, 0]
            )
            .unwrap(),
            [0xFF, 63]
        );
        assert_eq!(
            ask(
                &mut s,
                &mut m,
                &[cmd::SHORT_UPLOAD, 2, 0, 0, 0x3F, 0x10, 0, 0]
            )
            .unwrap(),
            [0xFE, 0x24],
            "past the memory's end: ERR_ACCESS_DENIED"
        );
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::UPLOAD, 255]).unwrap(),
            [0xFE, 0x22],
            "more than MAX_CTO - 1: ERR_OUT_OF_RANGE"
        );
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::SHORT_UPLOAD, 1]).unwrap(),
            [0xFE, 0x21],
            "a short packet: ERR_CMD_SYNTAX"
        );
        ask(&mut s, &mut m, &[cmd::SET_MTA, 0, 0, 0, 0x00, 0x10, 0, 0]);
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::DOWNLOAD, 2, 0xAA, 0xBB]).unwrap(),
            [0xFF]
        );
        assert_eq!(&m.0[..3], &[0xAA, 0xBB, 2]);
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::DOWNLOAD, 3, 1]).unwrap(),
            [0xFE, 0x21],
            "a DOWNLOAD shorter than its count"
        );
        assert_eq!(
            ask(
                &mut s,
                &mut m,
                &[cmd::SHORT_DOWNLOAD, 1, 0, 0, 0x20, 0x10, 0, 0, 0x55]
            )
            .unwrap(),
            [0xFE, 0x24],
            "a write outside the writable bytes is refused"
        );
        assert_eq!(m.0[0x20], 0x20, "and changes nothing");
        let denied = ErrorCode::ALL
            .iter()
            .position(|c| *c == ErrorCode::AccessDenied)
            .unwrap();
        assert_eq!(s.errors[denied], 2);
    }

    #[test]
    fn get_id_and_checksum_are_laid_out_as_the_standard_says() {
        let (mut s, mut m) = setup();
        ask(&mut s, &mut m, &[cmd::CONNECT, 0]);
        let r = ask(&mut s, &mut m, &[cmd::GET_ID, 1]).unwrap();
        assert_eq!(&r[..8], &[0xFF, 0x01, 0, 0, 7, 0, 0, 0]);
        assert_eq!(&r[8..], b"leafhil");
        // Type 4: mode 0, the length, and the MTA set to the A2L's text.
        let r = ask(&mut s, &mut m, &[cmd::GET_ID, 4]).unwrap();
        assert_eq!(r, [0xFF, 0x00, 0, 0, 20, 0, 0, 0]);
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::UPLOAD, 1]).unwrap(),
            [0xFF, 0x10]
        );
        // CRC-32 of bytes 0..8 at 0x1000, as zlib computes it (the check value of
        // CRC-32/ISO-HDLC over 00 01 … 07 is 0x88AA689F).
        ask(&mut s, &mut m, &[cmd::SET_MTA, 0, 0, 0, 0x00, 0x10, 0, 0]);
        let r = ask(&mut s, &mut m, &[cmd::BUILD_CHECKSUM, 0, 0, 0, 8, 0, 0, 0]).unwrap();
        assert_eq!(r, [0xFF, CHECKSUM_CRC32, 0, 0, 0x9F, 0x68, 0xAA, 0x88]);
        assert_eq!(
            ask(&mut s, &mut m, &[cmd::BUILD_CHECKSUM, 0, 0, 0, 0, 0, 0, 0]).unwrap(),
            [0xFE, 0x22]
        );
    }

    #[test]
    fn garbage_never_panics_and_each_packet_gets_one_answer_or_none() {
        let (mut s, mut m) = setup();
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut out = Vec::new();
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let n = (x % 12) as usize;
            let mut p: Vec<u8> = (0..n).map(|i| (x >> (i * 5)).to_le_bytes()[0]).collect();
            if x.is_multiple_of(3) && !p.is_empty() {
                p[0] = 0xF0 | (p[0] & 0x0F);
            }
            let answered = s.handle(&p, &mut m, &mut out);
            assert!(!answered || matches!(out.first(), Some(0xFF | 0xFE)));
            assert!(out.len() <= 255);
        }
    }
}
