//! The SocketCAN backend through the `socketcan` crate: classic CAN, or CAN FD where the DBC
//! has messages longer than 8 bytes; non-blocking, error frames counted by class, kernel
//! receive timestamps (SO_TIMESTAMPNS) kept on the frame, and a reopen when the interface goes
//! down or the controller reports bus-off.
//!
//! Opening a socket is several syscalls: it never happens on the caller's (the real-time)
//! thread after construction. A helper thread, started with the bus, opens a new socket on
//! request with backoff (100 ms doubling to 2 s) and hands it over a channel; `reopen` only
//! looks whether one has arrived.

use std::io::ErrorKind;
use std::time::{Duration, UNIX_EPOCH};

use crossbeam_channel::{Receiver, Sender, bounded};

use socketcan::{
    CanAnyFrame, CanFdFrame, CanFdSocket, CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions,
};

use std::sync::Arc;

use super::{Bus, BusError, BusStats, Frame, Received};

enum Sock {
    Classic(CanSocket),
    Fd(CanFdSocket),
}

pub struct SocketCanBus {
    iface: Arc<str>,
    sock: Option<Sock>,
    stats: BusStats,
    timestamps: bool,
    /// Ask the helper for a new socket (a pending request is enough: capacity 1).
    want: Sender<()>,
    /// New sockets from the helper.
    got: Receiver<Opened>,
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
        Ok((Sock::Fd(s), ts))
    } else {
        let s = CanSocket::open(iface).map_err(err)?;
        s.set_nonblocking(true).map_err(err)?;
        s.set_error_filter_accept_all().map_err(err)?;
        let ts = s.set_recv_timestamp(true).is_ok();
        Ok((Sock::Classic(s), ts))
    }
}

fn data_frame(raw: u32, ext: bool, data: &[u8], ts: u64) -> Option<Frame> {
    let mut f = Frame::new(raw, ext, data).ok()?;
    f.timestamp_ns = ts;
    Some(f)
}

fn ids(id: socketcan::Id) -> (u32, bool) {
    match id {
        socketcan::Id::Standard(s) => (s.as_raw() as u32, false),
        socketcan::Id::Extended(e) => (e.as_raw(), true),
    }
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
        Ok(Self {
            iface: name,
            sock: Some(s),
            stats: BusStats::default(),
            timestamps,
            want,
            got,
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
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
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
                socketcan::StandardId::new(frame.raw_id() as u16)
                    .unwrap_or(socketcan::StandardId::ZERO),
            )
        };
        let sent = match s {
            Sock::Classic(s) => match CanFrame::new(id, frame.data()) {
                Some(f) => s.write_frame(&f),
                None => {
                    self.stats.tx_dropped += 1;
                    return Ok(());
                }
            },
            Sock::Fd(s) if frame.data().len() > 8 => match CanFdFrame::new(id, frame.data()) {
                Some(f) => s.write_frame(&f),
                None => {
                    self.stats.tx_dropped += 1;
                    return Ok(());
                }
            },
            Sock::Fd(s) => match CanFrame::new(id, frame.data()) {
                Some(CanFrame::Data(f)) => s.write_frame(&f),
                _ => {
                    self.stats.tx_dropped += 1;
                    return Ok(());
                }
            },
        };
        match sent {
            Ok(()) => {
                self.stats.tx_frames += 1;
                Ok(())
            }
            // A full transmit queue (ENOBUFS) or a would-block: drop and count, never wait.
            Err(e)
                if e.kind() == ErrorKind::WouldBlock || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                self.stats.tx_dropped += 1;
                Ok(())
            }
            Err(e) if Self::is_down(&e) => Err(self.down(e)),
            Err(e) => Err(BusError::Io {
                iface: self.iface.clone(),
                cause: e,
            }),
        }
    }

    fn recv(&mut self) -> Result<Option<Received>, BusError> {
        loop {
            let Some(sock) = &self.sock else {
                return Ok(None);
            };
            let stamp = |t: std::time::SystemTime| {
                t.duration_since(UNIX_EPOCH)
                    .map_or(0, |d| d.as_nanos() as u64)
            };
            // Normalise both socket kinds to an any-frame and a timestamp.
            let got: std::io::Result<(CanAnyFrame, u64)> = match (sock, self.timestamps) {
                (Sock::Classic(s), true) => s
                    .read_frame_with_timestamp()
                    .map(|(f, t)| (f.into(), stamp(t))),
                (Sock::Classic(s), false) => s.read_frame().map(|f| (f.into(), 0)),
                (Sock::Fd(s), true) => s.read_frame_with_timestamp().map(|(f, t)| (f, stamp(t))),
                (Sock::Fd(s), false) => s.read_frame().map(|f| (f, 0)),
            };
            match got {
                Ok((CanAnyFrame::Normal(d), ts)) => {
                    self.stats.rx_frames += 1;
                    let (raw, ext) = ids(d.id());
                    return Ok(Some(
                        data_frame(raw, ext, d.data(), ts).map_or(Received::Other, Received::Data),
                    ));
                }
                Ok((CanAnyFrame::Fd(d), ts)) => {
                    self.stats.rx_frames += 1;
                    let (raw, ext) = ids(d.id());
                    return Ok(Some(
                        data_frame(raw, ext, d.data(), ts).map_or(Received::Other, Received::Data),
                    ));
                }
                Ok((CanAnyFrame::Error(e), _)) => {
                    self.stats.rx_error_frames += 1;
                    self.stats.count_error_class(e.error_bits());
                    // Bus-off: the controller has left the bus. Say so (the loop faults with
                    // reason "bus") and start a reopen; error-passive and other classes are
                    // counted only — the controller is still on the bus.
                    if e.error_bits() & 0x040 != 0 {
                        return Err(self.down(std::io::Error::from_raw_os_error(libc::ENETDOWN)));
                    }
                    return Ok(Some(Received::Other));
                }
                Ok((CanAnyFrame::Remote(_), _)) => {
                    self.stats.rx_remote += 1;
                    return Ok(Some(Received::Other));
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                // No SO_TIMESTAMPNS control message: read on without timestamps.
                Err(e) if e.kind() == ErrorKind::InvalidData && self.timestamps => {
                    self.timestamps = false
                }
                Err(e) if Self::is_down(&e) => return Err(self.down(e)),
                Err(e) => {
                    return Err(BusError::Io {
                        iface: self.iface.clone(),
                        cause: e,
                    });
                }
            }
        }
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
