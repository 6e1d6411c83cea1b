//! The HIL config: which model, which DBC, how signals bind to ports, the watchdog and the
//! real-time set-up. Paths are relative to the config file.

#![deny(clippy::cast_possible_truncation, clippy::cast_sign_loss)]

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::ConfigError;
use crate::can::map::{RxSpec, TxSpec};
use crate::rt::hil::OutputPolicy;
use crate::rt::sched::RtSetup;

/// Top level of a HIL config (`config/hil.toml`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HilFile {
    /// Model config file. Required.
    pub model: PathBuf,
    /// DBC file. Required.
    pub dbc: PathBuf,
    /// Bus (arbitration) bitrate [bit/s]: the bus-load check, and what `leafhil run` and
    /// `leafhil link check` require of the interface. Default 500000.
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// CAN FD data-phase bitrate [bit/s], checked against the interface when the DBC has
    /// messages longer than 8 bytes. Default: none (any the link has; a fix proposes
    /// 2000000).
    #[serde(default)]
    pub data_bitrate: Option<u32>,
    /// Largest bus load `leafhil dbc check` accepts [%]. Default 50.
    #[serde(default = "default_load")]
    pub max_bus_load_percent: f64,
    /// `[watchdog]`: receive and overrun watchdogs, the FAULT policy. Default: see
    /// [`WatchdogConfig`].
    #[serde(default)]
    pub watchdog: WatchdogConfig,
    /// `[realtime]`: the loop thread's real-time set-up. Default: see [`RtSetup`].
    #[serde(default)]
    pub realtime: RtSetup,
    /// `[xcp]`: who may calibrate over XCP (`run --xcp`). Default: no protection.
    #[serde(default)]
    pub xcp: XcpConfig,
    /// Messages the emulator receives.
    #[serde(default)]
    pub rx: Vec<RxSpec>,
    /// Messages the emulator sends.
    #[serde(default)]
    pub tx: Vec<TxSpec>,
}

fn default_bitrate() -> u32 {
    500_000
}
fn default_load() -> f64 {
    50.0
}

/// The `[xcp]` table: what protects calibration over XCP.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct XcpConfig {
    /// Secret of the seed and key: with it set, calibration (a download) is locked until a
    /// master answers `GET_SEED` with the key HMAC-SHA256(secret, seed), its first 16 bytes
    /// (`UNLOCK`). At least 16 characters. Default: none (calibration unlocked; keep the slave
    /// on loopback or `--xcp-readonly`).
    pub secret: Option<String>,
    /// With `secret`: lock DAQ (measurement lists) as well, so a master without the key can
    /// only poll by upload. Default false.
    pub protect_daq: bool,
}

/// The shortest XCP secret a HIL config may give \[characters\].
pub const MIN_XCP_SECRET: usize = 16;

/// The `[watchdog]` table: when the loop faults and what it sends then.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogConfig {
    /// Outputs in FAULT: `"hold"` the last values or `"ramp"` them to zero. Default `"hold"`.
    pub policy: OutputPolicy,
    /// Ramp time with `policy = "ramp"` \[ms\]. Default 200.
    pub ramp_ms: f64,
    /// Consecutive overruns that fault the loop. Default 10.
    pub overrun_fault_after: u32,
    /// Start-up grace before overruns fault \[ms\]. Default 1000.
    pub grace_ms: f64,
    /// On-time running that clears an overrun fault \[ms\]. Default 500.
    pub recover_ms: f64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self {
            policy: OutputPolicy::Hold,
            ramp_ms: 200.0,
            overrun_fault_after: 10,
            grace_ms: 1000.0,
            recover_ms: 500.0,
        }
    }
}

/// A parsed HIL config with its paths made absolute-ish (joined to the file's folder).
#[derive(Debug, Clone)]
pub struct HilConfig {
    /// The HIL config file.
    pub file: PathBuf,
    /// The model config, relative to the HIL config's folder.
    pub model_path: PathBuf,
    /// The DBC, relative to the HIL config's folder.
    pub dbc_path: PathBuf,
    /// The file as parsed.
    pub spec: HilFile,
    /// The file's text, to place binding errors on their line.
    pub text: String,
}

/// Reads and checks a HIL config: the file, its watchdog values; the model and DBC are named here
/// and loaded by their users.
pub fn load(path: &Path) -> Result<HilConfig, ConfigError> {
    let text = super::read_text(path)?;
    let spec: HilFile = super::from_toml(path, &text)?;
    let src = super::source(path, &text);
    for (k, v) in [
        ("watchdog.ramp_ms", spec.watchdog.ramp_ms),
        ("watchdog.grace_ms", spec.watchdog.grace_ms),
        ("watchdog.recover_ms", spec.watchdog.recover_ms),
    ] {
        src.nonneg(k, v)?;
    }
    if spec.watchdog.overrun_fault_after == 0 {
        return Err(src.err("watchdog.overrun_fault_after", 0, "must be ≥ 1"));
    }
    if let Some(s) = &spec.xcp.secret {
        let n = s.chars().count();
        if n < MIN_XCP_SECRET {
            return Err(src.err(
                "xcp.secret",
                format!("({n} characters)"),
                format!("must be at least {MIN_XCP_SECRET} characters"),
            ));
        }
    }
    if spec.xcp.protect_daq && spec.xcp.secret.is_none() {
        return Err(src.err(
            "xcp.protect_daq",
            true,
            "needs `xcp.secret`: without one there is no key to lock DAQ with",
        ));
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    Ok(HilConfig {
        file: path.to_path_buf(),
        model_path: dir.join(&spec.model),
        dbc_path: dir.join(&spec.dbc),
        spec,
        text,
    })
}

/// Errors building the CAN side of a HIL config.
#[derive(Debug, thiserror::Error)]
pub enum HilError {
    /// The model config is refused.
    #[error(transparent)]
    Config(#[from] Box<ConfigError>),
    /// The DBC cannot be read or parsed.
    #[error(transparent)]
    Dbc(#[from] crate::can::dbc::DbcError),
    /// A binding refused, placed on the key's line in the HIL config.
    #[error(transparent)]
    Map(Box<ConfigError>),
}

impl HilConfig {
    fn bind_error(&self, e: crate::can::map::BindError) -> HilError {
        let src = super::source(&self.file, &self.text);
        HilError::Map(Box::new(ConfigError {
            file: self.file.clone(),
            line: src.line_of(&e.key),
            key: Some(e.key),
            value: None,
            reason: e.error.to_string(),
        }))
    }
}

impl HilConfig {
    /// Compiles the emulator's CAN map for `model` at the model's cycle `period_ns`.
    pub fn emulator_map(
        &self,
        model: &dyn crate::model::Model,
        period_ns: u64,
    ) -> Result<crate::can::map::CanMap, HilError> {
        let db = crate::can::dbc::Database::load(&self.dbc_path)?;
        let inputs = crate::can::map::PortTable::of(model.inputs());
        let outputs = crate::can::map::PortTable::of(model.outputs());
        let rx_names: Vec<String> = self.spec.rx.iter().map(|r| r.message.clone()).collect();
        let runtime = crate::rt::hil::runtime_names(&rx_names);
        let rt: Vec<&str> = runtime.iter().map(String::as_str).collect();
        crate::can::map::CanMap::new(
            db,
            &self.spec.rx,
            &self.spec.tx,
            &inputs,
            &outputs,
            &rt,
            period_ns,
            ("rx", "tx"),
        )
        .map_err(|e| self.bind_error(e))
    }

    /// The loop's settings from the `[watchdog]` table, at the model's step `period_ns` \[ns\].
    pub fn loop_settings(&self, period_ns: u64) -> crate::rt::hil::LoopSettings {
        let w = &self.spec.watchdog;
        let ms = |v: f64| crate::num::saturating_u64(v * 1e6);
        crate::rt::hil::LoopSettings {
            period_ns,
            overrun_fault_after: w.overrun_fault_after,
            grace_ns: ms(w.grace_ms),
            recover_ns: ms(w.recover_ms),
            policy: w.policy,
            ramp_ns: ms(w.ramp_ms),
            max_rx_per_cycle: 256,
        }
    }
}

impl HilConfig {
    /// (message, signal) of the emulator's `@state`, `@fault_reason` and `@overruns` as the
    /// config binds them, for the rig's [`crate::replay::rig::Watch`].
    pub fn state_signals(&self) -> [Option<(String, String)>; 3] {
        let find = |field: &str| {
            self.spec.tx.iter().find_map(|t| {
                t.bind
                    .iter()
                    .find(|(_, p)| p.as_str() == field)
                    .map(|(sig, _)| (t.message.clone(), sig.clone()))
            })
        };
        [find("@state"), find("@fault_reason"), find("@overruns")]
    }

    /// The rig controller's side of the same map: it sends what the emulator receives and
    /// receives what the emulator sends, on ports named like the model's (`z.z_mm` …).
    pub fn rig_map(
        &self,
        model: &dyn crate::model::Model,
        period_ns: u64,
    ) -> Result<crate::can::map::CanMap, HilError> {
        use crate::can::map::{PortTable, RxSpec, TxSpec};
        let db = crate::can::dbc::Database::load(&self.dbc_path)?;
        let tx: Vec<TxSpec> = self
            .spec
            .rx
            .iter()
            .map(|r| TxSpec {
                message: r.message.clone(),
                period_ms: r.period_ms,
                crc: r.crc.clone(),
                alive: r.alive.clone(),
                bind: r.bind.clone(),
            })
            .collect();
        let rx: Vec<RxSpec> = self
            .spec
            .tx
            .iter()
            .map(|t| RxSpec {
                message: t.message.clone(),
                period_ms: t.period_ms,
                timeout_ms: None,
                crc: t.crc.clone(),
                alive: t.alive.clone(),
                max_counter_jump: 2,
                bind: t
                    .bind
                    .iter()
                    .filter(|(_, p)| !p.starts_with('@'))
                    .map(|(s, p)| (s.clone(), p.clone()))
                    .collect(),
            })
            .collect();
        let outs = PortTable::of(model.inputs());
        let ins = PortTable::of(model.outputs());
        crate::can::map::CanMap::new(db, &rx, &tx, &ins, &outs, &[], period_ns, ("tx", "rx"))
            .map_err(|e| self.bind_error(e))
    }
}
