//! leafhil as an XCP slave (ASAM MCD-1 XCP, protocol layer 1.x): a measurement and
//! calibration tool (CANape, INCA, pyxcp) connects, reads every port and tunable at the
//! addresses the memory map gives them, and changes tunables through the same validated path
//! as the console.
//!
//! Rooms: [`protocol`] (the command processor: one command packet in, one response out, pure
//! over a [`Memory`]), [`daq`] (the DAQ lists and the DTOs of a sample, pure),
//! [`memory`] (the address map of a model's ports and tunables over the loop's snapshots and
//! the [`crate::rt::requests::Tuner`]), [`a2l`] (that map as an A2L file), and the transports
//! with their threads: [`udp`] (XCP on Ethernet over UDP) and [`can`] (XCP on CAN and CAN FD).
//! This module holds the protocol's vocabulary: command codes, error codes, packet
//! identifiers.
//!
//! Nothing here runs on the loop's thread: the loop publishes snapshots through its tap and
//! takes tuning requests at a cycle boundary, as it does for the console.

pub mod a2l;
pub mod can;
pub mod daq;
pub mod memory;
pub mod protocol;
mod serve;
pub mod slave;
pub mod udp;

/// Memory a master may read and write, by (address extension, address).
pub trait Memory {
    /// Fills `out` with the bytes at `addr`; an address with no memory is refused whole.
    fn read(&mut self, ext: u8, addr: u32, out: &mut [u8]) -> Result<(), ErrorCode>;
    /// Writes `data` at `addr`; a refused write changes nothing.
    fn write(&mut self, ext: u8, addr: u32, data: &[u8]) -> Result<(), ErrorCode>;
    /// Where `len` bytes at `addr` lie in a DAQ sample's image (its values as little-endian
    /// float64s, [`crate::rt::feed::Sample::values`]); `None`: not measurable by DAQ.
    fn daq_offset(&self, ext: u8, addr: u32, len: usize) -> Option<usize> {
        let _ = (ext, addr, len);
        None
    }
    /// The loop's clock for `GET_DAQ_CLOCK` \[ns\] (the newest cycle's deadline).
    fn daq_clock_ns(&self) -> u64 {
        0
    }
}

/// Command codes (the first byte of a command packet) this slave answers.
pub mod cmd {
    /// `CONNECT`.
    pub const CONNECT: u8 = 0xFF;
    /// `DISCONNECT`.
    pub(crate) const DISCONNECT: u8 = 0xFE;
    /// `GET_STATUS`.
    pub const GET_STATUS: u8 = 0xFD;
    /// `SYNCH`.
    pub const SYNCH: u8 = 0xFC;
    /// `GET_COMM_MODE_INFO`.
    pub(crate) const GET_COMM_MODE_INFO: u8 = 0xFB;
    /// `GET_ID`.
    pub const GET_ID: u8 = 0xFA;
    /// `GET_SEED`.
    pub const GET_SEED: u8 = 0xF8;
    /// `UNLOCK`.
    pub const UNLOCK: u8 = 0xF7;
    /// `SET_MTA`.
    pub(crate) const SET_MTA: u8 = 0xF6;
    /// `UPLOAD`.
    pub const UPLOAD: u8 = 0xF5;
    /// `SHORT_UPLOAD`.
    pub const SHORT_UPLOAD: u8 = 0xF4;
    /// `BUILD_CHECKSUM`.
    pub const BUILD_CHECKSUM: u8 = 0xF3;
    /// `DOWNLOAD`.
    pub const DOWNLOAD: u8 = 0xF0;
    /// `SHORT_DOWNLOAD`.
    pub const SHORT_DOWNLOAD: u8 = 0xED;

    /// Every command this slave answers beyond the four every slave has (`CONNECT`,
    /// `DISCONNECT`, `GET_STATUS`, `SYNCH`), by its name in the A2L's `OPTIONAL_CMD`: the
    /// A2L lists these and the processor answers exactly these (a test holds them equal).
    pub(crate) const OPTIONAL: [(u8, &str); 26] = [
        (GET_COMM_MODE_INFO, "GET_COMM_MODE_INFO"),
        (GET_ID, "GET_ID"),
        (GET_SEED, "GET_SEED"),
        (UNLOCK, "UNLOCK"),
        (SET_MTA, "SET_MTA"),
        (UPLOAD, "UPLOAD"),
        (SHORT_UPLOAD, "SHORT_UPLOAD"),
        (BUILD_CHECKSUM, "BUILD_CHECKSUM"),
        (DOWNLOAD, "DOWNLOAD"),
        (SHORT_DOWNLOAD, "SHORT_DOWNLOAD"),
        (daq::CLEAR_DAQ_LIST, "CLEAR_DAQ_LIST"),
        (daq::SET_DAQ_PTR, "SET_DAQ_PTR"),
        (daq::WRITE_DAQ, "WRITE_DAQ"),
        (daq::SET_DAQ_LIST_MODE, "SET_DAQ_LIST_MODE"),
        (daq::GET_DAQ_LIST_MODE, "GET_DAQ_LIST_MODE"),
        (daq::START_STOP_DAQ_LIST, "START_STOP_DAQ_LIST"),
        (daq::START_STOP_SYNCH, "START_STOP_SYNCH"),
        (daq::GET_DAQ_CLOCK, "GET_DAQ_CLOCK"),
        (daq::GET_DAQ_PROCESSOR_INFO, "GET_DAQ_PROCESSOR_INFO"),
        (daq::GET_DAQ_RESOLUTION_INFO, "GET_DAQ_RESOLUTION_INFO"),
        (daq::GET_DAQ_LIST_INFO, "GET_DAQ_LIST_INFO"),
        (daq::GET_DAQ_EVENT_INFO, "GET_DAQ_EVENT_INFO"),
        (daq::FREE_DAQ, "FREE_DAQ"),
        (daq::ALLOC_DAQ, "ALLOC_DAQ"),
        (daq::ALLOC_ODT, "ALLOC_ODT"),
        (daq::ALLOC_ODT_ENTRY, "ALLOC_ODT_ENTRY"),
    ];

    use super::daq::cmd as daq;
}

/// Packet identifiers of slave → master packets.
pub mod pid {
    /// A positive response (`RES`).
    pub(crate) const RES: u8 = 0xFF;
    /// An error packet (`ERR`).
    pub(crate) const ERR: u8 = 0xFE;
    /// An event packet (`EV`).
    pub(crate) const EV: u8 = 0xFD;
}

/// Error codes of an `ERR` packet (the standard's names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ErrorCode {
    /// `ERR_CMD_SYNCH`: the answer to `SYNCH`.
    CmdSynch = 0x00,
    /// `ERR_CMD_BUSY`: the command cannot be taken now (the loop's tuning queue is full).
    CmdBusy = 0x10,
    /// `ERR_DAQ_ACTIVE`: the DAQ configuration cannot change while a list runs.
    DaqActive = 0x11,
    /// `ERR_CMD_UNKNOWN`: a command this slave does not implement.
    CmdUnknown = 0x20,
    /// `ERR_CMD_SYNTAX`: a packet too short for its command.
    CmdSyntax = 0x21,
    /// `ERR_OUT_OF_RANGE`: a parameter outside what the command takes (a length, a value
    /// outside a tunable's limits).
    OutOfRange = 0x22,
    /// `ERR_WRITE_PROTECTED`: the memory is read-only.
    WriteProtected = 0x23,
    /// `ERR_ACCESS_DENIED`: no memory at that address, or a write outside a characteristic.
    AccessDenied = 0x24,
    /// `ERR_ACCESS_LOCKED`: calibration is locked (seed and key), or the key was wrong.
    AccessLocked = 0x25,
    /// `ERR_MODE_NOT_VALID`: a mode this slave does not have (STIM, PID_OFF, …).
    ModeNotValid = 0x27,
    /// `ERR_SEQUENCE`: an `UNLOCK` without a `GET_SEED` before it, a DAQ allocation out of
    /// its order.
    Sequence = 0x29,
    /// `ERR_DAQ_CONFIG`: a DAQ list that cannot start (no event, no ODT, an ODT too long).
    DaqConfig = 0x2A,
    /// `ERR_MEMORY_OVERFLOW`: more DAQ lists, ODTs or entries than the slave has room for.
    MemoryOverflow = 0x30,
    /// `ERR_GENERIC`: the slave could not do it (no random seed to give).
    Generic = 0x31,
}

impl ErrorCode {
    /// Every code, in code order (for counters).
    pub const ALL: [ErrorCode; 14] = [
        ErrorCode::CmdSynch,
        ErrorCode::CmdBusy,
        ErrorCode::DaqActive,
        ErrorCode::CmdUnknown,
        ErrorCode::CmdSyntax,
        ErrorCode::OutOfRange,
        ErrorCode::WriteProtected,
        ErrorCode::AccessDenied,
        ErrorCode::AccessLocked,
        ErrorCode::ModeNotValid,
        ErrorCode::Sequence,
        ErrorCode::DaqConfig,
        ErrorCode::MemoryOverflow,
        ErrorCode::Generic,
    ];

    /// The standard's name (`ERR_ACCESS_DENIED`).
    pub fn name(self) -> &'static str {
        match self {
            ErrorCode::CmdSynch => "ERR_CMD_SYNCH",
            ErrorCode::CmdBusy => "ERR_CMD_BUSY",
            ErrorCode::DaqActive => "ERR_DAQ_ACTIVE",
            ErrorCode::CmdUnknown => "ERR_CMD_UNKNOWN",
            ErrorCode::CmdSyntax => "ERR_CMD_SYNTAX",
            ErrorCode::OutOfRange => "ERR_OUT_OF_RANGE",
            ErrorCode::WriteProtected => "ERR_WRITE_PROTECTED",
            ErrorCode::AccessDenied => "ERR_ACCESS_DENIED",
            ErrorCode::AccessLocked => "ERR_ACCESS_LOCKED",
            ErrorCode::ModeNotValid => "ERR_MODE_NOT_VALID",
            ErrorCode::Sequence => "ERR_SEQUENCE",
            ErrorCode::DaqConfig => "ERR_DAQ_CONFIG",
            ErrorCode::MemoryOverflow => "ERR_MEMORY_OVERFLOW",
            ErrorCode::Generic => "ERR_GENERIC",
        }
    }
}

/// `ERR_CMD_SYNTAX` for a packet shorter than `n` bytes: what a command checks before it
/// reads its parameters.
pub(crate) fn need(p: &[u8], n: usize) -> Result<(), ErrorCode> {
    if p.len() < n {
        Err(ErrorCode::CmdSyntax)
    } else {
        Ok(())
    }
}

/// The Intel (little-endian) word at `p[i..i + 2]` (checked by [`need`] first).
pub(crate) fn u16_at(p: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([p[i], p[i + 1]])
}

/// The Intel double word at `p[i..i + 4]` (checked by [`need`] first).
pub(crate) fn u32_at(p: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]])
}

/// One turn of DAQ on a transport's thread: arms or disarms the loop's feed as the slave's
/// lists start and stop, and hands each waiting sample's DTOs to `emit`. Whether there were
/// samples.
pub(crate) fn daq_turn(
    slave: &mut protocol::Slave,
    feed: Option<&mut crate::rt::feed::FeedReader>,
    emit: &mut dyn FnMut(&[u8]),
) -> bool {
    let Some(f) = feed else {
        return false;
    };
    let running = slave.daq_running();
    if f.armed() != running {
        f.arm(running);
    }
    let mut any = false;
    while let Some(s) = f.pop() {
        any = true;
        slave.daq_sample(&s, emit);
    }
    any
}

/// Says, with its figure, each DAQ start the slave refused for XCP on CAN's frame budget
/// since the count `seen` (a transport thread's line on standard error, as the run's other
/// threads write theirs).
pub(crate) fn say_load_refusals(slave: &protocol::Slave, seen: &mut u64) {
    let d = slave.daq();
    if d.load_refusals > *seen {
        *seen = d.load_refusals;
        if let Some((need, budget)) = d.last_load_refusal {
            eprintln!(
                "leafhil xcp: DAQ start refused (ERR_DAQ_CONFIG): the lists would send {need:.0} \
                 frames/s, past the {budget:.0} of `[xcp.can] daq_frames_per_s`"
            );
        }
    }
}

/// Seeds from the kernel's random bytes (`getrandom(2)`).
pub(crate) fn kernel_seeds() -> protocol::SeedSource {
    Box::new(|buf: &mut [u8]| {
        let mut filled = 0;
        while filled < buf.len() {
            let rest = &mut buf[filled..];
            // SAFETY: the pointer and length are those of `rest`, a live, writable slice.
            let n = unsafe { libc::getrandom(rest.as_mut_ptr().cast(), rest.len(), 0) };
            match usize::try_from(n) {
                Ok(n) if n > 0 => filled += n,
                _ if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted => {}
                _ => return false,
            }
        }
        true
    })
}

/// Why the XCP slave could not start.
#[derive(Debug, thiserror::Error)]
pub enum XcpError {
    /// The UDP socket could not be bound.
    #[error("XCP on UDP: cannot bind {addr}: {cause}")]
    Bind {
        /// The address asked for.
        addr: String,
        /// The operating system's error.
        cause: std::io::Error,
    },
    /// A transport that cannot be served.
    #[error("XCP transport `{spec}`: {reason}")]
    Transport {
        /// The transport as given (`udp:ADDR:PORT`, `can`, `can:IFACE`).
        spec: String,
        /// Why not.
        reason: String,
    },
    /// The CAN interface could not be opened.
    #[error("XCP on CAN: cannot open {iface}: {reason}")]
    Bus {
        /// The interface.
        iface: String,
        /// The bus's error.
        reason: String,
    },
    /// The HIL config's CAN map, which the A2L describes, could not be built.
    #[error("XCP: the A2L's CAN map: {0}")]
    Map(String),
    /// The transport's server thread could not be started.
    #[error("XCP on {transport}: cannot start the server's thread: {cause}")]
    Spawn {
        /// `UDP` or `CAN`.
        transport: &'static str,
        /// The operating system's error.
        cause: std::io::Error,
    },
}
