//! The HIL loop: one thread, absolute deadlines. Each cycle: drain receive → sample-and-hold
//! the inputs → model step → encode → transmit, then account the timing. An overrun is
//! counted, flagged and skipped to the next future deadline, never burst to catch up; a run
//! of them (after a start-up grace period) drives the state machine to FAULT, as do receive
//! timeouts; both recover by themselves.

use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::Sender;
use serde::Serialize;

use super::clock::Clock;
use super::histogram::{Histogram, Summary};
pub use super::status::{Counters, CycleRecord, FaultReason, RUNTIME, State, runtime_names};
use crate::can::e2e::Verdict;
use crate::can::link::CanState;
use crate::can::map::{CanMap, RxOutcome};
use crate::can::{Bus, BusStats, Received, Sent};
use crate::model::Model;

/// What the outputs do while in FAULT.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputPolicy {
    /// Keep sending the last outputs from before the fault.
    Hold,
    /// Ramp the last outputs linearly to zero.
    Ramp,
}

/// How the loop runs: its period, when overruns fault, what it sends in FAULT. From the HIL
/// config's `[watchdog]` table ([`crate::config::hil::HilConfig::loop_settings`]).
#[derive(Debug, Clone, Copy)]
pub struct LoopSettings {
    /// The cycle \[ns\]: the model's step. Default 1 ms.
    pub period_ns: u64,
    /// Consecutive overruns that drive the state to FAULT.
    pub overrun_fault_after: u32,
    /// Start-up time during which overruns are counted but do not fault \[ns\].
    pub grace_ns: u64,
    /// On-time running that clears an overrun fault \[ns\].
    pub recover_ns: u64,
    /// What the loop sends while in FAULT. Default [`OutputPolicy::Hold`].
    pub policy: OutputPolicy,
    /// With [`OutputPolicy::Ramp`]: the ramp to zero \[ns\]. Default 200 ms.
    pub ramp_ns: u64,
    /// Most frames read in one cycle, so a flooded bus cannot starve the step.
    pub max_rx_per_cycle: usize,
    /// The received message (its index in the map) whose alive counter a sent signal
    /// echoes (`@echo.MESSAGE`): the loop times each of its frames from the kernel's receive
    /// timestamp to the end of the transmit that answers it ([`RunSummary::command_to_answer`]).
    /// `None`: nothing echoes a command, nothing is timed.
    pub answered_rx: Option<usize>,
}

impl Default for LoopSettings {
    fn default() -> Self {
        Self {
            period_ns: 1_000_000,
            overrun_fault_after: 10,
            grace_ns: 1_000_000_000,
            recover_ns: 500_000_000,
            policy: OutputPolicy::Hold,
            ramp_ns: 200_000_000,
            max_rx_per_cycle: 256,
            answered_rx: None,
        }
    }
}

/// How a run ended: state, counters, the bus, and the three timing histograms' summaries.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// The state at the end.
    pub state: State,
    /// Why the loop is in FAULT at the end (`-` when it is not), and why it last entered it.
    pub fault_reason: String,
    /// Why the loop last entered FAULT (`-` if it never did).
    pub last_fault_reason: String,
    /// The loop's counters.
    pub counters: Counters,
    /// The bus's counters.
    pub bus: BusStats,
    /// Wake-up latency: how late the thread woke after each deadline.
    pub wake_latency: Summary,
    /// Execution: from the wake-up to the last frame handed to the bus.
    pub execution: Summary,
    /// From the deadline to the last frame handed to the bus: wake latency plus execution,
    /// what the rig sees.
    pub wake_to_tx_done: Summary,
    /// The emulator's share of the rig's round trip: from the kernel's receive timestamp of
    /// an echoed command frame to the end of the transmit that answers it (the wait in the
    /// socket's queue, then the cycle); empty where nothing echoes a command. On the
    /// in-process bus, which stamps no frame, from the read instead.
    pub command_to_answer: Summary,
    /// The cycle \[µs\].
    pub period_us: f64,
    /// (message, frames the bus did not take), in send (arbitration) order.
    pub tx_drops: Vec<(String, u64)>,
}

/// Sees what the loop used and produced every cycle (the recorder of a run).
pub trait CycleObserver: Send {
    /// `t_ns`: the cycle's deadline since the loop started — skipped cycles show as gaps.
    fn on_cycle(&mut self, cycle: u64, t_ns: u64, inputs: &[f64], outputs: &[f64]);
    /// A tunable changed at the start of `cycle` (before its step): `index` into the model's
    /// tunables, its old and new value, who asked ([`super::requests::WHO`]).
    fn on_tune(&mut self, cycle: u64, index: usize, old: f64, new: f64, who: u8) {
        let _ = (cycle, index, old, new, who);
    }
    /// A rebuilt model (`model_<id>.toml`) replaced the running one at the start of `cycle`.
    fn on_swap(&mut self, cycle: u64, id: u32, who: u8) {
        let _ = (cycle, id, who);
    }
    /// A fault-injection command took effect at the start of `cycle`.
    fn on_fault(&mut self, cycle: u64, cmd: &super::fault::FaultCommand) {
        let _ = (cycle, cmd);
    }
}

/// The loop. Its state is its own: what a caller may read goes through methods, nothing is
/// written from outside between cycles.
///
/// The shipped set-up on the in-process bus with a mock clock: each [`Hil::cycle`] is one
/// 1 ms cycle in virtual time, so a test runs as fast as the machine allows.
///
/// ```
/// use leafhil::{can::sim, config, rt::MockClock, rt::hil::Hil, rt::status::State};
/// use std::path::Path;
///
/// let h = config::hil::load(Path::new("../../config/hil.toml")).unwrap();
/// let model = config::load(&h.model_path).unwrap().into_model();
/// let period = model.step_ns();
/// let map = h.emulator_map(model.as_ref(), period).unwrap();
/// let mut nodes = sim::bus(2, 64);
/// let clock = MockClock::new(1_000_000_000);
/// let mut hil = Hil::new(model, map, Box::new(nodes.pop().unwrap()), Box::new(clock),
/// h.loop_settings(period));
/// for _ in 0..10 {
///     hil.cycle();
/// }
/// // No rig has sent anything yet: the loop waits for it and says so on the bus.
/// assert_eq!(hil.state(), State::WaitRig);
/// assert!(hil.bus_stats().tx_frames > 0);
/// ```
pub struct Hil {
    model: Box<dyn Model>,
    map: CanMap,
    bus: Box<dyn Bus>,
    clock: Box<dyn Clock>,
    set: LoopSettings,
    inputs: Vec<f64>,
    outputs: Vec<f64>,
    sent: Vec<f64>,
    held: Vec<f64>,
    rt: Vec<f64>,
    state: State,
    fault_since_ns: u64,
    overrun_latched: bool,
    consecutive_overruns: u32,
    on_time_since_ns: u64,
    deadline: u64,
    start_ns: u64,
    cycle: u64,
    input_clamped: bool,
    model_fault: bool,
    output_invalid: bool,
    /// The bus failed in this cycle (a read or a send).
    bus_failed: bool,
    fault_reason: FaultReason,
    last_fault_reason: FaultReason,
    last_overrun: bool,
    counters: Counters,
    hist_latency: Histogram,
    hist_exec: Histogram,
    hist_w2tx: Histogram,
    hist_answer: Histogram,
    /// The echoed command read this cycle: its kernel receive timestamp (wall clock \[ns\]),
    /// or 0 where the bus stamps none.
    answered: Option<u64>,
    last_answer_ns: u64,
    last_latency_ns: u64,
    max_latency_ns: u64,
    last_exec_ns: u64,
    max_exec_ns: u64,
    jitter: Option<Sender<CycleRecord>>,
    observer: Option<Box<dyn CycleObserver>>,
    tap: Option<super::tap::TapWriter>,
    feed: Option<super::feed::FeedWriter>,
    tunes: Option<crossbeam_channel::Receiver<super::requests::TuneRequest>>,
    faults: Option<(
        super::fault::Faults,
        crossbeam_channel::Receiver<super::fault::FaultCommand>,
    )>,
    swaps: Option<(
        super::requests::SwapReceiver,
        super::requests::RetiredSender,
    )>,
    next_reopen_ns: u64,
    /// The CAN controller's state as the bus last reported it.
    controller: Option<CanState>,
}

impl Hil {
    /// The loop over `model`, `map` and `bus`, timed by `clock`; it starts in INIT and reaches RUN
    /// once every received message has been seen and none timed out.
    pub fn new(
        model: Box<dyn Model>,
        map: CanMap,
        bus: Box<dyn Bus>,
        clock: Box<dyn Clock>,
        set: LoopSettings,
    ) -> Self {
        let inputs = model.default_inputs();
        let n_out = model.outputs().len();
        let n_rt = RUNTIME.len() + 2 * map.rx_count();
        let start = clock.now_ns();
        Self {
            model,
            map,
            bus,
            clock,
            set,
            inputs,
            outputs: vec![0.0; n_out],
            sent: vec![0.0; n_out],
            held: vec![0.0; n_out],
            rt: vec![0.0; n_rt],
            state: State::Init,
            fault_since_ns: 0,
            overrun_latched: false,
            consecutive_overruns: 0,
            on_time_since_ns: start,
            deadline: start + set.period_ns,
            start_ns: start,
            cycle: 0,
            input_clamped: false,
            model_fault: false,
            output_invalid: false,
            bus_failed: false,
            fault_reason: FaultReason::None,
            last_fault_reason: FaultReason::None,
            last_overrun: false,
            counters: Counters::default(),
            hist_latency: Histogram::new(),
            hist_exec: Histogram::new(),
            hist_w2tx: Histogram::new(),
            hist_answer: Histogram::new(),
            answered: None,
            last_answer_ns: 0,
            last_latency_ns: 0,
            max_latency_ns: 0,
            last_exec_ns: 0,
            max_exec_ns: 0,
            jitter: None,
            observer: None,
            tap: None,
            feed: None,
            tunes: None,
            faults: None,
            swaps: None,
            next_reopen_ns: 0,
            controller: None,
        }
    }

    /// Hands every cycle's timing record to the jitter logger on `tx` (never waiting: a full
    /// channel counts a drop).
    pub fn with_jitter(mut self, tx: Sender<CycleRecord>) -> Self {
        self.jitter = Some(tx);
        self
    }

    /// Shows every cycle to `o` (the loop record).
    pub fn with_observer(mut self, o: Box<dyn CycleObserver>) -> Self {
        self.observer = Some(o);
        self
    }

    /// Publishes a snapshot into `t` every few cycles (the operator's console).
    pub fn with_tap(mut self, t: super::tap::TapWriter) -> Self {
        self.tap = Some(t);
        self
    }

    /// Writes every cycle's sample into `f` while its reader has armed it (XCP DAQ).
    pub fn with_feed(mut self, f: super::feed::FeedWriter) -> Self {
        self.feed = Some(f);
        self
    }

    /// Takes live-tuning changes from `rx`, applied at cycle boundaries.
    pub fn with_tunes(
        mut self,
        rx: crossbeam_channel::Receiver<super::requests::TuneRequest>,
    ) -> Self {
        self.tunes = Some(rx);
        self
    }

    /// Takes rebuilt models from `rx` at cycle boundaries and hands the replaced ones to
    /// `retired` (dropped there, not in the loop).
    pub fn with_swaps(
        mut self,
        rx: super::requests::SwapReceiver,
        retired: super::requests::RetiredSender,
    ) -> Self {
        self.swaps = Some((rx, retired));
        self
    }

    /// Takes fault-injection commands from `rx`, at cycle boundaries.
    pub fn with_faults(
        mut self,
        rx: crossbeam_channel::Receiver<super::fault::FaultCommand>,
    ) -> Self {
        self.set_faults(rx);
        self
    }

    /// As [`Self::with_faults`] on a built loop.
    pub fn set_faults(&mut self, rx: crossbeam_channel::Receiver<super::fault::FaultCommand>) {
        self.faults = Some((super::fault::Faults::new(self.map.tx_count()), rx));
    }

    /// A fault scenario's commands by cycle (needs [`Self::set_faults`] first; without it
    /// this sets up faults with a channel nobody sends on).
    pub fn set_fault_schedule(&mut self, s: Vec<(u64, super::fault::FaultCommand)>) {
        if self.faults.is_none() {
            let (_tx, rx) = super::fault::fault_channel();
            self.set_faults(rx);
        }
        if let Some((f, _)) = &mut self.faults {
            f.set_schedule(s);
        }
    }

    /// As [`Self::with_tunes`] on a built loop.
    pub fn set_tunes(&mut self, rx: crossbeam_channel::Receiver<super::requests::TuneRequest>) {
        self.tunes = Some(rx);
    }

    /// As [`Self::with_feed`] on a built loop.
    pub fn set_feed(&mut self, f: super::feed::FeedWriter) {
        self.feed = Some(f);
    }

    /// As [`Self::with_tap`] on a built loop.
    pub fn set_tap(&mut self, t: super::tap::TapWriter) {
        self.tap = Some(t);
    }

    /// Takes the observer back (to close a recorder).
    pub fn take_observer(&mut self) -> Option<Box<dyn CycleObserver>> {
        self.observer.take()
    }

    /// The loop's state.
    pub fn state(&self) -> State {
        self.state
    }
    /// The model it runs.
    pub fn model(&self) -> &dyn Model {
        self.model.as_ref()
    }
    /// Its CAN map.
    pub fn map(&self) -> &CanMap {
        &self.map
    }
    /// The loop's counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }
    /// The bus's counters.
    pub fn bus_stats(&self) -> BusStats {
        self.bus.stats()
    }
    /// The inputs the last cycle used (decoded from the rig's frames, held where none came).
    pub fn inputs(&self) -> &[f64] {
        &self.inputs
    }
    /// The outputs the model produced in the last cycle (before the FAULT policy: see
    /// [`Self::sent`]).
    pub fn outputs(&self) -> &[f64] {
        &self.outputs
    }
    /// What went on the bus (after the FAULT policy).
    pub fn sent(&self) -> &[f64] {
        &self.sent
    }

    fn drain(&mut self, now: u64) {
        self.input_clamped = false;
        // Every read counts against the budget, data or not: a flood of remote or error
        // frames costs at most `max_rx_per_cycle` reads, then the step runs.
        for _ in 0..self.set.max_rx_per_cycle {
            match self.bus.recv() {
                Ok(Some(Received::Other)) => {}
                Ok(Some(Received::Data(f))) => match self.map.on_frame(&f, now, &mut self.inputs) {
                    RxOutcome::Accepted { clamped, rx } => {
                        if self.set.answered_rx == Some(rx) {
                            self.answered = Some(f.timestamp_ns);
                        }
                        if clamped {
                            self.input_clamped = true;
                            self.counters.clamped_inputs += 1;
                        }
                    }
                    // The first frame of a sequence is not bad, only not yet trusted.
                    RxOutcome::Rejected {
                        verdict: Verdict::NoSequence,
                        ..
                    } => self.counters.unsequenced_frames += 1,
                    RxOutcome::Rejected { .. } => self.counters.bad_frames += 1,
                    RxOutcome::Unknown => self.counters.unknown_ids += 1,
                    RxOutcome::Foreign => {}
                },
                Ok(None) => break,
                Err(_) => {
                    // Interface down or bus-off: try to bring it back, never wait for it.
                    self.counters.bus_errors += 1;
                    self.bus_failed = true;
                    self.try_reopen(now);
                    break;
                }
            }
        }
        // As the reads above (error frames) and the link watcher left it.
        self.controller = self.bus.stats().controller;
    }

    /// Reopens the bus after an error, at most every 100 ms: opening a socket is a handful of
    /// syscalls, not something to repeat every cycle while a cable is unplugged.
    fn try_reopen(&mut self, now: u64) {
        if now >= self.next_reopen_ns {
            self.next_reopen_ns = now + 100_000_000;
            let _ = self.bus.reopen();
        }
    }

    fn update_state(&mut self, now: u64, timeouts: u32) {
        // The most direct cause first: a failed bus explains the timeouts that follow it.
        let reason = if self.faults.as_ref().is_some_and(|f| f.0.force_fault) {
            FaultReason::Injected
        } else if self.bus_failed {
            FaultReason::Bus
        } else if timeouts != 0 {
            FaultReason::RxTimeout
        } else if self.overrun_latched {
            FaultReason::Overrun
        } else {
            FaultReason::None
        };
        let next = match self.state {
            State::Init => State::WaitRig,
            State::WaitRig if self.map.never_seen() == 0 && timeouts == 0 => State::Run,
            State::WaitRig => State::WaitRig,
            State::Run if reason != FaultReason::None => State::Fault,
            State::Run => State::Run,
            State::Fault if reason == FaultReason::None => State::Run,
            State::Fault => State::Fault,
        };
        if next == State::Fault && self.state != State::Fault {
            self.fault_since_ns = now;
            self.counters.fault_entries += 1;
            self.last_fault_reason = reason;
        }
        self.fault_reason = if next == State::Fault {
            reason
        } else {
            FaultReason::None
        };
        self.state = next;
    }

    /// Why the loop is in FAULT now ([`FaultReason::None`] outside FAULT).
    pub fn fault_reason(&self) -> FaultReason {
        self.fault_reason
    }

    fn apply_policy(&mut self, now: u64) {
        if self.state == State::Fault {
            match self.set.policy {
                OutputPolicy::Hold => self.sent.copy_from_slice(&self.held),
                OutputPolicy::Ramp => {
                    let t = now.saturating_sub(self.fault_since_ns) as f64;
                    let k = (1.0 - t / self.set.ramp_ns.max(1) as f64).clamp(0.0, 1.0);
                    for (s, h) in self.sent.iter_mut().zip(&self.held) {
                        *s = h * k;
                    }
                }
            }
        } else {
            self.sent.copy_from_slice(&self.outputs);
            self.held.copy_from_slice(&self.outputs);
        }
    }

    fn fill_runtime(&mut self, timeouts: u32) {
        let us = |ns: u64| (ns as f64 / 1e3).round();
        let v = [
            self.state.code(),
            self.input_clamped as u8 as f64,
            self.model_fault as u8 as f64,
            self.last_overrun as u8 as f64,
            self.counters.overruns as f64,
            self.cycle as f64 % 65536.0,
            us(self.last_latency_ns),
            us(self.max_latency_ns),
            self.counters.bad_frames as f64,
            self.counters.unknown_ids as f64,
            us(self.last_exec_ns),
            us(self.max_exec_ns),
            self.output_invalid as u8 as f64,
            self.fault_reason.code(),
            self.controller.map_or(0, CanState::diag_code) as f64,
            us(self.last_answer_ns),
        ];
        self.rt[..v.len()].copy_from_slice(&v);
        let n_rx = self.map.rx_count();
        for i in 0..n_rx {
            self.rt[v.len() + i] = ((timeouts >> i) & 1) as f64;
            let echo = self.map.last_alive(i).unwrap_or(super::status::NO_ECHO);
            self.rt[v.len() + n_rx + i] = f64::from(echo);
        }
    }

    /// Takes the fault commands waiting (at most [`super::fault::MAX_ACTIVE`] a cycle), each
    /// an event for the observer, and sets what acts this cycle on the map.
    fn take_faults(&mut self) {
        let Some((f, rx)) = &mut self.faults else {
            return;
        };
        for _ in 0..super::fault::MAX_ACTIVE {
            let Some(cmd) = f.due(self.cycle).or_else(|| rx.try_recv().ok()) else {
                break;
            };
            if f.command(cmd, self.cycle)
                && let Some(o) = &mut self.observer
            {
                o.on_fault(self.cycle, &cmd);
            }
        }
        self.counters.faults_refused = f.refused;
        if f.update(self.cycle) {
            self.map.set_tx_faults(&f.tx);
        }
    }

    /// Takes a rebuilt model if one waits and it fits (the same ports in the same order, the
    /// same step): the old one goes out to be dropped elsewhere, an event for the observer.
    fn take_swap(&mut self) {
        let Some((rx, retired)) = &self.swaps else {
            return;
        };
        let Ok(s) = rx.try_recv() else { return };
        let fits = s.model.step_ns() == self.model.step_ns()
            && crate::model::same_ports(s.model.as_ref(), self.model.as_ref());
        if !fits {
            self.counters.swaps_refused += 1;
            let _ = retired.try_send(s.model);
            return;
        }
        let old = std::mem::replace(&mut self.model, s.model);
        self.counters.model_swaps += 1;
        if let Some(o) = &mut self.observer {
            o.on_swap(self.cycle, s.id, s.who);
        }
        // Full (nobody drains it): the old model is freed here, once, rather than kept.
        let _ = retired.try_send(old);
    }

    /// Applies the live-tuning changes waiting (at most [`super::requests::TUNES_PER_CYCLE`]),
    /// each an event for the observer.
    fn take_tunes(&mut self) {
        let Some(rx) = &self.tunes else { return };
        for _ in 0..super::requests::TUNES_PER_CYCLE {
            let Ok(r) = rx.try_recv() else { break };
            match self.model.set_tunable(r.index, r.value) {
                Ok(old) => {
                    self.counters.tunes_applied += 1;
                    if let Some(o) = &mut self.observer {
                        o.on_tune(self.cycle, r.index, old, r.value, r.who);
                    }
                }
                Err(_) => self.counters.tunes_refused += 1,
            }
        }
    }

    /// One cycle: sleep to the deadline, then the work. Returns its record.
    pub fn cycle(&mut self) -> CycleRecord {
        let deadline = self.deadline;
        self.clock.sleep_until(deadline);
        let wake = self.clock.now_ns();
        let latency = wake.saturating_sub(deadline);
        self.drain(wake);
        let timeouts = self.map.timeouts(wake);
        self.take_faults();
        // Sees this cycle's reads and the previous cycle's sends, then starts afresh.
        self.update_state(wake, timeouts);
        self.bus_failed = false;
        self.take_swap();
        self.take_tunes();
        self.step_model();
        self.apply_policy(wake);
        self.output_invalid = self.sent.iter().any(|v| !v.is_finite());
        if self.output_invalid {
            self.counters.invalid_outputs += 1;
        }
        self.fill_runtime(timeouts);
        self.notify(deadline);
        let tx0 = self.clock.now_ns();
        self.transmit(wake);
        let end = self.clock.now_ns();
        let exec = end.saturating_sub(wake);
        self.time_answer(exec);
        let next = deadline + self.set.period_ns;
        // Ending exactly on the next deadline is too late for it: that is an overrun.
        let overrun = end >= next;
        self.account(
            wake,
            latency,
            exec,
            end.saturating_sub(tx0),
            end.saturating_sub(deadline),
            overrun,
        );
        self.publish_tap(deadline, latency, exec);
        // Skipped cycles are not made up.
        self.deadline = super::clock::next_deadline(deadline, end, self.set.period_ns);
        let rec = CycleRecord {
            cycle: self.cycle,
            deadline_ns: deadline - self.start_ns,
            latency_ns: latency,
            exec_ns: exec,
            tx_ns: end.saturating_sub(tx0),
            overrun,
            state: self.state,
            timeouts,
            fault_reason: self.fault_reason,
            controller: self.controller,
        };
        if let Some(j) = &self.jitter
            && j.try_send(rec).is_err()
        {
            self.counters.jitter_drops += 1;
        }
        self.cycle += 1;
        self.counters.cycles += 1;
        rec
    }

    /// The model's step on this cycle's inputs, with any injected execution time after it.
    fn step_model(&mut self) {
        let st = self.model.step(&self.inputs, &mut self.outputs);
        if let Some(extra) = self
            .faults
            .as_ref()
            .map(|f| f.0.add_exec_ns)
            .filter(|n| *n > 0)
        {
            // Injected execution time: the cycle ends that much later, as a slow step would.
            self.clock.sleep_until(self.clock.now_ns() + extra);
        }
        self.model_fault = !st.ok();
        if self.model_fault {
            self.counters.model_faults += 1;
        }
    }

    /// Hands the cycle (its deadline `deadline`) to the observer and the DAQ feed.
    fn notify(&mut self, deadline: u64) {
        if let Some(o) = &mut self.observer {
            o.on_cycle(
                self.cycle,
                deadline - self.start_ns,
                &self.inputs,
                &self.outputs,
            );
        }
        if let Some(f) = &mut self.feed {
            f.push(
                self.cycle,
                deadline - self.start_ns,
                &self.inputs,
                &self.outputs,
                &self.rt,
            );
            self.counters.feed_drops = f.dropped;
        }
    }

    /// Sends what is due; a bus error is seen by the state machine at the next cycle, and the
    /// bus reopened (woken at `wake`).
    fn transmit(&mut self, wake: u64) {
        let bus = &mut self.bus;
        let mut bus_err = 0;
        let clamped = self
            .map
            .transmit_due(self.cycle, &self.sent, &self.rt, |f| match bus.send(f) {
                Ok(s) => s,
                Err(_) => {
                    bus_err += 1;
                    Sent::Dropped
                }
            });
        if bus_err > 0 {
            // Seen by the state machine at the next cycle (these frames are out, or not).
            self.counters.bus_errors += bus_err;
            self.bus_failed = true;
            self.try_reopen(wake);
        }
        if clamped {
            self.counters.clamped_outputs += 1;
        }
    }

    /// Publishes the cycle to the operator's tap, when one is due.
    fn publish_tap(&mut self, deadline: u64, latency: u64, exec: u64) {
        if let Some(t) = self.tap.as_mut().filter(|t| t.due(self.cycle)) {
            let (hist, bus) = (&self.hist_latency, self.bus.stats());
            t.publish(|s| {
                s.cycle = self.cycle;
                s.t_ns = deadline - self.start_ns;
                s.state = self.state;
                s.fault_reason = self.fault_reason;
                s.latency_ns = latency;
                s.exec_ns = exec;
                s.counters = self.counters;
                s.bus = bus;
                super::tap::copy_into(&mut s.inputs, &self.inputs);
                super::tap::copy_into(&mut s.outputs, &self.outputs);
                super::tap::copy_into(&mut s.runtime, &self.rt);
                s.latency_over = hist.copy_head(&mut s.latency_hist);
            });
        }
    }

    /// The echoed command read this cycle, answered now: its age since the kernel stamped
    /// it (the wall clock read once, only then), else the cycle's `exec` since the read.
    fn time_answer(&mut self, exec: u64) {
        let Some(stamp) = self.answered.take() else {
            return;
        };
        let age = if stamp != 0 {
            super::clock::wall_clock_ns().saturating_sub(stamp)
        } else {
            exec
        };
        self.hist_answer.record(age);
        self.last_answer_ns = age;
    }

    fn account(&mut self, wake: u64, latency: u64, exec: u64, _tx: u64, w2tx: u64, overrun: bool) {
        self.hist_latency.record(latency);
        self.hist_exec.record(exec);
        self.hist_w2tx.record(w2tx);
        self.last_latency_ns = latency;
        self.max_latency_ns = self.max_latency_ns.max(latency);
        self.last_exec_ns = exec;
        self.max_exec_ns = self.max_exec_ns.max(exec);
        self.last_overrun = overrun;
        if overrun {
            self.counters.overruns += 1;
            self.consecutive_overruns += 1;
            self.counters.max_consecutive_overruns = self
                .counters
                .max_consecutive_overruns
                .max(self.consecutive_overruns);
            self.on_time_since_ns = u64::MAX;
            let past_grace = wake.saturating_sub(self.start_ns) >= self.set.grace_ns;
            if past_grace && self.consecutive_overruns >= self.set.overrun_fault_after {
                self.overrun_latched = true;
            }
        } else {
            self.consecutive_overruns = 0;
            if self.on_time_since_ns == u64::MAX {
                self.on_time_since_ns = wake;
            }
            if self.overrun_latched
                && wake.saturating_sub(self.on_time_since_ns) >= self.set.recover_ns
            {
                self.overrun_latched = false;
            }
        }
    }

    /// Runs until `stop` is set or `duration_ns` of the loop's clock have passed since it was
    /// built (cycles skipped by overruns count as time, not as cycles), then sends a last
    /// round of frames (the state among them) and returns the summary.
    pub fn run(&mut self, stop: &AtomicBool, duration_ns: Option<u64>) -> RunSummary {
        let end = duration_ns.map(|d| self.start_ns.saturating_add(d));
        while !stop.load(Ordering::Relaxed) && end.is_none_or(|e| self.deadline <= e) {
            self.cycle();
        }
        self.final_frames();
        self.summary()
    }

    /// Every sent message once, whatever its period.
    pub(crate) fn final_frames(&mut self) {
        self.fill_runtime(self.map.timeouts(self.clock.now_ns()));
        let bus = &mut self.bus;
        self.map.transmit_due(0, &self.sent, &self.rt, |f| {
            bus.send(f).unwrap_or(Sent::Dropped)
        });
    }

    /// How the run stands: state, counters, the bus, the timing summaries.
    pub fn summary(&self) -> RunSummary {
        let names = self.map.rx_names();
        let timeouts = self.map.timeouts(self.clock.now_ns());
        RunSummary {
            state: self.state,
            fault_reason: self.fault_reason.describe(timeouts, names),
            last_fault_reason: self.last_fault_reason.describe(timeouts, names),
            counters: self.counters,
            bus: self.bus.stats(),
            wake_latency: self.hist_latency.summary(),
            execution: self.hist_exec.summary(),
            wake_to_tx_done: self.hist_w2tx.summary(),
            command_to_answer: self.hist_answer.summary(),
            period_us: self.set.period_ns as f64 / 1e3,
            tx_drops: self.map.tx_drops(),
        }
    }

    /// The timing histograms by name: `wake_latency`, `execution`, `wake_to_tx_done`,
    /// `command_to_answer`.
    pub fn histograms(&self) -> [(&'static str, &Histogram); 4] {
        [
            ("wake_latency", &self.hist_latency),
            ("execution", &self.hist_exec),
            ("wake_to_tx_done", &self.hist_w2tx),
            ("command_to_answer", &self.hist_answer),
        ]
    }
}
