//! XCP on CAN (classic and FD): one XCP packet per frame, commands on the master's ID,
//! responses, events and DTOs on the slave's, `GET_SLAVE_ID` on the broadcast ID. A frame is
//! as long as its packet, or padded to `max_dlc` (`MAX_DLC_REQUIRED`); on CAN FD a packet
//! longer than 8 bytes goes in the next length the bus has.
//!
//! The thread owns its own [`Bus`] endpoint (a second socket on the rig's interface, or one
//! of its own on a measurement bus), polls it without blocking, stays off the loop's CPU and
//! ends with the run's stop flag. While a DAQ list runs it arms the loop's feed and sends each
//! sample's DTOs; the slave refuses a DAQ configuration past the config's frame budget, so the
//! DTOs cannot crowd the rig's frames off the bus. A DTO the bus does not take is counted.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use super::protocol::Slave;
use super::{Memory, XcpError, serve};
use crate::can::{Bus, Frame, Sent};
use crate::rt::feed::FeedReader;

/// How long the thread sleeps when the bus had nothing for it.
pub(crate) const POLL: Duration = Duration::from_micros(250);
/// Frames read before the thread looks at the feed again.
const READS_PER_TURN: usize = 64;
/// `TRANSPORT_LAYER_CMD` and its `GET_SLAVE_ID` sub-command.
const TRANSPORT_LAYER_CMD: u8 = 0xF2;
const GET_SLAVE_ID: u8 = 0xFF;

/// XCP on CAN's frames as the HIL config's `[xcp.can]` gives them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanTransport {
    /// Master → slave: (ID, 29-bit).
    pub master: (u32, bool),
    /// Slave → master.
    pub slave: (u32, bool),
    /// Where a master looks for slaves (`GET_SLAVE_ID`).
    pub broadcast: Option<(u32, bool)>,
    /// CAN FD frames.
    pub fd: bool,
    /// A frame's largest payload: `MAX_CTO` and `MAX_DTO` \[bytes\].
    pub max_dlc: u8,
    /// Pad every frame to `max_dlc`.
    pub pad: bool,
}

impl CanTransport {
    /// The frame that carries `packet` on the slave's ID; `None` for a packet longer than
    /// `max_dlc` (never, from the slave, which keeps to its `MAX_CTO`).
    pub fn frame(&self, packet: &[u8]) -> Option<Frame> {
        let max = usize::from(self.max_dlc);
        if packet.len() > max {
            return None;
        }
        let len = if self.pad {
            max
        } else if self.fd {
            crate::can::frame::DLC_LENGTHS
                .into_iter()
                .map(usize::from)
                .find(|n| *n >= packet.len())
                .unwrap_or(max)
        } else {
            packet.len()
        };
        let mut data = [0u8; 64];
        data[..packet.len()].copy_from_slice(packet);
        let (id, ext) = self.slave;
        if self.fd {
            Frame::new_fd(id, ext, &data[..len]).ok()
        } else {
            Frame::new(id, ext, &data[..len]).ok()
        }
    }

    /// The answer to `GET_SLAVE_ID` (`F2 FF 'X' 'C' 'P' mode`): `FF`, the echo (mode 0) or
    /// its inverse (mode 1), and the master's ID as the A2L writes it (bit 31: 29-bit).
    pub(crate) fn slave_id_answer(&self, p: &[u8]) -> Option<[u8; 8]> {
        let [
            TRANSPORT_LAYER_CMD,
            GET_SLAVE_ID,
            b'X',
            b'C',
            b'P',
            mode,
            ..,
        ] = *p
        else {
            return None;
        };
        let xcp = match mode {
            0 => [b'X', b'C', b'P'],
            1 => [!b'X', !b'C', !b'P'],
            _ => return None,
        };
        let (id, ext) = self.master;
        let raw = if ext { id | 0x8000_0000 } else { id };
        let r = raw.to_le_bytes();
        Some([0xFF, xcp[0], xcp[1], xcp[2], r[0], r[1], r[2], r[3]])
    }
}

/// What the CAN transport counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CanStats {
    /// Frames on the master's or broadcast ID.
    pub commands: u64,
    /// Other frames read and passed over (the rig's, the loop's).
    pub others: u64,
    /// Frames sent (responses, events, DTOs).
    pub sent: u64,
    /// Frames the bus did not take (its queue full, the interface down).
    pub dropped: u64,
    /// Bus errors (a read or send failed).
    pub bus_errors: u64,
}

/// A running XCP-on-CAN slave.
pub struct CanServer {
    handle: std::thread::JoinHandle<(Slave, CanStats)>,
}

impl CanServer {
    /// Serves `slave` over `mem` (and DAQ over `feed`) on `bus` with the frames of `t`, on
    /// its own thread kept off `loop_cpu`, until `stop`.
    pub fn start<M: Memory + Send + 'static>(
        bus: Box<dyn Bus>,
        t: CanTransport,
        slave: Slave,
        mem: M,
        feed: Option<FeedReader>,
        loop_cpu: Option<usize>,
        stop: Arc<AtomicBool>,
    ) -> Result<Self, XcpError> {
        let link = CanLink {
            bus,
            t,
            stats: CanStats::default(),
        };
        let handle = serve::spawn(
            ("leafhil-xcp-can", "CAN"),
            link,
            (slave, mem),
            feed,
            loop_cpu,
            stop,
        )?;
        Ok(Self { handle })
    }

    /// Waits for the server's thread (it ends with the stop flag); the slave's and the
    /// transport's counters.
    pub fn join(self) -> Option<(Slave, CanStats)> {
        self.handle.join().ok()
    }
}

/// XCP on CAN's side of the serve loop.
struct CanLink {
    bus: Box<dyn Bus>,
    t: CanTransport,
    stats: CanStats,
}

impl serve::Link for CanLink {
    type Stats = CanStats;

    fn receive<M: Memory>(&mut self, slave: &mut Slave, mem: &mut M, res: &mut Vec<u8>) -> bool {
        let (bus, t, stats) = (&mut self.bus, &self.t, &mut self.stats);
        let mut busy = false;
        for _ in 0..READS_PER_TURN {
            match bus.try_recv() {
                Ok(Some(f)) => {
                    busy = true;
                    let key = (f.raw_id(), f.is_extended());
                    if key != t.master && Some(key) != t.broadcast {
                        stats.others += 1;
                        continue;
                    }
                    stats.commands += 1;
                    if let Some(a) = t.slave_id_answer(f.data()) {
                        send(bus.as_mut(), t, &a, stats);
                    } else if key == t.master && slave.handle(f.data(), mem, res) {
                        send(bus.as_mut(), t, res, stats);
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    stats.bus_errors += 1;
                    let _ = bus.reopen();
                    break;
                }
            }
        }
        busy
    }

    fn send_dto(&mut self, packet: &[u8]) {
        send(self.bus.as_mut(), &self.t, packet, &mut self.stats);
    }

    fn end_turn(&mut self, busy: bool, _daq_running: bool) {
        if !busy {
            std::thread::sleep(POLL);
        }
    }

    fn into_stats(self) -> CanStats {
        self.stats
    }
}

fn send(bus: &mut dyn Bus, t: &CanTransport, packet: &[u8], stats: &mut CanStats) {
    let Some(f) = t.frame(packet) else {
        stats.dropped += 1;
        return;
    };
    match bus.send(&f) {
        Ok(Sent::Queued) => stats.sent += 1,
        Ok(Sent::Dropped) => stats.dropped += 1,
        Err(_) => {
            stats.bus_errors += 1;
            stats.dropped += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(fd: bool, max_dlc: u8, pad: bool) -> CanTransport {
        CanTransport {
            master: (0x7F0, false),
            slave: (0x1234_5678, true),
            broadcast: Some((0x7F2, false)),
            fd,
            max_dlc,
            pad,
        }
    }

    #[test]
    fn a_frame_is_as_long_as_its_packet_padded_or_the_next_fd_length() {
        let f = t(false, 8, false).frame(&[0xFF, 1, 2]).unwrap();
        assert_eq!(
            (f.raw_id(), f.is_extended(), f.data()),
            (0x1234_5678, true, &[0xFF, 1, 2][..])
        );
        assert!(!f.is_fd());
        assert_eq!(
            t(false, 8, true).frame(&[0xFF]).unwrap().data(),
            [0xFF, 0, 0, 0, 0, 0, 0, 0]
        );
        let f = t(true, 64, false).frame(&[7; 13]).unwrap();
        assert!(f.is_fd());
        assert_eq!(f.data().len(), 16, "13 bytes go in a 16-byte FD frame");
        assert_eq!(t(true, 64, false).frame(&[7; 3]).unwrap().data().len(), 3);
        assert!(
            t(true, 64, false).frame(&[7; 3]).unwrap().is_fd(),
            "FD even when short"
        );
        assert!(t(false, 8, false).frame(&[0; 9]).is_none());
    }

    #[test]
    fn get_slave_id_echoes_or_inverts_and_names_the_master_id() {
        let c = t(false, 8, false);
        assert_eq!(
            c.slave_id_answer(&[0xF2, 0xFF, b'X', b'C', b'P', 0]),
            Some([0xFF, b'X', b'C', b'P', 0xF0, 0x07, 0, 0])
        );
        assert_eq!(
            c.slave_id_answer(&[0xF2, 0xFF, b'X', b'C', b'P', 1])
                .unwrap()[1..4],
            [!b'X', !b'C', !b'P']
        );
        assert_eq!(c.slave_id_answer(&[0xF2, 0xFF, b'X', b'C', b'Q', 0]), None);
        assert_eq!(c.slave_id_answer(&[0xF2, 0xFF]), None);
    }
}
