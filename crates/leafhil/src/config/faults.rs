//! Fault scenario files (`leafhil run --faults FILE.toml`): faults with time windows, checked
//! against the HIL set-up's sent messages into the loop's schedule.
//!
//! ```toml
//! [[fault]]
//! kind = "drop"            # drop | delay | freeze_alive | corrupt_crc | stick | stop_tx | add_exec | force_fault
//! message = "EMU_FORCE"    # the per-message kinds: a message the emulator sends
//! at_s = 2.0               # from the loop's start [s]
//! for_s = 0.5              # how long [s]; default: to the end
//! # signal = "VERT_FZ_N"   # stick: the signal, `value` its physical value
//! # value = 5              # delay: periods (1…64); add_exec: µs (1…100000); stick: the value
//! ```

use std::path::Path;

use serde::Deserialize;

use super::{ConfigError, from_toml, read_text};
use crate::can::map::TxMessage;
use crate::rt::fault::{FaultCommand, FaultKind, FaultRequest};

/// A fault scenario file (`--faults`): faults the loop plays by its own cycle count.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ScenarioFile {
    /// `[[fault]]` entries, in any order (sorted by start time when loaded).
    #[serde(default)]
    pub fault: Vec<FaultSpec>,
}

/// One fault of a scenario; every key documented in the module header.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct FaultSpec {
    /// What to do. Required.
    pub kind: String,
    /// The sent message, for drop, delay, freeze_alive, corrupt_crc and stick.
    pub message: Option<String>,
    /// The signal a stick fault holds.
    pub signal: Option<String>,
    /// delay: periods; add_exec: µs; stick: the physical value.
    pub value: Option<f64>,
    /// Start, from the loop's start \[s\]. Default 0.
    #[serde(default)]
    pub at_s: f64,
    /// Length \[s\]. Default: until the run ends.
    pub for_s: Option<f64>,
}

/// A fault's kind from its name and the message's signals, as the API and the scenario file
/// give it: `kind`, the message's signal names, `signal`, `value`. Errors say what is wrong.
pub fn fault_kind(
    kind: &str,
    message: Option<&TxMessage>,
    signal: Option<&str>,
    value: Option<f64>,
) -> Result<FaultKind, String> {
    let signals: &[String] = message.map_or(&[], |m| m.signals.as_slice());
    if let Some(m) = message {
        if kind == "corrupt_crc" && !m.crc {
            return Err(format!(
                "{} carries no CRC (the HIL config gives it none)",
                m.name
            ));
        }
        if kind == "freeze_alive" && !m.alive {
            return Err(format!(
                "{} carries no alive counter (the HIL config gives it none)",
                m.name
            ));
        }
    }
    let need = |what: &str| format!("`{kind}` needs `{what}`");
    let whole = |v: f64, lo: f64, hi: f64, what: &str| -> Result<f64, String> {
        if v.is_finite() && v.fract() == 0.0 && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!(
                "`value` = {v}: {what} must be a whole number {lo}…{hi}"
            ))
        }
    };
    Ok(match kind {
        "drop" => FaultKind::Drop,
        "freeze_alive" => FaultKind::FreezeAlive,
        "corrupt_crc" => FaultKind::CorruptCrc,
        "stop_tx" => FaultKind::StopTx,
        "force_fault" => FaultKind::ForceFault,
        "delay" => {
            let v = value.ok_or_else(|| need("value (periods)"))?;
            let n = whole(v, 1.0, crate::can::map::MAX_DELAY as f64, "a delay")?;
            FaultKind::Delay(u16::try_from(crate::num::saturating_u64(n)).unwrap_or(u16::MAX))
        }
        "add_exec" => {
            let v = value.ok_or_else(|| need("value (µs)"))?;
            let n = whole(v, 1.0, 100_000.0, "added execution time")?;
            FaultKind::AddExecUs(u32::try_from(crate::num::saturating_u64(n)).unwrap_or(u32::MAX))
        }
        "stick" => {
            let s = signal.ok_or_else(|| need("signal"))?;
            let i = signals.iter().position(|x| x == s).ok_or_else(|| {
                format!(
                    "no signal `{s}` in the message; it has: {}",
                    signals.join(", ")
                )
            })?;
            let v = value.ok_or_else(|| need("value"))?;
            if !v.is_finite() {
                return Err(format!("`value` = {v}: must be a finite number"));
            }
            FaultKind::Stick {
                signal: i,
                value: v,
            }
        }
        other => {
            return Err(format!(
                "no fault kind `{other}`: drop, delay, freeze_alive, corrupt_crc, stick, \
                 stop_tx, add_exec, force_fault"
            ));
        }
    })
}

/// Reads a scenario into the loop's schedule: (cycle, command), in cycle order. `messages`
/// are the emulator's sent messages in send order with their signals' names.
pub fn load_scenario(
    path: &Path,
    messages: &[TxMessage],
    period_ns: u64,
) -> Result<Vec<(u64, FaultCommand)>, ConfigError> {
    let text = read_text(path)?;
    let file: ScenarioFile = from_toml(path, &text)?;
    let src = super::source(path, &text);
    let cycles = |s: f64| crate::num::ticks(s * 1e9, period_ns as f64);
    let mut out = Vec::new();
    for (i, f) in file.fault.iter().enumerate() {
        let key = |k: &str| format!("fault[{i}].{k}");
        let time = |k: &str, v: f64| {
            if v.is_finite() && (0.0..=1e6).contains(&v) {
                Ok(v)
            } else {
                Err(src.err(&key(k), v, "must be 0…1e6 s"))
            }
        };
        let at = time("at_s", f.at_s)?;
        let len = f.for_s.map(|v| time("for_s", v)).transpose()?;
        let (tx, msg) = match &f.message {
            Some(m) => match messages.iter().position(|x| &x.name == m) {
                Some(t) => (t, Some(&messages[t])),
                None => {
                    let names: Vec<&str> = messages.iter().map(|x| x.name.as_str()).collect();
                    return Err(src.err(
                        &key("message"),
                        m,
                        format!(
                            "the emulator does not send it; it sends: {}",
                            names.join(", ")
                        ),
                    ));
                }
            },
            None => (0, None),
        };
        let kind = fault_kind(&f.kind, msg, f.signal.as_deref(), f.value)
            .map_err(|e| src.err(&key("kind"), &f.kind, e))?;
        if kind.per_message() && f.message.is_none() {
            return Err(src.err(
                &key("message"),
                "(missing)",
                format!("a `{}` fault needs the message it acts on", f.kind),
            ));
        }
        out.push((
            cycles(at),
            FaultCommand::Inject(FaultRequest {
                kind,
                tx,
                cycles: len.map(|l| cycles(l).max(1)),
                who: 3,
            }),
        ));
    }
    out.sort_by_key(|(c, _)| *c);
    Ok(out)
}
