//! The SocketCAN backend through the `socketcan` crate: classic CAN, or CAN FD where the DBC
//! has messages longer than 8 bytes; non-blocking, error frames counted by class, kernel
//! receive timestamps (SO_TIMESTAMPNS) kept on the frame, and a reopen when the interface goes
//! down or bus-off.

use std::io::ErrorKind;
use std::time::UNIX_EPOCH;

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
    fd: bool,
    stats: BusStats,
    timestamps: bool,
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
        Ok(Self {
            iface: iface.into(),
            sock: Some(s),
            fd,
            stats: BusStats::default(),
            timestamps,
        })
    }

    fn down(&mut self, source: std::io::Error) -> BusError {
        self.sock = None;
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

    fn reopen(&mut self) -> Result<bool, BusError> {
        match open(&self.iface, self.fd) {
            Ok((s, ts)) => {
                self.sock = Some(s);
                self.timestamps = ts;
                self.stats.reopens += 1;
                Ok(true)
            }
            Err(_) => Ok(false),
        }
    }

    fn name(&self) -> &str {
        &self.iface
    }
}
