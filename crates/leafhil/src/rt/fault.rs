//! Fault injection: what the operator's console may do to the emulator so that the rig
//! controller's own safety logic can be proven — drop, delay, freeze, corrupt or stick a sent
//! message, stop sending, add execution time, force FAULT.
//!
//! Owns the requests and the set of active faults with their windows. The loop takes requests
//! at a cycle boundary (a bounded channel it only `try_recv`s), keeps at most [`MAX_ACTIVE`]
//! in a fixed array, and turns them into per-message [`TxFault`]s for the map and two flags of
//! its own. No allocation, no lock; the model never sees a fault, so a record of a faulted run
//! still verifies (the faults are events in it, for the reader).

use crate::can::map::{MAX_DELAY, TxFault};

/// Faults active at once at most.
pub const MAX_ACTIVE: usize = 16;

/// What to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// Do not send the message.
    Drop,
    /// Send each frame this many of the message's periods late (1…[`MAX_DELAY`]).
    Delay(u16),
    /// Keep the message's alive counter where it is.
    FreezeAlive,
    /// Send the message's CRC wrong.
    CorruptCrc,
    /// Send signal (index in the message) at a fixed physical value.
    Stick {
        /// The signal's index in the message's bound signals.
        signal: usize,
        /// The physical value it is stuck at.
        value: f64,
    },
    /// Send nothing at all.
    StopTx,
    /// Make every cycle this many µs longer (to provoke overruns).
    AddExecUs(u32),
    /// Hold the state machine in FAULT (reason "injected").
    ForceFault,
}

/// The kinds' names, by [`FaultKind::code`]: what the API, the scenario file and the record
/// use.
pub const KIND_NAMES: [&str; 8] = [
    "drop",
    "delay",
    "freeze_alive",
    "corrupt_crc",
    "stick",
    "stop_tx",
    "add_exec",
    "force_fault",
];

impl FaultKind {
    /// The kind's index in [`KIND_NAMES`].
    pub fn code(&self) -> usize {
        match self {
            FaultKind::Drop => 0,
            FaultKind::Delay(_) => 1,
            FaultKind::FreezeAlive => 2,
            FaultKind::CorruptCrc => 3,
            FaultKind::Stick { .. } => 4,
            FaultKind::StopTx => 5,
            FaultKind::AddExecUs(_) => 6,
            FaultKind::ForceFault => 7,
        }
    }

    /// The name the API, the scenario file and the record use.
    pub fn name(&self) -> &'static str {
        KIND_NAMES[self.code()]
    }

    /// The number the record keeps beside the name (cycles, µs, the stuck value).
    pub fn value(&self) -> f64 {
        match *self {
            FaultKind::Delay(n) => f64::from(n),
            FaultKind::AddExecUs(us) => f64::from(us),
            FaultKind::Stick { value, .. } => value,
            _ => 0.0,
        }
    }

    /// Whether it acts on one message (then the request names it).
    pub fn per_message(&self) -> bool {
        matches!(
            self,
            FaultKind::Drop
                | FaultKind::Delay(_)
                | FaultKind::FreezeAlive
                | FaultKind::CorruptCrc
                | FaultKind::Stick { .. }
        )
    }
}

/// One fault for the loop: on sent message `tx` (send order) where it acts on one, for
/// `cycles` cycles (`None`: until cleared).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultRequest {
    /// What the fault does.
    pub kind: FaultKind,
    /// The sent message it acts on (index in send order); ignored by the faults of the whole
    /// loop ([`FaultKind::StopTx`], [`FaultKind::AddExecUs`]).
    pub tx: usize,
    /// For how many cycles; `None`: until cleared.
    pub cycles: Option<u64>,
    /// Who asked: [`super::requests::WHO`] index.
    pub who: u8,
}

/// A command for the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultCommand {
    /// Start a fault.
    Inject(FaultRequest),
    /// End every active fault.
    ClearAll,
}

/// The hand-over into the loop (bounded; the loop only `try_recv`s).
pub fn fault_channel() -> (
    crossbeam_channel::Sender<FaultCommand>,
    crossbeam_channel::Receiver<FaultCommand>,
) {
    crossbeam_channel::bounded(64)
}

#[derive(Debug, Clone, Copy)]
struct Active {
    req: FaultRequest,
    /// First cycle it no longer acts.
    until: u64,
}

/// The active faults, as the loop keeps them.
#[derive(Debug, Clone)]
pub struct Faults {
    active: [Option<Active>; MAX_ACTIVE],
    /// A scenario's commands by cycle, in order (allocated before the loop starts), and the
    /// next one due.
    schedule: Vec<(u64, FaultCommand)>,
    next: usize,
    /// Per sent message, what the map applies (allocated once, at the map's size).
    pub tx: Vec<TxFault>,
    /// The loop enters FAULT while this is set (a forced-fault request).
    pub force_fault: bool,
    /// Extra busy time added to every cycle \[ns\] (an [`FaultKind::AddExecUs`] fault).
    pub add_exec_ns: u64,
    /// Requests refused (the set full, a message that does not exist).
    pub refused: u64,
    /// No fault acted at the last update (and the flags above are all clear).
    idle: bool,
}

impl Faults {
    /// No fault active, for a map that sends `tx_count` messages.
    pub fn new(tx_count: usize) -> Self {
        Self {
            active: [None; MAX_ACTIVE],
            schedule: Vec::new(),
            next: 0,
            tx: vec![TxFault::default(); tx_count],
            force_fault: false,
            add_exec_ns: 0,
            refused: 0,
            idle: true,
        }
    }

    /// Sets a scenario: commands by cycle, sorted.
    pub(crate) fn set_schedule(&mut self, mut s: Vec<(u64, FaultCommand)>) {
        s.sort_by_key(|(c, _)| *c);
        self.schedule = s;
        self.next = 0;
    }

    /// The scenario's next command if it is due at `cycle`.
    pub fn due(&mut self, cycle: u64) -> Option<FaultCommand> {
        let (c, cmd) = *self.schedule.get(self.next)?;
        (c <= cycle).then(|| {
            self.next += 1;
            cmd
        })
    }

    /// Takes a command at `cycle`; `true` if it was taken (an event for the record).
    pub fn command(&mut self, cmd: FaultCommand, cycle: u64) -> bool {
        match cmd {
            FaultCommand::ClearAll => {
                self.active = [None; MAX_ACTIVE];
                true
            }
            FaultCommand::Inject(req) => {
                let bad_target = req.kind.per_message() && req.tx >= self.tx.len();
                let bad_delay =
                    matches!(req.kind, FaultKind::Delay(n) if n == 0 || usize::from(n) > MAX_DELAY);
                let slot = self.active.iter().position(Option::is_none);
                match slot {
                    Some(i) if !bad_target && !bad_delay => {
                        self.active[i] = Some(Active {
                            req,
                            until: req.cycles.map_or(u64::MAX, |c| cycle.saturating_add(c)),
                        });
                        true
                    }
                    _ => {
                        self.refused += 1;
                        false
                    }
                }
            }
        }
    }

    /// Ends what expired before `cycle` and recomputes what acts now; `false` when nothing
    /// acted before or acts now (the flags were and stay clear: nothing to hand on).
    pub fn update(&mut self, cycle: u64) -> bool {
        for a in self.active.iter_mut() {
            if a.is_some_and(|a| cycle >= a.until) {
                *a = None;
            }
        }
        if self.idle && !self.any() {
            return false;
        }
        self.idle = !self.any();
        for t in self.tx.iter_mut() {
            *t = TxFault::default();
        }
        self.force_fault = false;
        self.add_exec_ns = 0;
        for a in self.active.iter().flatten() {
            let r = a.req;
            match r.kind {
                FaultKind::StopTx => self.tx.iter_mut().for_each(|t| t.drop = true),
                FaultKind::ForceFault => self.force_fault = true,
                FaultKind::AddExecUs(us) => self.add_exec_ns += u64::from(us) * 1000,
                _ => {
                    let Some(t) = self.tx.get_mut(r.tx) else {
                        continue;
                    };
                    match r.kind {
                        FaultKind::Drop => t.drop = true,
                        FaultKind::Delay(n) => t.delay = t.delay.max(n),
                        FaultKind::FreezeAlive => t.freeze_alive = true,
                        FaultKind::CorruptCrc => t.corrupt_crc = true,
                        FaultKind::Stick { signal, value } => t.stick = Some((signal, value)),
                        _ => {}
                    }
                }
            }
        }
        true
    }

    /// Whether any fault acts.
    pub fn any(&self) -> bool {
        self.active.iter().any(Option::is_some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(kind: FaultKind, tx: usize, cycles: Option<u64>) -> FaultCommand {
        FaultCommand::Inject(FaultRequest {
            kind,
            tx,
            cycles,
            who: 0,
        })
    }

    #[test]
    fn windows_open_and_close_and_bad_requests_are_refused() {
        let mut f = Faults::new(3);
        assert!(f.command(req(FaultKind::Drop, 1, Some(10)), 100));
        assert!(f.command(req(FaultKind::AddExecUs(300), 0, None), 100));
        f.update(100);
        assert!(f.tx[1].drop && !f.tx[0].drop);
        assert_eq!(f.add_exec_ns, 300_000);
        f.update(110);
        assert!(!f.tx[1].drop, "the window ended");
        assert!(f.any());
        assert!(
            !f.command(req(FaultKind::Drop, 3, None), 111),
            "no such message"
        );
        assert!(!f.command(req(FaultKind::Delay(0), 0, None), 111));
        assert!(!f.command(req(FaultKind::Delay(65), 0, None), 111));
        assert_eq!(f.refused, 3);
        assert!(f.command(FaultCommand::ClearAll, 112));
        f.update(112);
        assert!(!f.any() && f.add_exec_ns == 0);
        for _ in 0..MAX_ACTIVE {
            assert!(f.command(req(FaultKind::StopTx, 0, None), 113));
        }
        assert!(
            !f.command(req(FaultKind::StopTx, 0, None), 113),
            "the set is full"
        );
        f.update(113);
        assert!(f.tx.iter().all(|t| t.drop));
    }
}
