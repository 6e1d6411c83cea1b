//! The rig player: every tick it writes the stimulus into the rig's command ports, sends the
//! frames due, and reads back what the emulator sent. The stimulus is indexed by loop tick,
//! never paced by sleeps between frames.

use super::record::Side;
use crate::can::Frame;
use crate::can::map::{CanMap, RxOutcome};
use crate::can::{Bus, Sent};
use crate::config::hil::{HilConfig, HilError};
use crate::model::Model;
use crate::rt::status::{FaultReason, State};

/// A stimulus: the command port values at tick `k` (ports named like the model's inputs).
pub trait Stimulus: Send {
    /// Writes the commands for tick `k` into `cmd`; `false` once the stimulus has ended.
    fn at(&mut self, k: u64, cmd: &mut [f64]) -> bool;

    /// The emulator's answers as the rig last decoded them (feedback ports, NaN until a
    /// frame came), just before [`Self::at`]: a stimulus that closes the loop reads them; a
    /// played trace ignores them.
    fn feedback(&mut self, _fb: &[f64]) {}

    /// What the closed loop did, for a stimulus that closes one (see
    /// [`super::plant::PlantRig`]).
    fn closed_loop(&self) -> Option<leafhil_model::closed_loop::LoopEnergy> {
        None
    }
}

/// A vertical sine, for a quick live rig: z = A·sin(2π f t) on every vertical displacement
/// port (one spring's `z.z_mm`, every axle end of a truck), everything else at defaults.
pub struct Sine {
    /// The input ports it drives (see [`Sine::vertical_ports`]).
    pub ports: Vec<usize>,
    /// Amplitude \[mm\].
    pub amplitude: f64,
    /// Frequency \[Hz\].
    pub frequency_hz: f64,
    /// A tick \[s\].
    pub dt: f64,
}

impl Sine {
    /// The vertical displacement ports of a model: inputs named `…z_mm` (`z.z_mm`,
    /// `front.left.z.z_mm`, `rear.axle2.left.z_mm`).
    pub fn vertical_ports(inputs: &[crate::model::Port]) -> Vec<usize> {
        inputs
            .iter()
            .enumerate()
            .filter(|(_, p)| p.name.ends_with("z_mm"))
            .map(|(i, _)| i)
            .collect()
    }
}

impl Stimulus for Sine {
    fn at(&mut self, k: u64, cmd: &mut [f64]) -> bool {
        let t = k as f64 * self.dt;
        let z = self.amplitude * libm::sin(2.0 * std::f64::consts::PI * self.frequency_hz * t);
        for &p in &self.ports {
            cmd[p] = z;
        }
        true
    }
}

/// The rig controller's side of a session, in software: it sends the rig's command frames
/// from a [`Stimulus`] tick by tick, reads the emulator's frames back into feedback ports, and
/// checks them as a rig's safety logic would ([`Watch`]). `replay`, `run --rig` and the tests
/// all drive the emulator through it.
pub struct RigPlayer {
    /// The rig's record, if the session keeps one.
    pub recorder: Option<super::record::RigRecorder>,
    /// Seconds per tick, for the record's timestamps.
    pub dt: f64,
    /// The rig's side of the HIL config's map (it sends what the emulator receives).
    pub map: CanMap,
    /// The rig's bus node.
    pub bus: Box<dyn Bus>,
    /// Command ports (the model's input names), preset to the model's defaults.
    pub cmd: Vec<f64>,
    /// Feedback ports (the model's output names).
    pub fb: Vec<f64>,
    /// The next tick.
    pub tick: u64,
    /// Frames received from the emulator.
    pub frames_in: u64,
    /// Frames the bus refused (counted, not recorded).
    pub unsent: u64,
    /// Bus errors seen (a read or send failed); each drives a reopen, at most every 100 ms.
    pub bus_errors: u64,
    next_reopen_ns: u64,
    /// What the rig checks of the emulator's frames (see [`Watch`]).
    pub watch: Watch,
    /// The round trip from a command to the force that answers it, where the emulator
    /// echoes the command's alive counter (see [`RoundTrip`]).
    pub round_trip: Option<RoundTrip>,
}

/// The delay the rig sees: from sending a command frame to receiving the first frame that
/// echoes its alive counter (the emulator's `@echo.MESSAGE`), the force computed from it.
/// Timed by the kernel's receive timestamp against the wall clock at the send where the bus
/// gives timestamps (SocketCAN), else by the player's own clock (virtual time on the
/// in-process bus, where it is a whole number of ticks).
pub struct RoundTrip {
    /// The command: its (ID, extended) and (message, alive signal) in the map's DBC.
    cmd: ((u32, bool), (usize, usize)),
    /// The answer: likewise, its echo signal.
    echo: ((u32, bool), (usize, usize)),
    /// Per alive counter value the send time of its command (player's clock, wall clock
    /// \[ns\]), until its answer comes.
    sent: [Option<(u64, u64)>; 16],
    /// The last echo taken: later frames with the same echo answer the same command.
    last_echo: Option<u64>,
    /// Round trips \[ns\].
    pub hist: crate::rt::histogram::Histogram,
    /// Answers whose command's send time was not known (its counter reused, or sent before
    /// the player started timing).
    pub unmatched: u64,
}

impl RoundTrip {
    /// The round trip of `map`'s messages named by `signals` (see
    /// [`HilConfig::echo_signals`]); `None` where the DBC lacks one.
    pub fn new(map: &CanMap, signals: &(String, String, String, String)) -> Option<Self> {
        let (cmd, alive, ans, echo) = signals;
        let find = |m: &str, sg: &str| {
            let (mi, msg) = map
                .db
                .messages
                .iter()
                .enumerate()
                .find(|(_, x)| x.name == m)?;
            let si = msg.signals.iter().position(|x| x.name == sg)?;
            Some(((msg.id, msg.extended), (mi, si)))
        };
        Some(Self {
            cmd: find(cmd, alive)?,
            echo: find(ans, echo)?,
            sent: [None; 16],
            last_echo: None,
            hist: crate::rt::histogram::Histogram::new(),
            unmatched: 0,
        })
    }

    fn raw(map: &CanMap, (mi, si): (usize, usize), f: &Frame) -> u64 {
        map.db.messages[mi].signals[si].get_raw(f.data())
    }

    /// A frame the rig sent at `now_ns` (its clock): a command's send time is kept.
    fn on_sent(&mut self, map: &CanMap, f: &Frame, now_ns: u64) {
        if (f.raw_id(), f.is_extended()) != self.cmd.0 {
            return;
        }
        let c = Self::raw(map, self.cmd.1, f);
        let wall = crate::rt::clock::wall_clock_ns();
        if let Some(slot) = usize::try_from(c).ok().and_then(|c| self.sent.get_mut(c)) {
            *slot = Some((now_ns, wall));
        }
    }

    /// A frame the rig received at `now_ns` (its clock): the first answer to a command is
    /// timed.
    fn on_received(&mut self, map: &CanMap, f: &Frame, now_ns: u64) {
        if (f.raw_id(), f.is_extended()) != self.echo.0 {
            return;
        }
        let e = Self::raw(map, self.echo.1, f);
        if e == u64::from(crate::rt::status::NO_ECHO) || self.last_echo == Some(e) {
            return;
        }
        self.last_echo = Some(e);
        let Some((t, wall)) = usize::try_from(e)
            .ok()
            .and_then(|i| self.sent.get_mut(i))
            .and_then(Option::take)
        else {
            self.unmatched += 1;
            return;
        };
        let ns = if f.timestamp_ns != 0 {
            f.timestamp_ns.saturating_sub(wall)
        } else {
            now_ns.saturating_sub(t)
        };
        self.hist.record(ns);
    }
}

/// What a rig controller's safety logic checks of the emulator's frames, per message: missing
/// frames (more than [`MISSING_PERIODS`] periods since the last), bad CRCs, repeated or
/// out-of-sequence alive counters, a signal that stopped moving after it moved
/// ([`FLAT_FRAMES`] frames of one raw value); and of the emulator's state message its STATE,
/// FAULT_REASON and OVERRUNS. Each finding keeps the tick it was first seen at.
#[derive(Debug, Clone, Default)]
pub struct Watch {
    /// One per received message, in the map's order.
    pub messages: Vec<MessageWatch>,
    /// The emulator's state (0…3), fault reason and overrun count as last decoded, with the
    /// signals they come from: (message, signal) in the rig map's database.
    pub state: Option<u64>,
    /// The emulator's fault reason code as last decoded.
    pub fault_reason: Option<u64>,
    /// The emulator's overrun count as last decoded.
    pub overruns: Option<u64>,
    state_signals: [Option<(usize, usize)>; 3],
    /// First tick the emulator reported FAULT.
    pub fault_at: Option<u64>,
    /// First tick its overrun count grew.
    pub overruns_grew_at: Option<u64>,
}

/// Periods without a frame that make a message "missing".
pub const MISSING_PERIODS: u64 = 3;
/// Frames of one raw value that make a signal that moved before "flat".
pub const FLAT_FRAMES: u32 = 50;

/// What the rig found of one received message; each `…_at` is the first tick it was seen.
#[derive(Debug, Clone, Default)]
pub struct MessageWatch {
    /// DBC message name.
    pub name: String,
    /// Its period \[ticks\].
    pub period: u64,
    /// Tick of the last frame (accepted or rejected).
    pub last_seen: Option<u64>,
    /// First tick it was more than [`MISSING_PERIODS`] periods late.
    pub missing_at: Option<u64>,
    /// Frames with a wrong CRC.
    pub bad_crc: u64,
    /// First tick of a wrong CRC.
    pub bad_crc_at: Option<u64>,
    /// Frames whose alive counter repeated or jumped.
    pub bad_counter: u64,
    /// First tick of a bad alive counter.
    pub bad_counter_at: Option<u64>,
    /// Per signal of the message: last raw value, frames it held, whether it ever moved.
    signals: Vec<(u64, u32, bool)>,
    /// The message's signal names, in DBC order (named here so a finding never allocates
    /// on the rig's tick).
    signal_names: Vec<String>,
    /// First tick a signal that moved went flat, and the signal's index.
    flat_at: Option<(u64, usize)>,
}

impl MessageWatch {
    /// The first tick a signal that had moved held one raw value for [`FLAT_FRAMES`]
    /// frames, and the signal's name.
    pub fn flat(&self) -> Option<(u64, &str)> {
        let (t, k) = self.flat_at?;
        Some((t, self.signal_names.get(k).map_or("?", String::as_str)))
    }
}

impl Watch {
    /// Watches the received messages of `map` at their periods (`dt` seconds a tick), and
    /// the emulator's state from the signals named in `state` (`@state`, `@fault_reason`,
    /// `@overruns` as the HIL config binds them: (message, signal) names).
    pub fn new(map: &CanMap, dt: f64, state: [Option<(String, String)>; 3]) -> Self {
        let messages = map
            .rx_table()
            .into_iter()
            .map(|(name, period_ms, _)| {
                let signal_names: Vec<String> = map
                    .db
                    .messages
                    .iter()
                    .find(|m| m.name == name)
                    .map_or(Vec::new(), |m| {
                        m.signals.iter().map(|s| s.name.clone()).collect()
                    });
                MessageWatch {
                    name,
                    period: crate::num::saturating_u64((period_ms * 1e-3 / dt).round()).max(1),
                    signals: vec![(0, 0, false); signal_names.len()],
                    signal_names,
                    ..MessageWatch::default()
                }
            })
            .collect();
        let find = |ms: &Option<(String, String)>| {
            let (m, sg) = ms.as_ref()?;
            let (mi, msg) = map
                .db
                .messages
                .iter()
                .enumerate()
                .find(|(_, x)| &x.name == m)?;
            Some((mi, msg.signals.iter().position(|x| &x.name == sg)?))
        };
        Watch {
            messages,
            state_signals: [find(&state[0]), find(&state[1]), find(&state[2])],
            ..Watch::default()
        }
    }

    fn frame(&mut self, map: &CanMap, f: &Frame, outcome: RxOutcome, tick: u64) {
        let (rx, ok, verdict) = match outcome {
            RxOutcome::Accepted { rx, .. } => (rx, true, None),
            RxOutcome::Rejected { rx, verdict } => (rx, false, Some(verdict)),
            RxOutcome::Unknown | RxOutcome::Foreign => return,
        };
        let Some(w) = self.messages.get_mut(rx) else {
            return;
        };
        w.last_seen = Some(tick);
        use crate::can::e2e::Verdict::*;
        match verdict {
            Some(BadCrc) => {
                w.bad_crc += 1;
                w.bad_crc_at.get_or_insert(tick);
            }
            Some(Repeated | WrongSequence | BadCounter) => {
                w.bad_counter += 1;
                w.bad_counter_at.get_or_insert(tick);
            }
            _ => {}
        }
        let Some((mi, m)) = map.db.by_id(f.raw_id(), f.is_extended()) else {
            return;
        };
        if ok {
            for (k, s) in m.signals.iter().enumerate() {
                let raw = s.get_raw(f.data());
                if let Some(slot) = w.signals.get_mut(k) {
                    if slot.0 == raw {
                        slot.1 = slot.1.saturating_add(1);
                        if slot.2 && slot.1 == FLAT_FRAMES && w.flat_at.is_none() {
                            w.flat_at = Some((tick, k));
                        }
                    } else {
                        // Moving after a first value; E2E signals move every frame.
                        slot.2 = slot.1 > 0 || slot.2;
                        *slot = (raw, 1, slot.2);
                    }
                }
            }
        }
        for (i, sig) in self.state_signals.iter().enumerate() {
            let Some((smi, si)) = *sig else { continue };
            if smi != mi {
                continue;
            }
            let v = m.signals[si].get_raw(f.data());
            match i {
                0 => {
                    self.state = Some(v);
                    if State::from_code(v) == Some(State::Fault) {
                        self.fault_at.get_or_insert(tick);
                    }
                }
                1 => self.fault_reason = Some(v),
                _ => {
                    if self.overruns.is_some_and(|o| v > o) {
                        self.overruns_grew_at.get_or_insert(tick);
                    }
                    self.overruns = Some(v);
                }
            }
        }
    }

    fn tick(&mut self, tick: u64) {
        for w in &mut self.messages {
            if let Some(last) = w.last_seen
                && tick > last + MISSING_PERIODS * w.period
            {
                w.missing_at.get_or_insert(tick);
            }
        }
    }

    /// The emulator's state as its frames last reported it (`None`: not seen, or a code no
    /// state has).
    pub fn state(&self) -> Option<State> {
        self.state.and_then(State::from_code)
    }

    /// Why the emulator last said it is in FAULT (`None`: not seen, or an unknown code).
    pub fn fault_reason(&self) -> Option<FaultReason> {
        self.fault_reason.and_then(FaultReason::from_code)
    }

    /// Forgets the findings (not what it learnt of the signals): a new episode starts.
    pub fn clear_findings(&mut self) {
        for w in &mut self.messages {
            (w.missing_at, w.bad_crc_at, w.bad_counter_at, w.flat_at) = (None, None, None, None);
            (w.bad_crc, w.bad_counter) = (0, 0);
        }
        (self.fault_at, self.overruns_grew_at) = (None, None);
    }

    /// Every finding, for a person: `TRUCK_FORCE: bad CRC from tick 1201 (3 frames)`.
    pub fn findings(&self) -> Vec<String> {
        let mut out = Vec::new();
        for w in &self.messages {
            if let Some(t) = w.missing_at {
                out.push(format!("{}: missing from tick {t}", w.name));
            }
            if let Some(t) = w.bad_crc_at {
                out.push(format!(
                    "{}: bad CRC from tick {t} ({} frames)",
                    w.name, w.bad_crc
                ));
            }
            if let Some(t) = w.bad_counter_at {
                out.push(format!(
                    "{}: alive counter stale or out of sequence from tick {t} ({} frames)",
                    w.name, w.bad_counter
                ));
            }
            if let Some((t, s)) = w.flat() {
                out.push(format!("{}: {s} flat from tick {t}", w.name));
            }
        }
        if let Some(t) = self.fault_at {
            out.push(format!(
                "emulator in FAULT from tick {t} (reason: {})",
                self.fault_reason()
                    .map_or("unknown code", FaultReason::label)
            ));
        }
        if let Some(t) = self.overruns_grew_at {
            out.push(format!("emulator overruns rising from tick {t}"));
        }
        out
    }
}

impl RigPlayer {
    /// A player on `map` and `bus` whose commands start at `defaults`, with `n_fb` feedback
    /// ports (unread: NaN); no record, no watch (see [`Self::for_hil`]).
    pub fn new(map: CanMap, bus: Box<dyn Bus>, defaults: Vec<f64>, n_fb: usize) -> Self {
        Self {
            recorder: None,
            dt: 1e-3,
            map,
            bus,
            cmd: defaults,
            fb: vec![f64::NAN; n_fb],
            tick: 0,
            frames_in: 0,
            unsent: 0,
            bus_errors: 0,
            next_reopen_ns: 0,
            watch: Watch::default(),
            round_trip: None,
        }
    }

    /// The player of a HIL config's rig side on `bus`: the config's map mirrored
    /// ([`HilConfig::rig_map`]), the model's input defaults as the first commands, one tick a
    /// model step, and the watch on the emulator's messages and state signals.
    pub fn for_hil(
        cfg: &HilConfig,
        model: &dyn Model,
        bus: Box<dyn Bus>,
    ) -> Result<Self, HilError> {
        let period = model.step_ns();
        let mut rig = Self::new(
            cfg.rig_map(model, period)?,
            bus,
            model.default_inputs(),
            model.outputs().len(),
        );
        rig.dt = period as f64 * 1e-9;
        rig.watch = Watch::new(&rig.map, rig.dt, cfg.state_signals());
        rig.round_trip = cfg
            .echo_signals()
            .and_then(|s| RoundTrip::new(&rig.map, &s));
        Ok(rig)
    }

    /// One rig tick at time `now_ns`: the frames that came since the last tick → feedback,
    /// stimulus → frames out. Reading first, as a rig controller's cycle does: an answer that
    /// arrived between two ticks is in the feedback the next one acts on, not a tick later.
    pub fn tick(&mut self, stim: &mut dyn Stimulus, now_ns: u64) -> bool {
        self.drain(now_ns);
        stim.feedback(&self.fb);
        let more = stim.at(self.tick, &mut self.cmd);
        self.send_due(now_ns);
        self.end_tick();
        more
    }

    /// The frames due this tick from the commands in [`Self::cmd`]; a frame the bus refuses
    /// is counted in [`Self::unsent`], a failed bus drives a reopen.
    pub fn send_due(&mut self, now_ns: u64) {
        let bus = &mut self.bus;
        let t = self.tick as f64 * self.dt;
        let rec = &mut self.recorder;
        let unsent = &mut self.unsent;
        let mut failed = false;
        let mut sent_cmds = [None; 4];
        self.map.transmit_due(self.tick, &self.cmd, &[], |f| {
            // Only a frame the bus took is on the record: the log must not list frames that
            // never went out (a full queue, a failed bus).
            match bus.send(f) {
                Ok(Sent::Queued) => {
                    if let Some(r) = rec.as_mut() {
                        r.frame(t, f, Side::Rig);
                    }
                    if let Some(slot) = sent_cmds.iter_mut().find(|s| s.is_none()) {
                        *slot = Some(*f);
                    }
                    Sent::Queued
                }
                Ok(Sent::Dropped) => {
                    *unsent += 1;
                    Sent::Dropped
                }
                Err(_) => {
                    *unsent += 1;
                    failed = true;
                    Sent::Dropped
                }
            }
        });
        if let Some(rt) = self.round_trip.as_mut() {
            for f in sent_cmds.iter().flatten() {
                rt.on_sent(&self.map, f, now_ns);
            }
        }
        if failed {
            self.bus_failed(now_ns);
        }
    }

    /// Closes the tick: the watch's missing-frame check, the record's row, the next tick.
    pub fn end_tick(&mut self) {
        self.watch.tick(self.tick);
        if let Some(r) = self.recorder.as_mut() {
            r.tick(self.tick as f64 * self.dt, &self.cmd, &self.fb);
        }
        self.tick += 1;
    }

    /// Every frame the emulator sent since the last call: decoded into [`Self::fb`], checked
    /// by the watch, recorded.
    pub fn drain(&mut self, now_ns: u64) {
        let t = self.tick as f64 * self.dt;
        loop {
            match self.bus.try_recv() {
                Ok(Some(f)) => {
                    self.frames_in += 1;
                    if let Some(r) = self.recorder.as_mut() {
                        r.frame(t, &f, Side::Emulator);
                    }
                    let outcome = self.map.on_frame(&f, now_ns, &mut self.fb);
                    self.watch.frame(&self.map, &f, outcome, self.tick);
                    if let Some(rt) = self.round_trip.as_mut() {
                        rt.on_received(&self.map, &f, now_ns);
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.bus_failed(now_ns);
                    break;
                }
            }
        }
    }

    /// The rig's bus failed: count it and bring it back, as the emulator does — at most every
    /// 100 ms, never waiting.
    fn bus_failed(&mut self, now_ns: u64) {
        self.bus_errors += 1;
        if now_ns >= self.next_reopen_ns {
            self.next_reopen_ns = now_ns + 100_000_000;
            let _ = self.bus.reopen();
        }
    }
}
