//! A message as the HIL config writes it (`[[rx]]`, `[[tx]]`): names only, nothing checked —
//! [`super::binding`] checks it against the DBC and the ports.

use std::collections::BTreeMap;

use serde::Deserialize;

/// One received message as config writes it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RxSpec {
    /// DBC message name. Required.
    pub message: String,
    /// The period the rig sends this message at \[ms\]: overrides the DBC's `GenMsgCycleTime`,
    /// and is required where the DBC gives none (or marks an event message). The rig player
    /// sends at it, the bus load counts it, the watchdog's default follows it.
    pub period_ms: Option<f64>,
    /// Receive watchdog \[ms\]: no valid frame for this long flags a timeout. Default: 20× the
    /// period.
    pub timeout_ms: Option<f64>,
    /// Name of the CRC signal: 8 bits (CRC-8/SAE-J1850) or 16 bits (CRC-16/CCITT-FALSE), on
    /// whole bytes. Default: none (no E2E).
    pub crc: Option<String>,
    /// Name of the 4-bit alive counter signal; required with `crc`.
    pub alive: Option<String>,
    /// Largest accepted alive-counter step (frames lost + 1). Default 2.
    #[serde(default = "two")]
    pub max_counter_jump: u8,
    /// Signal name → port name.
    #[serde(default)]
    pub bind: BTreeMap<String, String>,
}

/// One sent message as config writes it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TxSpec {
    /// DBC message name. Required.
    pub message: String,
    /// Send period \[ms\], a whole number of cycles: overrides the DBC's `GenMsgCycleTime`,
    /// required where the DBC gives none (or marks an event message).
    pub period_ms: Option<f64>,
    /// CRC signal to fill (see [`RxSpec::crc`]). Default: none.
    pub crc: Option<String>,
    /// Alive counter signal to count. Default: none.
    pub alive: Option<String>,
    /// Signal name → port name, or `@field` for a runtime value (`@state`, `@cycle`, …).
    #[serde(default)]
    pub bind: BTreeMap<String, String>,
}

fn two() -> u8 {
    2
}
