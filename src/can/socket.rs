//! The SocketCAN backend through the `socketcan` crate: classic CAN, non-blocking, error
//! frames counted by class, kernel receive timestamps (SO_TIMESTAMPNS) kept on the frame, and
//! a reopen when the interface goes down or bus-off.

use std::io::ErrorKind;
use std::time::UNIX_EPOCH;

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions};

use super::{Bus, BusError, BusStats, Frame};

pub struct SocketCanBus {
    iface: String,
    sock: Option<CanSocket>,
    stats: BusStats,
    timestamps: bool,
}

fn open(iface: &str) -> Result<(CanSocket, bool), BusError> {
    let err = |source| BusError::Open {
        iface: iface.to_string(),
        source,
    };
    let s = CanSocket::open(iface).map_err(err)?;
    s.set_nonblocking(true).map_err(err)?;
    s.set_error_filter_accept_all().map_err(err)?;
    // Our own frames are not echoed back to us (the default), so the loop reads only peers.
    let timestamps = s.set_recv_timestamp(true).is_ok();
    Ok((s, timestamps))
}

impl SocketCanBus {
    pub fn open(iface: &str) -> Result<Self, BusError> {
        let (s, timestamps) = open(iface)?;
        Ok(Self {
            iface: iface.to_string(),
            sock: Some(s),
            stats: BusStats::default(),
            timestamps,
        })
    }

    fn down(&mut self, source: std::io::Error) -> BusError {
        self.sock = None;
        BusError::Down {
            iface: self.iface.clone(),
            source,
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
                source: std::io::Error::from_raw_os_error(libc::ENETDOWN),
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
        let Some(f) = CanFrame::new(id, frame.data()) else {
            self.stats.tx_dropped += 1;
            return Ok(());
        };
        match s.write_frame(&f) {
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
                source: e,
            }),
        }
    }

    fn try_recv(&mut self) -> Result<Option<Frame>, BusError> {
        loop {
            let Some(s) = &self.sock else { return Ok(None) };
            let got = if self.timestamps {
                s.read_frame_with_timestamp().map(|(f, t)| {
                    (
                        f,
                        t.duration_since(UNIX_EPOCH)
                            .map_or(0, |d| d.as_nanos() as u64),
                    )
                })
            } else {
                s.read_frame().map(|f| (f, 0))
            };
            match got {
                Ok((CanFrame::Data(d), ts)) => {
                    self.stats.rx_frames += 1;
                    let (raw, ext) = match d.id() {
                        socketcan::Id::Standard(s) => (s.as_raw() as u32, false),
                        socketcan::Id::Extended(e) => (e.as_raw(), true),
                    };
                    match Frame::new(raw, ext, d.data()) {
                        Ok(mut f) => {
                            f.timestamp_ns = ts;
                            return Ok(Some(f));
                        }
                        Err(_) => continue,
                    }
                }
                Ok((CanFrame::Error(e), _)) => {
                    self.stats.count_error_class(e.error_bits());
                    continue;
                }
                Ok((CanFrame::Remote(_), _)) => continue,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                // No SO_TIMESTAMPNS control message: read on without timestamps.
                Err(e) if e.kind() == ErrorKind::InvalidData && self.timestamps => {
                    self.timestamps = false;
                    continue;
                }
                Err(e) if Self::is_down(&e) => return Err(self.down(e)),
                Err(e) => {
                    return Err(BusError::Io {
                        iface: self.iface.clone(),
                        source: e,
                    });
                }
            }
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }

    fn reopen(&mut self) -> Result<bool, BusError> {
        match open(&self.iface) {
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
