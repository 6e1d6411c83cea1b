//! The rig player: every tick it writes the stimulus into the rig's command ports, sends the
//! frames due, and reads back what the emulator sent. The stimulus is indexed by loop tick,
//! never paced by sleeps between frames.

use super::record::Side;
use crate::can::map::CanMap;
use crate::can::{Bus, Sent};

/// A stimulus: the command port values at tick `k` (ports named like the model's inputs).
pub trait Stimulus: Send {
    /// Writes the commands for tick `k` into `cmd`; `false` once the stimulus has ended.
    fn at(&mut self, k: u64, cmd: &mut [f64]) -> bool;
}

/// A vertical sine, for a quick live rig: z = A·sin(2π f t) on every vertical displacement
/// port (one spring's `z.z_mm`, every axle end of a truck), everything else at defaults.
pub struct Sine {
    pub ports: Vec<usize>,
    pub amplitude: f64,
    pub frequency_hz: f64,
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

pub struct RigPlayer {
    pub recorder: Option<super::record::RigRecorder>,
    /// Seconds per tick, for the record's timestamps.
    pub dt: f64,
    pub map: CanMap,
    pub bus: Box<dyn Bus>,
    /// Command ports (the model's input names), preset to the model's defaults.
    pub cmd: Vec<f64>,
    /// Feedback ports (the model's output names).
    pub fb: Vec<f64>,
    pub tick: u64,
    pub frames_in: u64,
    /// Frames the bus refused (counted, not recorded).
    pub unsent: u64,
    /// Bus errors seen (a read or send failed); each drives a reopen, at most every 100 ms.
    pub bus_errors: u64,
    next_reopen_ns: u64,
}

impl RigPlayer {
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
        }
    }

    /// One rig tick at time `now_ns`: stimulus → frames out, frames in → feedback.
    pub fn tick(&mut self, stim: &mut dyn Stimulus, now_ns: u64) -> bool {
        let more = stim.at(self.tick, &mut self.cmd);
        let bus = &mut self.bus;
        let t = self.tick as f64 * self.dt;
        let rec = &mut self.recorder;
        let unsent = &mut self.unsent;
        let mut failed = false;
        self.map.transmit_due(self.tick, &self.cmd, &[], |f| {
            // Only a frame the bus took is on the record: the log must not list frames that
            // never went out (a full queue, a failed bus).
            match bus.send(f) {
                Ok(Sent::Queued) => {
                    if let Some(r) = rec.as_mut() {
                        r.frame(t, f, Side::Rig);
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
        if failed {
            self.bus_failed(now_ns);
        }
        self.drain(now_ns);
        if let Some(r) = self.recorder.as_mut() {
            r.tick(t, &self.cmd, &self.fb);
        }
        self.tick += 1;
        more
    }

    pub fn drain(&mut self, now_ns: u64) {
        let t = self.tick as f64 * self.dt;
        loop {
            match self.bus.try_recv() {
                Ok(Some(f)) => {
                    self.frames_in += 1;
                    if let Some(r) = self.recorder.as_mut() {
                        r.frame(t, &f, Side::Emulator);
                    }
                    self.map.on_frame(&f, now_ns, &mut self.fb);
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
