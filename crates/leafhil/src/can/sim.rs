//! The in-process bus on `crossbeam-channel`: every node sees every other node's frames, like
//! a real bus, for machines without kernel CAN and for tests. Queues are bounded and
//! preallocated; a full peer queue drops the frame (counted) instead of blocking the sender.

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};

use super::{Bus, BusError, BusStats, Frame, Received, Sent};

/// One endpoint on the in-process bus.
pub struct SimNode {
    name: String,
    rx: Receiver<Frame>,
    peers: Vec<Sender<Frame>>,
    stats: BusStats,
}

/// Builds `n` connected nodes, each with a receive queue of `depth` frames: every node sees
/// what every other node sends, never its own frames, as on a CAN bus.
///
/// ```
/// use leafhil::can::{Bus, Frame, sim};
///
/// let mut nodes = sim::bus(2, 16);
/// let f = Frame::new(0x100, false, &[1, 2, 3]).unwrap();
/// nodes[0].send(&f).unwrap();
/// assert_eq!(nodes[1].try_recv().unwrap().map(|g| g.raw_id()), Some(0x100));
/// assert!(nodes[0].try_recv().unwrap().is_none(), "no echo of its own frame");
/// ```
pub fn bus(n: usize, depth: usize) -> Vec<SimNode> {
    let chans: Vec<(Sender<Frame>, Receiver<Frame>)> = (0..n).map(|_| bounded(depth)).collect();
    (0..n)
        .map(|i| SimNode {
            name: format!("sim{i}"),
            rx: chans[i].1.clone(),
            peers: chans
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, (s, _))| s.clone())
                .collect(),
            stats: BusStats::default(),
        })
        .collect()
}

impl Bus for SimNode {
    fn send(&mut self, frame: &Frame) -> Result<Sent, BusError> {
        self.stats.tx_frames += 1;
        let mut taken = self.peers.is_empty();
        for p in &self.peers {
            match p.try_send(*frame) {
                Ok(()) => taken = true,
                Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                    self.stats.tx_dropped += 1;
                }
            }
        }
        // On the wire if any peer heard it; a full peer is that reader's loss, as a full
        // kernel receive queue is.
        Ok(if taken { Sent::Queued } else { Sent::Dropped })
    }
    fn recv(&mut self) -> Result<Option<Received>, BusError> {
        match self.rx.try_recv() {
            Ok(f) => {
                self.stats.rx_frames += 1;
                Ok(Some(Received::Data(f)))
            }
            Err(_) => Ok(None),
        }
    }
    fn stats(&self) -> BusStats {
        self.stats
    }
    fn reopen(&mut self) -> Result<bool, BusError> {
        Ok(true)
    }
    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_node_sees_the_others_but_not_itself() {
        let mut n = bus(3, 8);
        let f = Frame::new(0x42, false, &[1, 2]).unwrap();
        n[0].send(&f).unwrap();
        assert_eq!(n[0].try_recv().unwrap(), None);
        assert_eq!(n[1].try_recv().unwrap(), Some(f));
        assert_eq!(n[2].try_recv().unwrap(), Some(f));
        assert_eq!(n[1].try_recv().unwrap(), None);
    }

    #[test]
    fn a_full_queue_drops_and_counts() {
        let mut n = bus(2, 2);
        let f = Frame::new(1, false, &[]).unwrap();
        for _ in 0..5 {
            n[0].send(&f).unwrap();
        }
        assert_eq!(n[0].stats().tx_dropped, 3);
    }
}
