//! XCP on Ethernet over UDP: each XCP packet behind a 4-byte header (LEN, CTR, both
//! little-endian u16), several to a datagram; responses go back to the sender with the slave's
//! own counter, which every slave → master packet (response, event, DTO) steps by one. The
//! server's thread stays off the loop's CPU and ends with the run's stop flag.
//!
//! While a DAQ list runs the thread arms the loop's feed, wakes every [`DAQ_POLL`] to take
//! what the loop wrote, and sends the DTOs to the master that last sent a command, packed into
//! datagrams of at most [`DATAGRAM`] bytes.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use super::protocol::Slave;
use super::{Memory, XcpError, serve};
use crate::rt::feed::FeedReader;

/// The transport header's length \[bytes\].
pub(crate) const HEADER: usize = 4;
/// Largest command and response packet on UDP \[bytes\].
pub const MAX_CTO: u8 = 255;
/// Largest data packet on UDP \[bytes\]: one Ethernet frame's payload with room for the IP,
/// UDP and XCP headers.
pub const MAX_DTO: u16 = 1400;
/// The largest datagram the slave sends \[bytes\]: one Ethernet frame's UDP payload.
pub const DATAGRAM: usize = 1472;
/// How often the thread takes the feed's samples while DAQ runs (the receive timeout).
pub const DAQ_POLL: Duration = Duration::from_millis(2);
/// The receive timeout otherwise, so the stop flag is seen.
const IDLE_POLL: Duration = Duration::from_millis(100);

/// The XCP packets of one datagram, in order; a header whose length runs past the datagram
/// (or is zero) ends it, and is counted by the caller as garbage.
pub fn packets(datagram: &[u8]) -> (Vec<(u16, &[u8])>, bool) {
    let mut out = Vec::new();
    let mut rest = datagram;
    while !rest.is_empty() {
        if rest.len() < HEADER {
            return (out, false);
        }
        let len = usize::from(u16::from_le_bytes([rest[0], rest[1]]));
        let ctr = u16::from_le_bytes([rest[2], rest[3]]);
        if len == 0 || rest.len() < HEADER + len {
            return (out, false);
        }
        out.push((ctr, &rest[HEADER..HEADER + len]));
        rest = &rest[HEADER + len..];
    }
    (out, true)
}

/// What the UDP server counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UdpStats {
    /// Datagrams received.
    pub datagrams: u64,
    /// Datagrams with a header that lied about its length (the rest of them dropped).
    pub garbage: u64,
    /// Datagrams sent (responses, events, DTOs).
    pub sent: u64,
    /// Datagrams that could not be sent.
    pub send_errors: u64,
}

/// Packs slave → master packets into datagrams, each packet behind its header with the
/// slave's counter.
struct Outbox {
    buf: Vec<u8>,
    ctr: u16,
}

impl Outbox {
    /// Appends `p`; a full datagram is sent first.
    fn put(&mut self, p: &[u8], sock: &UdpSocket, peer: SocketAddr, stats: &mut UdpStats) {
        if self.buf.len() + HEADER + p.len() > DATAGRAM {
            self.flush(sock, peer, stats);
        }
        let len = u16::try_from(p.len()).unwrap_or(0);
        self.buf.extend_from_slice(&len.to_le_bytes());
        self.buf.extend_from_slice(&self.ctr.to_le_bytes());
        self.buf.extend_from_slice(p);
        self.ctr = self.ctr.wrapping_add(1);
    }

    fn flush(&mut self, sock: &UdpSocket, peer: SocketAddr, stats: &mut UdpStats) {
        if self.buf.is_empty() {
            return;
        }
        match sock.send_to(&self.buf, peer) {
            Ok(_) => stats.sent += 1,
            Err(_) => stats.send_errors += 1,
        }
        self.buf.clear();
    }
}

/// A running XCP-on-UDP slave.
pub struct UdpServer {
    /// The address it listens on (port 0 resolved).
    pub addr: SocketAddr,
    handle: std::thread::JoinHandle<(Slave, UdpStats)>,
}

/// A bound socket, not served yet: its address is known (port 0 resolved) before the slave
/// that names it in its A2L is built.
pub struct Bound {
    sock: UdpSocket,
    /// The address it listens on.
    pub addr: SocketAddr,
}

/// Binds `addr` (`127.0.0.1:5555`; port 0 takes any free port).
pub fn bind(addr: &str) -> Result<Bound, XcpError> {
    let err = |cause| XcpError::Bind {
        addr: addr.to_string(),
        cause,
    };
    let sock = UdpSocket::bind(addr).map_err(err)?;
    sock.set_read_timeout(Some(IDLE_POLL)).map_err(err)?;
    let local = sock.local_addr().map_err(err)?;
    Ok(Bound { sock, addr: local })
}

impl UdpServer {
    /// Binds `addr` and serves `slave` at once (see [`bind`] and [`Bound::serve`]).
    pub fn start<M: Memory + Send + 'static>(
        addr: &str,
        slave: Slave,
        mem: M,
        feed: Option<FeedReader>,
        loop_cpu: Option<usize>,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, XcpError> {
        bind(addr)?.serve(slave, mem, feed, loop_cpu, stop)
    }
    /// Waits for the server's thread (it ends with the stop flag); the slave's and the
    /// transport's counters.
    pub fn join(self) -> Option<(Slave, UdpStats)> {
        self.handle.join().ok()
    }
}

impl Bound {
    /// Serves `slave` over `mem` (and DAQ over `feed`) on its own thread, kept off
    /// `loop_cpu`, until `stop`.
    pub fn serve<M: Memory + Send + 'static>(
        self,
        slave: Slave,
        mem: M,
        feed: Option<FeedReader>,
        loop_cpu: Option<usize>,
        stop: Arc<AtomicBool>,
    ) -> Result<UdpServer, XcpError> {
        let addr = self.addr;
        let link = UdpLink {
            sock: self.sock,
            buf: vec![0u8; 65_536],
            out: Outbox {
                buf: Vec::with_capacity(DATAGRAM),
                ctr: 0,
            },
            peer: None,
            polling: false,
            stats: UdpStats::default(),
        };
        let handle = serve::spawn(
            ("leafhil-xcp", "UDP"),
            link,
            (slave, mem),
            feed,
            loop_cpu,
            stop,
        )?;
        Ok(UdpServer { addr, handle })
    }
}

/// XCP on UDP's side of the serve loop.
struct UdpLink {
    sock: UdpSocket,
    /// One datagram in.
    buf: Vec<u8>,
    out: Outbox,
    /// The master that last sent a command: DTOs go to it.
    peer: Option<SocketAddr>,
    /// Whether the receive timeout is DAQ's (else idle).
    polling: bool,
    stats: UdpStats,
}

impl serve::Link for UdpLink {
    type Stats = UdpStats;

    fn receive<M: Memory>(&mut self, slave: &mut Slave, mem: &mut M, res: &mut Vec<u8>) -> bool {
        let Ok((n, from)) = self.sock.recv_from(&mut self.buf) else {
            return false;
        };
        self.stats.datagrams += 1;
        let (pkts, whole) = packets(&self.buf[..n]);
        if !whole {
            self.stats.garbage += 1;
        }
        for (_, p) in pkts {
            if slave.handle(p, mem, res) {
                self.out.put(res, &self.sock, from, &mut self.stats);
                // DTOs go to the master that is talking to the slave.
                self.peer = Some(from);
            }
        }
        self.out.flush(&self.sock, from, &mut self.stats);
        true
    }

    fn send_dto(&mut self, packet: &[u8]) {
        // A list runs only after its CONNECT, so there is a peer.
        if let Some(to) = self.peer {
            self.out.put(packet, &self.sock, to, &mut self.stats);
        }
    }

    fn end_turn(&mut self, _busy: bool, daq_running: bool) {
        if let Some(to) = self.peer {
            self.out.flush(&self.sock, to, &mut self.stats);
        }
        if daq_running != self.polling {
            self.polling = daq_running;
            let t = if daq_running { DAQ_POLL } else { IDLE_POLL };
            let _ = self.sock.set_read_timeout(Some(t));
        }
    }

    fn into_stats(self) -> UdpStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_datagram_splits_into_its_packets_and_a_lying_header_ends_it() {
        let d = [2, 0, 7, 0, 0xFF, 0x00, 1, 0, 8, 0, 0xFD];
        let (p, whole) = packets(&d);
        assert!(whole);
        assert_eq!(p, vec![(7, &[0xFF, 0x00][..]), (8, &[0xFD][..])]);
        let (p, whole) = packets(&[2, 0, 7, 0, 0xFF, 0x00, 9, 0, 8, 0, 0xFD]);
        assert_eq!((p.len(), whole), (1, false));
        assert_eq!(packets(&[0, 0, 0, 0]), (vec![], false));
        assert_eq!(packets(&[1, 0]), (vec![], false));
    }
}
