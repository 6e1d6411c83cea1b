//! The HIL config: which model, which DBC, how signals bind to ports, the watchdog and the
//! real-time set-up. Paths are relative to the config file.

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
    /// `[compensation]`: the loop's delay compensation, around whatever model the config
    /// names (the delay belongs to the loop, not the spring). Default: none. A model config
    /// may hold its own instead, never both.
    #[serde(default)]
    pub compensation: Option<leafhil_model::config::CompensationConfig>,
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
    /// `[xcp.can]`: XCP on CAN (`run --xcp can[:IFACE]`). Default: none (no XCP on CAN).
    pub can: Option<XcpCanConfig>,
}

/// The `[xcp.can]` table: XCP on CAN's identifiers and frames, and the share of the bus DAQ
/// may take. IDs as ASAM writes them: bit 31 set is a 29-bit ID (`0x8000_0000 | id`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct XcpCanConfig {
    /// The interface of XCP on CAN when `--xcp can` names none: a measurement bus of its own
    /// (`can1`). Default: the rig's (`--iface`), and then `dbc check` and `link check` count
    /// its DAQ frames on the rig's bus.
    #[serde(default)]
    pub iface: Option<String>,
    /// Master → slave (commands). Required.
    pub master_id: u32,
    /// Slave → master (responses, events, DAQ). Required.
    pub slave_id: u32,
    /// The broadcast ID a master finds slaves on (`GET_SLAVE_ID`). Default: none.
    #[serde(default)]
    pub broadcast_id: Option<u32>,
    /// CAN FD frames. Default false.
    #[serde(default)]
    pub fd: bool,
    /// A frame's payload, and so `MAX_CTO` and `MAX_DTO` \[bytes\]: 8 on classic CAN; on CAN
    /// FD one of 8, 12, 16, 20, 24, 32, 48, 64. Default 8.
    #[serde(default = "default_xcp_dlc")]
    pub max_dlc: u8,
    /// Pad every frame to `max_dlc` (the A2L's `MAX_DLC_REQUIRED`). Default false: a frame is
    /// as long as its packet (on CAN FD, the next length the bus has).
    #[serde(default)]
    pub pad: bool,
    /// DAQ frames a second the slave may put on the bus \[1/s\]: a DAQ configuration needing
    /// more is refused with `ERR_DAQ_CONFIG` and the figure, and on the rig's bus (no `iface`)
    /// `dbc check` and `link check` count them. Default 1000.
    #[serde(default = "default_daq_frames")]
    pub daq_frames_per_s: f64,
}

fn default_xcp_dlc() -> u8 {
    8
}
fn default_daq_frames() -> f64 {
    1000.0
}

pub use crate::can::frame::FD_LENGTHS;

impl XcpCanConfig {
    /// Whether XCP on CAN shares the rig's bus (no interface of its own): its DAQ frames then
    /// count in the rig bus's load and transmit queue.
    pub fn on_rig_bus(&self) -> bool {
        self.iface.is_none()
    }

    /// An ID as the frame carries it: (id, 29-bit).
    pub fn split(id: u32) -> (u32, bool) {
        (id & 0x7FFF_FFFF, id & 0x8000_0000 != 0)
    }

    /// (key, id, 29-bit) of every ID it uses.
    pub fn ids(&self) -> Vec<(&'static str, u32, bool)> {
        let mut v = vec![
            ("xcp.can.master_id", self.master_id),
            ("xcp.can.slave_id", self.slave_id),
        ];
        v.extend(self.broadcast_id.map(|b| ("xcp.can.broadcast_id", b)));
        v.into_iter()
            .map(|(k, id)| {
                let (i, e) = Self::split(id);
                (k, i, e)
            })
            .collect()
    }

    /// Worst-case time on the wire of one DAQ frame \[s\] at `nominal` (and a CAN FD data
    /// phase at `data`) bit/s: a frame of `max_dlc` bytes on `slave_id`.
    pub fn dto_wire_time_s(&self, nominal: f64, data: Option<f64>) -> f64 {
        let (_, extended) = Self::split(self.slave_id);
        crate::can::dbc::wire_time_s(self.max_dlc, extended, nominal, data)
    }
}

/// The shortest XCP secret a HIL config may give \[characters\].
pub(crate) const MIN_XCP_SECRET: usize = 16;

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
    if let Some(c) = &spec.xcp.can {
        check_xcp_can(&src, c)?;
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

/// The `[xcp.can]` table's values in range: IDs of their width, none twice, a frame length the
/// bus has, a finite DAQ budget.
fn check_xcp_can(src: &super::Source<'_>, c: &XcpCanConfig) -> Result<(), ConfigError> {
    let ids = c.ids();
    for (k, id, ext) in &ids {
        let (max, bits) = if *ext { (0x1FFF_FFFF, 29) } else { (0x7FF, 11) };
        if *id > max {
            let raw = if *ext { id | 0x8000_0000 } else { *id };
            return Err(src.err(
                k,
                format!("{raw:#X}"),
                format!("is past the {bits}-bit range (bit 31 set makes an ID 29-bit)"),
            ));
        }
    }
    for (i, (k, id, ext)) in ids.iter().enumerate() {
        if let Some((k2, ..)) = ids[..i].iter().find(|(_, j, e)| j == id && e == ext) {
            return Err(src.err(k, format!("{id:#X}"), format!("is also `{k2}`")));
        }
    }
    let lengths_ok = if c.fd {
        c.max_dlc == 8 || FD_LENGTHS.contains(&c.max_dlc)
    } else {
        c.max_dlc == 8
    };
    if !lengths_ok {
        return Err(src.err(
            "xcp.can.max_dlc",
            c.max_dlc,
            if c.fd {
                "must be 8, 12, 16, 20, 24, 32, 48 or 64 (a CAN FD frame's lengths)"
            } else {
                "must be 8 on classic CAN (set `fd = true` for longer frames)"
            },
        ));
    }
    if !(c.daq_frames_per_s.is_finite() && c.daq_frames_per_s >= 0.0) {
        return Err(src.err(
            "xcp.can.daq_frames_per_s",
            c.daq_frames_per_s,
            "must be a number ≥ 0",
        ));
    }
    Ok(())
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
        let ports = crate::can::map::MapPorts {
            inputs: &inputs,
            outputs: &outputs,
            runtime: &rt,
            cycle_ns: period_ns,
        };
        let mut map =
            crate::can::map::CanMap::new(db, &self.spec.rx, &self.spec.tx, &ports, ("rx", "tx"))
                .map_err(|e| self.bind_error(e))?;
        if let Some(c) = &self.spec.xcp.can {
            self.check_xcp_against(c, &map.db)?;
            let ids: Vec<(u32, bool)> = c.ids().into_iter().map(|(_, i, e)| (i, e)).collect();
            map.share_bus_with(&ids);
        }
        Ok(map)
    }

    /// XCP on CAN's IDs are none of the DBC's: a shared ID would be two protocols' frames
    /// under one name on the rig's bus.
    fn check_xcp_against(
        &self,
        c: &XcpCanConfig,
        db: &crate::can::dbc::Database,
    ) -> Result<(), HilError> {
        for (k, id, ext) in c.ids() {
            if let Some(m) = db.messages.iter().find(|m| m.id == id && m.extended == ext) {
                let src = super::source(&self.file, &self.text);
                return Err(HilError::Map(Box::new(ConfigError {
                    file: self.file.clone(),
                    line: src.line_of(k),
                    key: Some(k.to_string()),
                    value: Some(format!("{id:#X}")),
                    reason: format!(
                        "is the ID of message {} in {}:{}: XCP needs IDs of its own",
                        m.name,
                        db.file.display(),
                        m.line
                    ),
                })));
            }
        }
        Ok(())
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
            answered_rx: self
                .echo_signals()
                .and_then(|(cmd, ..)| self.spec.rx.iter().position(|r| r.message == cmd)),
        }
    }
}

impl HilConfig {
    /// The model config text the loop runs and a record stores: the model file with every
    /// file it names inlined ([`super::record_text`]) and, where this config has a
    /// `[compensation]` table, that table appended. Checked as the model will be built, a
    /// compensation error named at this file's key.
    pub fn model_text(&self) -> Result<String, ConfigError> {
        let text = super::record_text(&self.model_path)?;
        let Some(c) = &self.spec.compensation else {
            return Ok(text);
        };
        let src = super::source(&self.file, &self.text);
        let own = text
            .parse::<toml::Table>()
            .is_ok_and(|t| t.contains_key("compensation"));
        if own {
            return Err(src.err(
                "compensation",
                "[compensation]",
                format!(
                    "the model config {} has its own [compensation]: give it in one place",
                    self.model_path.display()
                ),
            ));
        }
        // Serialized under its own key, so a nested table comes out as `[compensation.adapt]`.
        #[derive(serde::Serialize)]
        struct Table<'a> {
            compensation: &'a leafhil_model::config::CompensationConfig,
        }
        let table = toml::to_string(&Table { compensation: c })
            .map_err(|e| src.err("compensation", "", e.to_string()))?;
        let text = format!(
            "{text}\n\n# From the HIL config {}: the loop's delay compensation.\n{table}",
            self.file.display()
        );
        match super::parse(&self.model_path, &text) {
            Err(e)
                if e.key
                    .as_deref()
                    .is_some_and(|k| k.starts_with("compensation")) =>
            {
                let key = e.key.clone().unwrap_or_default();
                Err(ConfigError {
                    file: self.file.clone(),
                    line: src.line_of(&key).or_else(|| src.line_of("compensation")),
                    ..e
                })
            }
            Err(e) => Err(e),
            Ok(_) => Ok(text),
        }
    }

    /// The model the loop runs: [`Self::model_text`] built.
    pub fn model(&self) -> Result<Box<dyn crate::model::Model>, ConfigError> {
        Ok(super::parse(&self.model_path, &self.model_text()?)?.into_model())
    }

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

    /// The round trip's signals, where a sent message echoes a received one's alive counter
    /// (`SIGNAL = "@echo.MESSAGE"`): (the command message, its alive signal, the answering
    /// message, its echo signal).
    pub fn echo_signals(&self) -> Option<(String, String, String, String)> {
        self.spec.tx.iter().find_map(|t| {
            t.bind.iter().find_map(|(sig, v)| {
                let cmd = v.strip_prefix("@echo.")?;
                let alive = self
                    .spec
                    .rx
                    .iter()
                    .find(|r| r.message == cmd)?
                    .alive
                    .clone()?;
                Some((cmd.to_string(), alive, t.message.clone(), sig.clone()))
            })
        })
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
        let ports = crate::can::map::MapPorts {
            inputs: &ins,
            outputs: &outs,
            runtime: &[],
            cycle_ns: period_ns,
        };
        crate::can::map::CanMap::new(db, &rx, &tx, &ports, ("tx", "rx"))
            .map_err(|e| self.bind_error(e))
    }
}
