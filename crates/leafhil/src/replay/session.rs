//! Replay sessions: the whole stack in one process on the in-process bus (rig player →
//! frames → emulator loop → frames → rig player, in lock-step on a mock clock, so a case runs
//! as fast as the machine allows and replays byte for byte), or the rig alone in real time
//! against an emulator elsewhere on a kernel CAN interface.

use std::path::Path;

use serde::Serialize;
use thiserror::Error;

use super::record::{self, RecordError, RigRecorder};
use super::rig::{RigPlayer, Stimulus};
use crate::can::Bus;
use crate::config::hil::{HilConfig, HilError};
use crate::model::Model;
use crate::rt::hil::Hil;
use crate::rt::status::State;
use crate::rt::{Clock, MockClock, MonotonicClock};

/// Why a replay could not run (a case that ran and failed is a [`CaseStats::failure`], not an
/// error).
#[derive(Debug, Error)]
pub enum ReplayError {
    /// The HIL config does not bind.
    #[error(transparent)]
    Hil(#[from] HilError),
    /// A record could not be written or verified.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A model or load-case file is refused.
    #[error(transparent)]
    Config(#[from] Box<crate::config::ConfigError>),
}

/// The round trip the rig saw, from sending a command to receiving the force that answered
/// it (see [`crate::replay::rig::RoundTrip`]).
#[derive(Debug, Clone, Copy, Serialize, Default, PartialEq)]
pub struct RoundTripStats {
    /// Commands answered and timed.
    pub count: u64,
    /// Median \[µs\].
    pub p50_us: f64,
    /// 99th percentile \[µs\].
    pub p99_us: f64,
    /// Longest \[µs\].
    pub max_us: f64,
    /// Answers whose command's send time was not known.
    pub unmatched: u64,
}

impl RoundTripStats {
    /// The figures of `rt`, if it timed anything.
    pub fn of(rt: &crate::replay::rig::RoundTrip) -> Option<Self> {
        let s = rt.hist.summary();
        (s.count > 0).then_some(Self {
            count: s.count,
            p50_us: s.p50_us,
            p99_us: s.p99_us,
            max_us: s.max_us,
            unmatched: rt.unmatched,
        })
    }
}

/// What a case did, for the summary table and the report.
#[derive(Debug, Clone, Serialize, Default)]
pub struct CaseStats {
    /// The case's name (`K1`, a trace's file name).
    pub name: String,
    /// Loop ticks played.
    pub ticks: u64,
    /// Smallest vertical force `z.fz_n` \[N\].
    pub fz_min_n: f64,
    /// Largest vertical force `z.fz_n` \[N\].
    pub fz_max_n: f64,
    /// Largest |longitudinal seat force| `seat.fx_n` \[N\].
    pub seat_fx_absmax_n: f64,
    /// Smallest axle wind-up angle \[mrad\].
    pub windup_min_mrad: f64,
    /// Largest axle wind-up angle \[mrad\].
    pub windup_max_mrad: f64,
    /// Smallest lateral displacement `y.y_mm` \[mm\].
    pub y_min_mm: f64,
    /// Largest lateral displacement `y.y_mm` \[mm\].
    pub y_max_mm: f64,
    /// Largest |lateral force| `y.fy_n` \[N\].
    pub fy_absmax_n: f64,
    /// Largest S-bump contact force, either half \[N\].
    pub sbump_max_n: f64,
    /// Least-squares dFz/dz over the case [N/mm].
    pub vertical_rate_n_per_mm: f64,
    /// ∮ Fz dz over the case \[J\]: the energy the friction took.
    pub hysteresis_j: f64,
    /// Where the spring columns come from: "" for a spring, a part's prefix (`front.left`)
    /// for an assembly's first spring.
    pub spring: String,
    /// Range of every equalizer bending angle of a bogie \[mrad\] (±∞ without one).
    pub equalizer_min_mrad: f64,
    /// See `equalizer_min_mrad`.
    pub equalizer_max_mrad: f64,
    /// The emulator's state at the end (`RUN`, `FAULT` …; `remote` for a rig against an
    /// emulator elsewhere).
    pub final_state: String,
    /// Received frames the emulator rejected (E2E).
    pub bad_frames: u64,
    /// Emulator cycles that overran.
    pub overruns: u64,
    /// Model steps that failed.
    pub model_faults: u64,
    /// Received values outside their DBC range (clamped before the model saw them).
    pub clamped_inputs: u64,
    /// Cycles in which a sent value had to be clamped to its signal's range.
    pub clamped_outputs: u64,
    /// Frames the rig received from the emulator.
    pub rig_frames_in: u64,
    /// The round trip the rig saw, from a command to the force that answered it (`None`
    /// where no sent signal echoes a command's alive counter).
    pub round_trip: Option<RoundTripStats>,
    /// What the loop did where the rig closed it through a plant (`None`: a played case).
    pub closed_loop: Option<leafhil_model::closed_loop::LoopEnergy>,
    /// Whether the loop record verified (`None`: not recorded).
    pub verified: Option<bool>,
    /// Stopped by SIGINT/SIGTERM before its last tick.
    pub stopped: bool,
}

impl CaseStats {
    /// Why this case must fail the replay, if it must: a sim case that did not end in RUN, a
    /// model that faulted, a record that did not verify, a stopped case.
    pub fn failure(&self) -> Option<String> {
        let mut why = Vec::new();
        if self.final_state != State::Run.name() && self.final_state != "remote" {
            why.push(format!("final state {}", self.final_state));
        }
        if self.model_faults > 0 {
            why.push(format!("{} model faults", self.model_faults));
        }
        if self.verified == Some(false) {
            why.push("record not bit-identical".into());
        }
        if self.stopped {
            why.push("stopped before its end".into());
        }
        (!why.is_empty()).then(|| format!("{}: {}", self.name, why.join(", ")))
    }
}

impl CaseStats {
    /// The figures every summary shows, formatted alike: duration \[s\], Fz min and max \[N\],
    /// max |Fx| \[N\], wind-up range \[mrad\], lateral range \[mm\], rate [N/mm], ∮Fz dz \[J\],
    /// S-bump max \[N\].
    pub fn cells(&self) -> [String; 10] {
        // A figure the model has no port for reads "-", never inf or NaN.
        let f = |v: f64, digits: usize| {
            if v.is_finite() {
                format!("{v:.digits$}")
            } else {
                "-".to_string()
            }
        };
        [
            format!("{:.2}", self.ticks as f64 * 1e-3),
            f(self.fz_min_n, 0),
            f(self.fz_max_n, 0),
            f(self.seat_fx_absmax_n, 0),
            f(self.windup_max_mrad - self.windup_min_mrad, 2),
            f(self.y_max_mm - self.y_min_mm, 2),
            f(self.vertical_rate_n_per_mm, 1),
            f(self.hysteresis_j, 1),
            f(self.sbump_max_n, 0),
            if self.equalizer_min_mrad.is_finite() {
                format!(
                    "{:.1}…{:.1}",
                    self.equalizer_min_mrad, self.equalizer_max_mrad
                )
            } else {
                "-".to_string()
            },
        ]
    }
}

/// Running statistics over named ports.
pub struct Tracker {
    idx: [Option<usize>; 8],
    equalizers: Vec<usize>,
    first: bool,
    prev: (f64, f64),
    sums: [f64; 5],
    /// What it has gathered so far.
    pub s: CaseStats,
}

const TRACKED: [&str; 8] = [
    "z.fz_n",
    "z.z_mm",
    "seat.fx_n",
    "windup.angle_mrad",
    "y.y_mm",
    "y.fy_n",
    "front.sbump_n",
    "rear.sbump_n",
];

impl Tracker {
    /// A tracker of the case `name` over a model with `outputs` (port names).
    pub fn new(name: &str, outputs: &[&str]) -> Self {
        // A spring's own ports, or the first part of an assembly that has them (its ports
        // are `prefix.z.fz_n`).
        let prefix = outputs
            .iter()
            .find_map(|o| o.strip_suffix(TRACKED[0]))
            .filter(|p| p.is_empty() || p.ends_with('.'))
            .unwrap_or("");
        let mut idx = [None; 8];
        for (i, t) in TRACKED.iter().enumerate() {
            idx[i] = outputs.iter().position(|o| *o == format!("{prefix}{t}"));
        }
        let equalizers = (0..outputs.len())
            .filter(|&i| outputs[i].ends_with("equalizer_angle_mrad"))
            .collect();
        let s = CaseStats {
            name: name.into(),
            spring: prefix.trim_end_matches('.').to_string(),
            equalizer_min_mrad: f64::INFINITY,
            equalizer_max_mrad: f64::NEG_INFINITY,
            fz_min_n: f64::INFINITY,
            fz_max_n: f64::NEG_INFINITY,
            windup_min_mrad: f64::INFINITY,
            windup_max_mrad: f64::NEG_INFINITY,
            y_min_mm: f64::INFINITY,
            y_max_mm: f64::NEG_INFINITY,
            ..CaseStats::default()
        };
        Self {
            idx,
            equalizers,
            first: true,
            prev: (0.0, 0.0),
            sums: [0.0; 5],
            s,
        }
    }

    /// Takes one tick's outputs.
    pub fn update(&mut self, o: &[f64]) {
        let g = |i: usize| {
            self.idx[i]
                .and_then(|k| o.get(k).copied())
                .filter(|v| !v.is_nan())
        };
        self.s.ticks += 1;
        if let (Some(f), Some(z)) = (g(0), g(1)) {
            self.s.fz_min_n = self.s.fz_min_n.min(f);
            self.s.fz_max_n = self.s.fz_max_n.max(f);
            if !self.first {
                self.s.hysteresis_j += 0.5 * (f + self.prev.0) * (z - self.prev.1) * 1e-3;
            }
            self.first = false;
            self.prev = (f, z);
            for (s, v) in self.sums.iter_mut().zip([1.0, z, f, z * z, z * f]) {
                *s += v;
            }
        }
        if let Some(v) = g(2) {
            self.s.seat_fx_absmax_n = self.s.seat_fx_absmax_n.max(v.abs());
        }
        if let Some(v) = g(3) {
            self.s.windup_min_mrad = self.s.windup_min_mrad.min(v);
            self.s.windup_max_mrad = self.s.windup_max_mrad.max(v);
        }
        if let Some(v) = g(4) {
            self.s.y_min_mm = self.s.y_min_mm.min(v);
            self.s.y_max_mm = self.s.y_max_mm.max(v);
        }
        if let Some(v) = g(5) {
            self.s.fy_absmax_n = self.s.fy_absmax_n.max(v.abs());
        }
        for k in [6, 7] {
            if let Some(v) = g(k) {
                self.s.sbump_max_n = self.s.sbump_max_n.max(v);
            }
        }
        for &i in &self.equalizers {
            if let Some(v) = o.get(i).copied().filter(|v| !v.is_nan()) {
                self.s.equalizer_min_mrad = self.s.equalizer_min_mrad.min(v);
                self.s.equalizer_max_mrad = self.s.equalizer_max_mrad.max(v);
            }
        }
    }

    /// The statistics, with the vertical rate fitted and the hysteresis loop's area.
    pub fn finish(mut self) -> CaseStats {
        let [n, sz, sf, szz, szf] = self.sums;
        let den = n * szz - sz * sz;
        self.s.vertical_rate_n_per_mm = if den.abs() > 1e-9 * n * n {
            (n * szf - sz * sf) / den
        } else {
            f64::NAN
        };
        self.s.hysteresis_j = self.s.hysteresis_j.abs();
        self.s
    }
}

/// One case to play: its name, its stimulus and length, and where to record it.
pub struct Case<'a> {
    /// The case's name.
    pub name: &'a str,
    /// What the rig commands, tick by tick.
    pub stim: &'a mut dyn Stimulus,
    /// Ticks to play.
    pub ticks: u64,
    /// Where to record it, if anywhere.
    pub record: Option<RecordTo<'a>>,
}

/// Where a case is recorded, and how its `bus.log` is stamped.
#[derive(Debug, Clone, Copy)]
pub struct RecordTo<'a> {
    /// The record's folder.
    pub dir: &'a Path,
    /// The interface name `bus.log` carries (`canplayer -I` plays onto it).
    pub log_iface: &'a str,
    /// Wall-clock time of tick 0 [ns since the Unix epoch], for `bus.log` timestamps.
    pub epoch_ns: u64,
}

impl<'a> RecordTo<'a> {
    /// A record in `dir` whose log names `vcan0` and starts now.
    pub fn new(dir: &'a Path) -> Self {
        Self {
            dir,
            log_iface: "vcan0",
            epoch_ns: wall_clock_ns(),
        }
    }
}

pub use crate::rt::clock::wall_clock_ns;

/// The rig's player on `bus`, with its record in `record` if given.
fn rig_player(
    cfg: &HilConfig,
    model: &dyn Model,
    bus: Box<dyn Bus>,
    record: Option<RecordTo>,
) -> Result<RigPlayer, ReplayError> {
    let mut rig = RigPlayer::for_hil(cfg, model, bus)?;
    if let Some(r) = record {
        rig.recorder = Some(RigRecorder::create(
            r.dir,
            r.log_iface,
            r.epoch_ns,
            &port_units(model.inputs()),
            &port_units(model.outputs()),
        )?);
    }
    Ok(rig)
}

fn port_units(p: &[crate::model::Port]) -> Vec<(&str, &str)> {
    crate::can::map::PortTable::of(p).names
}

/// Runs a stimulus through the whole stack on the in-process bus. `model_text` is the model
/// config (copied into the record). With `record`, writes the loop record, the rig record, and
/// verifies the loop record afterwards.
pub fn run_sim(
    cfg: &HilConfig,
    model: Box<dyn Model>,
    model_text: &str,
    case: Case,
    on_tick: impl FnMut(u64, &[f64]),
) -> Result<CaseStats, ReplayError> {
    let never = std::sync::atomic::AtomicBool::new(false);
    run_sim_until(cfg, model, model_text, case, &never, on_tick)
}

/// [`run_sim`] that stops at the next tick once `stop` is set (SIGINT, SIGTERM): a long case
/// in virtual time is interruptible too. A stopped case's record is finalised and verified
/// over the cycles it ran; its stats say `stopped`.
pub fn run_sim_until(
    cfg: &HilConfig,
    model: Box<dyn Model>,
    model_text: &str,
    case: Case,
    stop: &std::sync::atomic::AtomicBool,
    mut on_tick: impl FnMut(u64, &[f64]),
) -> Result<CaseStats, ReplayError> {
    let Case {
        name,
        stim,
        ticks,
        record,
    } = case;
    let period = model.step_ns();
    let emu_map = cfg.emulator_map(model.as_ref(), period)?;
    let outs: Vec<String> = model.output_names().into_iter().map(String::from).collect();
    let [emu_node, rig_node]: [crate::can::sim::SimNode; 2] =
        match crate::can::sim::bus(2, 4096).try_into() {
            Ok(n) => n,
            Err(_) => unreachable!("sim::bus(2, _) makes two nodes"),
        };
    let mut rig = rig_player(cfg, model.as_ref(), Box::new(rig_node), record)?;
    let loop_rec = match record {
        // Virtual time: the loop waits for the writer, so no row is ever dropped.
        Some(r) => Some(record::start_loop(
            r.dir,
            model_text,
            model.as_ref(),
            record::Delivery::Block,
        )?),
        None => None,
    };
    let clock = MockClock::new(1_000_000_000);
    let mut hil = Hil::new(
        model,
        emu_map,
        Box::new(emu_node),
        Box::new(clock.clone()),
        cfg.loop_settings(period),
    );
    let mut writer = None;
    if let Some((rec, w)) = loop_rec {
        hil = hil.with_observer(Box::new(rec));
        writer = Some(w);
    }
    let out_refs: Vec<&str> = outs.iter().map(String::as_str).collect();
    let mut tr = Tracker::new(name, &out_refs);
    let mut ran = 0;
    for k in 0..ticks {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        ran += 1;
        rig.tick(stim, clock.now_ns());
        hil.cycle();
        rig.drain(clock.now_ns());
        tr.update(hil.outputs());
        on_tick(k, hil.outputs());
    }
    hil.final_frames();
    rig.drain(clock.now_ns());
    let mut s = tr.finish();
    let c = hil.counters();
    s.final_state = hil.state().name().to_string();
    s.bad_frames = c.bad_frames;
    s.overruns = c.overruns;
    s.model_faults = c.model_faults;
    s.clamped_inputs = c.clamped_inputs;
    s.clamped_outputs = c.clamped_outputs;
    s.stopped = ran < ticks;
    s.rig_frames_in = rig.frames_in;
    s.round_trip = rig.round_trip.as_ref().and_then(RoundTripStats::of);
    s.closed_loop = stim.closed_loop();
    drop(hil.take_observer());
    if let Some(r) = rig.recorder.take() {
        r.finish()?;
    }
    if let (Some(w), Some(r)) = (writer, record) {
        w.finish()?;
        if ran > 0 {
            let v = record::verify(r.dir)?;
            s.verified = Some(v.first_mismatch.is_none() && v.cycles == ran);
        }
    }
    Ok(s)
}

pub use crate::rt::clock::next_deadline;

/// Plays the rig in real time (1 tick per model step on the monotonic clock) against an
/// emulator elsewhere on `bus`. Statistics come from the decoded feedback.
pub fn run_rig_realtime(
    cfg: &HilConfig,
    model: &dyn Model,
    case: Case,
    bus: Box<dyn Bus>,
    stop: &std::sync::atomic::AtomicBool,
    mut on_tick: impl FnMut(u64, &RigPlayer),
) -> Result<CaseStats, ReplayError> {
    let Case {
        name,
        stim,
        ticks,
        record,
    } = case;
    let period = model.step_ns();
    let mut rig = rig_player(cfg, model, bus, record)?;
    let outs = model.output_names();
    let mut tr = Tracker::new(name, &outs);
    let clock = MonotonicClock;
    let mut s_stopped = false;
    let mut next = clock.now_ns() + period;
    for k in 0..ticks {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            s_stopped = true;
            break;
        }
        clock.sleep_until(next);
        next = next_deadline(next, clock.now_ns(), period);
        rig.tick(stim, clock.now_ns());
        tr.update(&rig.fb);
        on_tick(k, &rig);
    }
    let mut s = tr.finish();
    s.rig_frames_in = rig.frames_in;
    s.round_trip = rig.round_trip.as_ref().and_then(RoundTripStats::of);
    s.closed_loop = stim.closed_loop();
    s.final_state = "remote".into();
    s.stopped = s_stopped;
    if let Some(r) = rig.recorder.take() {
        r.finish()?;
    }
    Ok(s)
}

/// `name`, or `name_2`, `name_3` … if an earlier case took it: two traces with one file name
/// (from different folders) get their own record folders and table rows.
pub fn unique_name(used: &mut Vec<String>, name: &str) -> String {
    let mut n = name.to_string();
    let mut k = 2;
    while used.contains(&n) {
        n = format!("{name}_{k}");
        k += 1;
    }
    used.push(n.clone());
    n
}
