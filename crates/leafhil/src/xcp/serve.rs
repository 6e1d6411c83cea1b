//! The one serve loop every XCP transport runs on its own thread: commands in and responses
//! out through the transport's [`Link`], a DAQ turn on the loop's feed, until the run's stop
//! flag. The thread stays off the loop's CPU. Owns the loop's shape; the bytes on the wire
//! are each transport's.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use super::protocol::Slave;
use super::{Memory, XcpError};
use crate::rt::feed::FeedReader;

/// A transport's side of the serve loop.
pub(crate) trait Link: Send + 'static {
    /// What the transport counts, handed back when the thread ends.
    type Stats: Send + 'static;

    /// Takes what commands have come (waiting at most the transport's poll), answers each
    /// through `slave` over `mem` with `res` as scratch. Whether anything came.
    fn receive<M: Memory>(&mut self, slave: &mut Slave, mem: &mut M, res: &mut Vec<u8>) -> bool;

    /// Sends one DTO to the master.
    fn send_dto(&mut self, packet: &[u8]);

    /// Ends a turn: `busy` whether commands or samples came, `daq_running` whether a list
    /// runs (a transport polls faster while one does).
    fn end_turn(&mut self, busy: bool, daq_running: bool);

    /// The counters, at the end.
    fn into_stats(self) -> Self::Stats;
}

/// Serves `slave` over `mem` (and DAQ over `feed`) through `link` on a thread named `name`,
/// kept off `loop_cpu`, until `stop`; `transport` names it in the error if the thread cannot
/// start.
pub(crate) fn spawn<L: Link, M: Memory + Send + 'static>(
    (name, transport): (&str, &'static str),
    mut link: L,
    (mut slave, mut mem): (Slave, M),
    mut feed: Option<FeedReader>,
    loop_cpu: Option<usize>,
    stop: Arc<AtomicBool>,
) -> Result<JoinHandle<(Slave, L::Stats)>, XcpError> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            if let Some(cpu) = loop_cpu {
                crate::rt::sched::keep_off(cpu);
            }
            let mut res = Vec::with_capacity(256);
            let mut refusals = 0;
            while !stop.load(Ordering::Relaxed) {
                let mut busy = link.receive(&mut slave, &mut mem, &mut res);
                super::say_load_refusals(&slave, &mut refusals);
                busy |= super::daq_turn(&mut slave, feed.as_mut(), &mut |p| link.send_dto(p));
                link.end_turn(busy, slave.daq_running());
            }
            if let Some(f) = feed.as_mut() {
                f.arm(false);
            }
            (slave, link.into_stats())
        })
        .map_err(|cause| XcpError::Spawn { transport, cause })
}
