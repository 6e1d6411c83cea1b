//! The SocketCAN backend: sockets opened and written through the `socketcan` crate (classic
//! CAN, or CAN FD where the DBC has messages longer than 8 bytes), read with our own
//! non-blocking `recvmsg` so that each read brings both its kernel receive timestamp
//! (SO_TIMESTAMPNS, kept on the frame) and the kernel's count of frames a full receive queue
//! dropped (SO_RXQ_OVFL, in [`BusStats::kernel_drops`]); error frames counted by class,
//! remote frames counted; a reopen when the interface goes down or the controller reports
//! bus-off.
//!
//! Opening a socket is several syscalls: it never happens on the caller's (the real-time)
//! thread after construction. A helper thread, started with the bus, opens a new socket on
//! request with backoff (100 ms doubling to 2 s) and hands it over a channel; `reopen` only
//! looks whether one has arrived.

use std::io::ErrorKind;
use std::sync::atomic::{AtomicU8, Ordering};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, bounded};

use std::os::fd::AsRawFd;

use socketcan::{
    CanFdFrame, CanFdSocket, CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions,
};

use std::sync::Arc;

use super::link::CanState;
use super::{Bus, BusError, BusStats, Frame, Received, Sent};

enum Sock {
    Classic(CanSocket),
    Fd(CanFdSocket),
}

/// A kernel CAN interface (`vcan0`, `can0`) as a [`super::Bus`]: a non-blocking raw CAN or
/// CAN FD socket that reads error frames, reopens after the interface went down, and counts
/// what it drops.
pub struct SocketCanBus {
    iface: Arc<str>,
    sock: Option<Sock>,
    stats: BusStats,
    timestamps: bool,
    /// Ask the helper for a new socket (a pending request is enough: capacity 1).
    want: Sender<()>,
    /// New sockets from the helper.
    got: Receiver<Opened>,
    /// Kernel drops counted by sockets before the current one, and by the current one.
    drops_before: u64,
    drops_now: u64,
    /// The link watcher's last controller state (see [`watch_link`]), and the value of it
    /// this bus has taken.
    watched: Arc<AtomicU8>,
    watched_seen: u8,
}

/// How often the link watcher reads the controller state over netlink.
const WATCH_PERIOD: Duration = Duration::from_millis(500);

/// The link watcher: a thread that reads the controller state over netlink every
/// [`WATCH_PERIOD`] and publishes it in one atomic (0 unknown, else 1 + the kernel's
/// `can_state`), which the loop's `recv` reads without a lock. Error frames report state
/// changes at once; this catches what a driver reports only over netlink (and a missed
/// error frame). It ends with the bus, or at once on a link with no controller (vcan).
fn watch_link(iface: Arc<str>, slot: Arc<AtomicU8>) {
    let _ = std::thread::Builder::new()
        .name(format!("leafhil-link-{iface}"))
        .spawn(move || {
            while Arc::strong_count(&slot) > 1 {
                match super::link::query(&iface) {
                    Ok(info) if info.can.is_none() => return,
                    Ok(info) => {
                        let v = info.state().map_or(0, |s| 1 + s as u8);
                        slot.store(v, Ordering::Relaxed);
                    }
                    Err(_) => {}
                }
                std::thread::sleep(WATCH_PERIOD);
            }
        });
}

fn state_of_code(v: u8) -> Option<CanState> {
    v.checked_sub(1)
        .and_then(|c| CanState::from_code(u32::from(c)))
}

/// A socket the helper opened, and whether it gives kernel timestamps.
type Opened = (Sock, bool);

/// Backoff of the reopen helper between failed opens.
const BACKOFF_MIN: Duration = Duration::from_millis(100);
const BACKOFF_MAX: Duration = Duration::from_secs(2);

/// The helper thread: waits for a request, then opens until it succeeds (or the bus is gone).
fn reopener(iface: Arc<str>, fd: bool) -> std::io::Result<(Sender<()>, Receiver<Opened>)> {
    let (want_tx, want_rx) = bounded::<()>(1);
    let (got_tx, got_rx) = bounded::<Opened>(1);
    std::thread::Builder::new()
        .name(format!("leafhil-reopen-{iface}"))
        .spawn(move || {
            while want_rx.recv().is_ok() {
                let mut wait = BACKOFF_MIN;
                loop {
                    match open(&iface, fd) {
                        Ok(s) => {
                            if got_tx.send(s).is_err() {
                                return; // the bus was dropped
                            }
                            break;
                        }
                        Err(_) => {
                            std::thread::sleep(wait);
                            wait = (wait * 2).min(BACKOFF_MAX);
                        }
                    }
                }
            }
        })?;
    Ok((want_tx, got_rx))
}

fn open(iface: &str, fd: bool) -> Result<(Sock, bool), BusError> {
    let err = |source| BusError::Open {
        iface: iface.into(),
        cause: source,
    };
    // Our own frames are not echoed back to us (the default), so the loop reads only peers.
    if fd {
        let s = CanFdSocket::open(iface).map_err(err)?;
        s.set_nonblocking(true).map_err(err)?;
        s.set_error_filter_accept_all().map_err(err)?;
        let ts = s.set_recv_timestamp(true).is_ok();
        // The kernel's count of frames this socket's full receive queue dropped, delivered
        // with every read (best effort: an old kernel without it just reports none).
        let _ = s.set_socket_option_int(libc::SOL_SOCKET, SO_RXQ_OVFL, 1);
        Ok((Sock::Fd(s), ts))
    } else {
        let s = CanSocket::open(iface).map_err(err)?;
        s.set_nonblocking(true).map_err(err)?;
        s.set_error_filter_accept_all().map_err(err)?;
        let ts = s.set_recv_timestamp(true).is_ok();
        let _ = s.set_socket_option_int(libc::SOL_SOCKET, SO_RXQ_OVFL, 1);
        Ok((Sock::Classic(s), ts))
    }
}

/// `SO_RXQ_OVFL` (asm-generic/socket.h): the receive-queue drop counter as a control message.
const SO_RXQ_OVFL: libc::c_int = 40;
const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;
const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
const CAN_SFF_MASK: u32 = 0x7FF;

/// What one `recvmsg` gave: the frame's bytes as the kernel lays them out (`can_frame`, 16
/// bytes, or `canfd_frame`, 72), its SO_TIMESTAMPNS time and the SO_RXQ_OVFL drop count.
struct RawRead {
    len: usize,
    buf: [u8; 72],
    ts_ns: u64,
    drops: Option<u32>,
}

/// One non-blocking `recvmsg` with its control messages. The `socketcan` crate reads the
/// timestamp but not the drop counter; this reads both, allocation-free.
fn recv_raw(fd: std::os::fd::RawFd) -> std::io::Result<RawRead> {
    let mut out = RawRead {
        len: 0,
        buf: [0; 72],
        ts_ns: 0,
        drops: None,
    };
    let mut iov = libc::iovec {
        iov_base: out.buf.as_mut_ptr().cast(),
        iov_len: out.buf.len(),
    };
    // u64-aligned room for a timespec and a u32 with their cmsg headers.
    let mut ctrl = [0u64; 16];
    // SAFETY: msghdr is plain data; zeroed is its documented initial state.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = ctrl.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&ctrl) as _;
    // SAFETY: iov and ctrl outlive the call and their lengths are theirs.
    let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    out.len = usize::try_from(n).unwrap_or(0);
    // SAFETY: walking the control messages the kernel wrote into `ctrl`, each bounds-checked
    // by its own length before its payload is read.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            let (level, typ, len) = ((*c).cmsg_level, (*c).cmsg_type, (*c).cmsg_len as usize);
            let data = libc::CMSG_DATA(c);
            if level == libc::SOL_SOCKET {
                if typ == libc::SO_TIMESTAMPNS
                    && len >= cmsg_len(std::mem::size_of::<libc::timespec>())
                {
                    let t = std::ptr::read_unaligned(data.cast::<libc::timespec>());
                    out.ts_ns = crate::num::ns_of_timespec(t.tv_sec, t.tv_nsec);
                } else if typ == SO_RXQ_OVFL && len >= cmsg_len(4) {
                    out.drops = Some(std::ptr::read_unaligned(data.cast::<u32>()));
                }
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    Ok(out)
}

fn data_frame(raw: u32, ext: bool, fd: bool, data: &[u8], ts: u64) -> Option<Frame> {
    let mut f = if fd {
        Frame::new_fd(raw, ext, data)
    } else {
        Frame::new(raw, ext, data)
    }
    .ok()?;
    f.timestamp_ns = ts;
    Some(f)
}

impl SocketCanBus {
    /// A classic CAN socket on `iface`.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        Self::open_with(iface, false)
    }

    /// A CAN FD socket (frames of up to 8 bytes still go out as classic frames).
    pub fn open_fd(iface: &str) -> Result<Self, BusError> {
        Self::open_with(iface, true)
    }

    fn open_with(iface: &str, fd: bool) -> Result<Self, BusError> {
        let (s, timestamps) = open(iface, fd)?;
        let name: Arc<str> = iface.into();
        let (want, got) = reopener(name.clone(), fd).map_err(|cause| BusError::Open {
            iface: name.clone(),
            cause,
        })?;
        let watched = Arc::new(AtomicU8::new(0));
        watch_link(name.clone(), watched.clone());
        Ok(Self {
            iface: name,
            sock: Some(s),
            stats: BusStats::default(),
            timestamps,
            want,
            got,
            drops_before: 0,
            drops_now: 0,
            watched,
            watched_seen: 0,
        })
    }

    fn down(&mut self, source: std::io::Error) -> BusError {
        self.sock = None;
        // Ask for a new socket now; `reopen` installs it when it has come.
        let _ = self.want.try_send(());
        BusError::Down {
            iface: self.iface.clone(),
            cause: source,
        }
    }

    fn is_down(e: &std::io::Error) -> bool {
        matches!(
            e.raw_os_error(),
            Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO)
        )
    }
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &Frame) -> Result<Sent, BusError> {
        let Some(s) = &self.sock else {
            return Err(BusError::Down {
                iface: self.iface.clone(),
                cause: std::io::Error::from_raw_os_error(libc::ENETDOWN),
            });
        };
        let id = if frame.is_extended() {
            socketcan::Id::Extended(
                socketcan::ExtendedId::new(frame.raw_id()).unwrap_or(socketcan::ExtendedId::ZERO),
            )
        } else {
            socketcan::Id::Standard(
                u16::try_from(frame.raw_id())
                    .ok()
                    .and_then(socketcan::StandardId::new)
                    .unwrap_or(socketcan::StandardId::ZERO),
            )
        };
        let sent = match s {
            Sock::Classic(s) => match CanFrame::new(id, frame.data()) {
                Some(f) => s.write_frame(&f),
                None => {
                    self.stats.tx_dropped += 1;
                    return Ok(Sent::Dropped);
                }
            },
            Sock::Fd(s) if frame.is_fd() => match CanFdFrame::new(id, frame.data()) {
                Some(f) => s.write_frame(&f),
                None => {
                    self.stats.tx_dropped += 1;
                    return Ok(Sent::Dropped);
                }
            },
            Sock::Fd(s) => match CanFrame::new(id, frame.data()) {
                Some(CanFrame::Data(f)) => s.write_frame(&f),
                _ => {
                    self.stats.tx_dropped += 1;
                    return Ok(Sent::Dropped);
                }
            },
        };
        match sent {
            Ok(()) => {
                self.stats.tx_frames += 1;
                Ok(Sent::Queued)
            }
            // A full transmit queue (ENOBUFS) or a would-block: drop and count, never wait.
            Err(e)
                if e.kind() == ErrorKind::WouldBlock || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                self.stats.tx_dropped += 1;
                Ok(Sent::Dropped)
            }
            Err(e) if Self::is_down(&e) => Err(self.down(e)),
            Err(e) => Err(BusError::Io {
                iface: self.iface.clone(),
                cause: e,
            }),
        }
    }

    fn recv(&mut self) -> Result<Option<Received>, BusError> {
        let w = self.watched.load(Ordering::Relaxed);
        if w != self.watched_seen {
            self.watched_seen = w;
            if let Some(st) = state_of_code(w) {
                self.stats.set_controller(st);
            }
        }
        let Some(sock) = &self.sock else {
            return Ok(None);
        };
        let fd = match sock {
            Sock::Classic(s) => s.as_raw_fd(),
            Sock::Fd(s) => s.as_raw_fd(),
        };
        let r = match recv_raw(fd) {
            Ok(r) => r,
            Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
            Err(e) if Self::is_down(&e) => return Err(self.down(e)),
            Err(e) => {
                return Err(BusError::Io {
                    iface: self.iface.clone(),
                    cause: e,
                });
            }
        };
        if let Some(d) = r.drops {
            // Cumulative per socket: what this socket dropped, on top of earlier sockets'.
            self.stats.kernel_drops = self.drops_before + u64::from(d);
            self.drops_now = u64::from(d);
        }
        let word = u32::from_ne_bytes([r.buf[0], r.buf[1], r.buf[2], r.buf[3]]);
        if word & CAN_ERR_FLAG != 0 {
            self.stats.rx_error_frames += 1;
            self.stats.count_error_class(word & CAN_EFF_MASK);
            // can_frame: data from byte 8 (error frames are classic, 8 bytes).
            if let Some(st) =
                super::link::state_from_error_frame(word & CAN_EFF_MASK, &r.buf[8..16])
            {
                self.stats.set_controller(st);
            }
            // Bus-off: the controller has left the bus. Say so (the loop faults with reason
            // "bus") and start a reopen; error-passive and other classes are counted only —
            // the controller is still on the bus.
            if word & super::bus::CAN_ERR_BUSOFF != 0 {
                return Err(self.down(std::io::Error::from_raw_os_error(libc::ENETDOWN)));
            }
            return Ok(Some(Received::Other));
        }
        if word & CAN_RTR_FLAG != 0 {
            self.stats.rx_remote += 1;
            return Ok(Some(Received::Other));
        }
        self.stats.rx_frames += 1;
        let ext = word & CAN_EFF_FLAG != 0;
        let id = if ext {
            word & CAN_EFF_MASK
        } else {
            word & CAN_SFF_MASK
        };
        // can_frame: len at 4, data from 8 (≤ 8); canfd_frame: len at 4, data from 8 (≤ 64).
        let fd = r.len == 72;
        let n = (r.buf[4] as usize).min(if fd { 64 } else { 8 });
        let ts = if self.timestamps { r.ts_ns } else { 0 };
        Ok(Some(
            data_frame(id, ext, fd, &r.buf[8..8 + n], ts).map_or(Received::Other, Received::Data),
        ))
    }

    fn stats(&self) -> BusStats {
        self.stats
    }

    /// Never opens here (see the module header): installs a socket the helper has opened, or
    /// asks for one.
    fn reopen(&mut self) -> Result<bool, BusError> {
        match self.got.try_recv() {
            Ok((s, ts)) => {
                self.sock = Some(s);
                self.timestamps = ts;
                self.stats.reopens += 1;
                // A new socket counts its drops from zero.
                self.drops_before += self.drops_now;
                self.drops_now = 0;
                Ok(true)
            }
            Err(_) => {
                if self.sock.is_none() {
                    let _ = self.want.try_send(());
                }
                Ok(self.sock.is_some())
            }
        }
    }

    fn name(&self) -> &str {
        &self.iface
    }
}

/// `CMSG_LEN` of a `payload`-byte control message, as the header's `usize` length.
fn cmsg_len(payload: usize) -> usize {
    // SAFETY: `CMSG_LEN` only does arithmetic on its argument (libc marks it
    // `unsafe` because it is a C macro); it reads and writes no memory.
    let len = unsafe { libc::CMSG_LEN(crate::num::clamp_u32(payload)) };
    usize::try_from(len).unwrap_or(usize::MAX)
}
