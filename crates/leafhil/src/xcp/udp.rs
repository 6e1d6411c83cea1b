//! XCP on Ethernet over UDP: each XCP packet behind a 4-byte header (LEN, CTR, both
//! little-endian u16), several to a datagram; responses go back to the sender with the slave's
//! own counter. The server's thread stays off the loop's CPU and ends with the run's stop flag.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::XcpError;
use super::protocol::{Memory, Slave};

/// The transport header's length \[bytes\].
pub const HEADER: usize = 4;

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
    /// Responses that could not be sent.
    pub send_errors: u64,
}

/// A running XCP-on-UDP slave.
pub struct UdpServer {
    /// The address it listens on (port 0 resolved).
    pub addr: SocketAddr,
    handle: std::thread::JoinHandle<(Slave, UdpStats)>,
}

impl UdpServer {
    /// Binds `addr` (`127.0.0.1:5555`; port 0 takes any free port) and serves `slave` over
    /// `mem` on its own thread, kept off `loop_cpu`, until `stop`.
    pub fn start<M: Memory + Send + 'static>(
        addr: &str,
        mut slave: Slave,
        mut mem: M,
        loop_cpu: Option<usize>,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, XcpError> {
        let bind = |cause| XcpError::Bind {
            addr: addr.to_string(),
            cause,
        };
        let sock = UdpSocket::bind(addr).map_err(bind)?;
        sock.set_read_timeout(Some(Duration::from_millis(100)))
            .map_err(bind)?;
        let local = sock.local_addr().map_err(bind)?;
        let handle = std::thread::Builder::new()
            .name("leafhil-xcp".into())
            .spawn(move || {
                if let Some(cpu) = loop_cpu {
                    crate::rt::sched::keep_off(cpu);
                }
                let mut stats = UdpStats::default();
                let mut buf = vec![0u8; 65_536];
                let mut res = Vec::with_capacity(256);
                let mut reply = Vec::with_capacity(2048);
                let mut ctr: u16 = 0;
                while !stop.load(Ordering::Relaxed) {
                    let Ok((n, peer)) = sock.recv_from(&mut buf) else {
                        continue;
                    };
                    stats.datagrams += 1;
                    let (pkts, whole) = packets(&buf[..n]);
                    if !whole {
                        stats.garbage += 1;
                    }
                    reply.clear();
                    for (_, p) in pkts {
                        if slave.handle(p, &mut mem, &mut res) {
                            let len = u16::try_from(res.len()).unwrap_or(0);
                            reply.extend_from_slice(&len.to_le_bytes());
                            reply.extend_from_slice(&ctr.to_le_bytes());
                            reply.extend_from_slice(&res);
                            ctr = ctr.wrapping_add(1);
                        }
                    }
                    if !reply.is_empty() && sock.send_to(&reply, peer).is_err() {
                        stats.send_errors += 1;
                    }
                }
                (slave, stats)
            })
            .map_err(bind)?;
        Ok(Self {
            addr: local,
            handle,
        })
    }

    /// Waits for the server's thread (it ends with the stop flag); the slave's and the
    /// transport's counters.
    pub fn join(self) -> Option<(Slave, UdpStats)> {
        self.handle.join().ok()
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
