//! Load cases (seed 001 Table 1, K1–K8, or a user's own): channels as time functions built from
//! segments — hold, ramp, sine — on the rig's command ports, with the axis modes they need.
//! Evaluated per tick, so a case is exact at any cycle and costs nothing to seek.

use std::path::Path;

use serde::Deserialize;

use super::rig::Stimulus;
use crate::config::{ConfigError, Source, locate};
use crate::model::AxisMode;

/// The longest load case or trace leafhil plays \[s\]: a day.
pub(crate) const MAX_DURATION_S: f64 = 86_400.0;
/// The largest magnitude a load-case value may have (in its port's unit).
pub(crate) const MAX_VALUE: f64 = 1e9;

/// A load case file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct LoadCaseFile {
    /// Short name (`K1`). Required.
    pub name: String,
    /// What the case does, for reports.
    #[serde(default)]
    pub description: String,
    /// Axis modes the case needs: axis name (`z`, `brake`, `y`, …) → mode.
    #[serde(default)]
    pub modes: std::collections::BTreeMap<String, AxisMode>,
    /// The command channels.
    #[serde(default, rename = "channel")]
    pub channels: Vec<ChannelFile>,
}

/// One `[[channel]]` of a load-case file: a command port and its time function.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ChannelFile {
    /// Command port (a model input, for example `z.z_mm`). Required.
    pub port: String,
    /// Segments in order; each starts where the previous ended.
    pub segments: Vec<Segment>,
}

/// One piece of a channel's time function. Values are in the port's unit.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub(crate) enum Segment {
    /// Constant `value` (default: where the channel is) for `duration_s`.
    Hold {
        /// How long \[s\].
        duration_s: f64,
        /// The value; default: where the channel is.
        value: Option<f64>,
    },
    /// Linear from where the channel is (or `from`) to `to` over `duration_s`.
    Ramp {
        /// How long \[s\].
        duration_s: f64,
        /// The value at the end.
        to: f64,
        /// The value at the start; default: where the channel is.
        from: Option<f64>,
    },
    /// `offset + amplitude·sin(2π f t + phase)` (t from the segment start) for `duration_s`;
    /// `offset` defaults to where the channel is.
    Sine {
        /// How long \[s\].
        duration_s: f64,
        /// Amplitude, in the port's unit.
        amplitude: f64,
        /// Frequency \[Hz\].
        frequency_hz: f64,
        /// The mean; default: where the channel is.
        offset: Option<f64>,
        /// Phase at the segment's start \[°\]. Default 0.
        #[serde(default)]
        phase_deg: f64,
    },
}

#[derive(Debug, Clone)]
struct Piece {
    t0: f64,
    t1: f64,
    seg: Segment,
    start: f64,
}

#[derive(Debug, Clone)]
struct Channel {
    port: usize,
    pieces: Vec<Piece>,
}

/// A load case bound to a model's input ports.
#[derive(Debug, Clone)]
pub struct LoadCase {
    /// The case's name (`K1`).
    pub name: String,
    /// What it loads, in words (the paper's Table 1 row).
    pub description: String,
    /// Its length \[s\].
    pub duration_s: f64,
    channels: Vec<Channel>,
    modes: Vec<(usize, f64)>,
    dt: f64,
    ticks: u64,
}

/// A segment's value `tau` seconds after its start, from `start` where it began; at and past
/// its end a ramp is exactly at `to`.
fn value_at(seg: &Segment, start: f64, tau: f64) -> f64 {
    match *seg {
        Segment::Hold { value, .. } => value.unwrap_or(start),
        Segment::Ramp {
            duration_s,
            to,
            from,
        } => {
            if tau >= duration_s {
                return to;
            }
            let a = from.unwrap_or(start);
            a + (to - a) * (tau / duration_s).clamp(0.0, 1.0)
        }
        Segment::Sine {
            amplitude,
            frequency_hz,
            offset,
            phase_deg,
            ..
        } => {
            offset.unwrap_or(start)
                + amplitude
                    * libm::sin(
                        2.0 * std::f64::consts::PI * frequency_hz * tau
                            + phase_deg * (std::f64::consts::PI / 180.0),
                    )
        }
    }
}

fn seg_duration(seg: &Segment) -> f64 {
    match *seg {
        Segment::Hold { duration_s, .. }
        | Segment::Ramp { duration_s, .. }
        | Segment::Sine { duration_s, .. } => duration_s,
    }
}

fn end_value(seg: &Segment, start: f64) -> f64 {
    value_at(seg, start, seg_duration(seg))
}

fn value(p: &Piece, t: f64) -> f64 {
    value_at(&p.seg, p.start, t - p.t0)
}

impl LoadCase {
    /// Loads a case and binds it to `ports`: the model's input ports in order, each with the
    /// value it holds before the case moves it.
    pub fn load(path: &Path, ports: &[(&str, f64)], dt: f64) -> Result<Self, ConfigError> {
        let text = crate::config::read_text(path)?;
        Self::parse(path, &text, ports, dt)
    }

    /// A load case from the text of its file (`path` names it in errors), bound to the
    /// model's `(port, default)` inputs at a tick of `dt` \[s\].
    pub fn parse(
        path: &Path,
        text: &str,
        ports: &[(&str, f64)],
        dt: f64,
    ) -> Result<Self, ConfigError> {
        let inputs: Vec<&str> = ports.iter().map(|p| p.0).collect();
        let f: LoadCaseFile = crate::config::from_toml(path, text)?;
        let src = crate::config::source(path, text);
        let mut modes = Vec::new();
        for (axis, m) in &f.modes {
            let port = format!("{axis}.mode");
            let i = inputs.iter().position(|p| *p == port).ok_or_else(|| {
                err_at(
                    &src,
                    &format!("modes.{axis}"),
                    axis,
                    format!("the model has no axis `{axis}` (no port {port})"),
                )
            })?;
            modes.push((i, m.code()));
        }
        let mut channels = Vec::new();
        let mut duration: f64 = 0.0;
        for (ci, c) in f.channels.iter().enumerate() {
            let key = format!("channel[{ci}].port");
            let port = inputs.iter().position(|p| *p == c.port).ok_or_else(|| {
                err_at(
                    &src,
                    &key,
                    &c.port,
                    format!(
                        "not a command port of the model (one of: {})",
                        inputs.join(", ")
                    ),
                )
            })?;
            let (pieces, t) = pieces(&src, ci, c, ports[port].1, dt)?;
            duration = duration.max(t);
            channels.push(Channel { port, pieces });
        }
        if channels.is_empty() {
            return Err(err_at(
                &src,
                "channel",
                "[]",
                "a load case needs at least one channel",
            ));
        }
        let ticks = crate::num::ticks(duration, dt);
        Ok(Self {
            name: f.name,
            description: f.description,
            duration_s: duration,
            channels,
            modes,
            dt,
            ticks,
        })
    }

    /// Its length in loop ticks.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Value of channel `c` at time `t` (held at its last value past its end).
    fn channel_at(c: &Channel, t: f64) -> f64 {
        let i = c
            .pieces
            .partition_point(|p| p.t1 <= t)
            .min(c.pieces.len() - 1);
        let p = &c.pieces[i];
        if t >= p.t1 {
            end_value(&p.seg, p.start)
        } else {
            value(p, t)
        }
    }
}

impl Stimulus for LoadCase {
    fn at(&mut self, k: u64, cmd: &mut [f64]) -> bool {
        let t = k as f64 * self.dt;
        for &(i, m) in &self.modes {
            cmd[i] = m;
        }
        for c in &self.channels {
            cmd[c.port] = Self::channel_at(c, t);
        }
        k < self.ticks
    }
}

/// Channel `c`'s (the `ci`-th) segments as pieces from the port's `start` value, checked at a
/// tick of `dt` \[s\]; and the channel's length \[s\].
fn pieces(
    src: &Source<'_>,
    ci: usize,
    c: &ChannelFile,
    mut start: f64,
    dt: f64,
) -> Result<(Vec<Piece>, f64), ConfigError> {
    let mut t = 0.0;
    let mut pieces = Vec::new();
    if c.segments.is_empty() {
        return Err(err_at(
            src,
            &format!("channel[{ci}].segments"),
            "[]",
            "a channel needs at least one segment",
        ));
    }
    for (si, seg) in c.segments.iter().enumerate() {
        let d = seg_duration(seg);
        let skey = format!("channel[{ci}].segments[{si}].duration_s");
        if !(d.is_finite() && d > 0.0) {
            return Err(err_at(
                src,
                &skey,
                d,
                "must be a finite number of seconds > 0",
            ));
        }
        check_segment(src, (ci, si), seg, dt)?;
        pieces.push(Piece {
            t0: t,
            t1: t + d,
            seg: *seg,
            start,
        });
        start = end_value(seg, start);
        t += d;
    }
    if t > MAX_DURATION_S {
        return Err(err_at(
            src,
            &format!("channel[{ci}].segments"),
            t,
            format!("the channel lasts {t} s: at most {MAX_DURATION_S} s (24 h)"),
        ));
    }
    Ok((pieces, t))
}

/// Segment `seg` (`[ci].segments[si]`) checked: a sine's frequency below half the step rate
/// of a tick of `dt` \[s\], every value finite and of a size a rig can mean.
fn check_segment(
    src: &Source<'_>,
    (ci, si): (usize, usize),
    seg: &Segment,
    dt: f64,
) -> Result<(), ConfigError> {
    let nums: Vec<f64> = match *seg {
        Segment::Hold { value, .. } => value.into_iter().collect(),
        Segment::Ramp { to, from, .. } => std::iter::once(to).chain(from).collect(),
        Segment::Sine {
            amplitude,
            frequency_hz,
            offset,
            phase_deg,
            ..
        } => {
            if !(frequency_hz.is_finite() && frequency_hz > 0.0 && frequency_hz < 0.5 / dt) {
                return Err(err_at(
                    src,
                    &format!("channel[{ci}].segments[{si}].frequency_hz"),
                    frequency_hz,
                    format!("must be > 0 and below half the step rate ({} Hz)", 0.5 / dt),
                ));
            }
            [amplitude, phase_deg].into_iter().chain(offset).collect()
        }
    };
    // Finite and of a size a rig can mean: sums of these stay finite, so no
    // command is ever inf or NaN.
    if let Some(bad) = nums
        .iter()
        .find(|v| !(v.is_finite() && v.abs() <= MAX_VALUE))
    {
        return Err(err_at(
            src,
            &format!("channel[{ci}].segments[{si}]"),
            bad,
            format!("values must be finite and within ±{MAX_VALUE:e}"),
        ));
    }
    Ok(())
}

/// An error at a dotted key of a load case or trace file: its line, or its table's.
fn err_at(
    src: &Source<'_>,
    key: &str,
    value: impl std::fmt::Display,
    reason: impl Into<String>,
) -> ConfigError {
    ConfigError {
        file: src.path.to_path_buf(),
        line: locate(src.text, key)
            .or_else(|| locate(src.text, key.split('.').next().unwrap_or(key))),
        key: Some(key.to_string()),
        value: Some(value.to_string()),
        reason: reason.into(),
    }
}
