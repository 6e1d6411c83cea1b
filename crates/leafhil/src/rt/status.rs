//! The loop's vocabulary: its state and why it faults, its counters, what one cycle did and the
//! runtime values a sent signal may carry. A leaf module: the loop ([`super::hil`]), the jitter
//! log ([`super::jitter`]), the tap ([`super::tap`]), the rig's side and the binary all import
//! it, and it imports none of them. State and fault reason travel as their `Copy` enums; a
//! number appears only where a frame carries one.

use serde::Serialize;

/// The loop's state machine, as `EMU_STATE.STATE` carries it (its code) and as every person
/// and file reads it (its [`name`](State::name): `INIT`, `WAIT_RIG`, `RUN`, `FAULT`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum State {
    /// Before the first cycle.
    #[default]
    Init = 0,
    /// Running, waiting for the first frame of every receive message.
    WaitRig = 1,
    /// Every receive message seen, no watchdog tripped.
    Run = 2,
    /// A watchdog tripped (see [`FaultReason`]); outputs follow the output policy.
    Fault = 3,
}

impl State {
    /// All states, in code order.
    pub const ALL: [State; 4] = [State::Init, State::WaitRig, State::Run, State::Fault];

    /// The name files, frames' value tables and people use: `RUN`.
    pub fn name(self) -> &'static str {
        match self {
            State::Init => "INIT",
            State::WaitRig => "WAIT_RIG",
            State::Run => "RUN",
            State::Fault => "FAULT",
        }
    }

    /// The code a frame carries, as a signal value.
    pub fn code(self) -> f64 {
        f64::from(self as u8)
    }

    /// The state a received code stands for (a rig reading `EMU_STATE`), if any.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u64 == code)
    }
}

impl std::fmt::Display for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why the loop is in FAULT (0 when it is not), as `EMU_DIAG.FAULT_REASON` carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FaultReason {
    /// Not in FAULT.
    #[default]
    None = 0,
    /// A receive watchdog expired (which ones: the `TIMEOUT_*` flags).
    RxTimeout = 1,
    /// `overrun_fault_after` consecutive overruns.
    Overrun = 2,
    /// The bus failed this cycle (interface down, bus-off, I/O error).
    Bus = 3,
    /// An operator forced it (fault injection from the console).
    Injected = 4,
}

/// The receive messages whose timeout bit is set in `timeouts`.
pub(crate) fn timed_out(timeouts: u32, rx_names: &[String]) -> Vec<&str> {
    rx_names
        .iter()
        .enumerate()
        .filter(|(i, _)| timeouts & (1 << i) != 0)
        .map(|(_, n)| n.as_str())
        .collect()
}

impl FaultReason {
    /// All reasons, in code order.
    pub const ALL: [FaultReason; 5] = [
        FaultReason::None,
        FaultReason::RxTimeout,
        FaultReason::Overrun,
        FaultReason::Bus,
        FaultReason::Injected,
    ];

    /// The reason a received `FAULT_REASON` code stands for, if any.
    pub fn from_code(code: u64) -> Option<Self> {
        Self::ALL.into_iter().find(|r| *r as u64 == code)
    }

    /// The code a frame carries, as a signal value.
    pub fn code(self) -> f64 {
        f64::from(self as u8)
    }

    /// Its short label for a person and the console: `-` (none), `rx timeout`, `overruns`,
    /// `bus`, `injected`.
    pub fn label(self) -> &'static str {
        match self {
            FaultReason::None => "-",
            FaultReason::RxTimeout => "rx timeout",
            FaultReason::Overrun => "overruns",
            FaultReason::Bus => "bus",
            FaultReason::Injected => "injected",
        }
    }

    /// For a person: `rx timeout (RIG_CMD_B)`, `overruns`, `bus`.
    pub fn describe(self, timeouts: u32, rx_names: &[String]) -> String {
        match self {
            FaultReason::RxTimeout => {
                format!(
                    "{} ({})",
                    self.label(),
                    timed_out(timeouts, rx_names).join(", ")
                )
            }
            _ => self.label().into(),
        }
    }
}

/// Runtime values a sent signal can carry as `@name`; `timeout.<message>` follow per receive
/// message.
pub const RUNTIME: [&str; 16] = [
    "state",
    "input_clamped",
    "model_fault",
    "overrun",
    "overruns",
    "cycle",
    "last_latency_us",
    "max_latency_us",
    "bad_frames",
    "unknown_ids",
    "last_exec_us",
    "max_exec_us",
    "output_invalid",
    "fault_reason",
    "can_state",
    "answer_us",
];

/// The runtime values' names (`@state`, `@cycle` … as a sent signal binds them, without the `@`),
/// then one `timeout.MESSAGE` flag per received message, then one `echo.MESSAGE` per received
/// message: the alive counter of its last accepted frame (15, which no sender sends, before
/// any), so that a sent frame can say which command it answered and the rig can time the round
/// trip.
pub fn runtime_names(rx_names: &[String]) -> Vec<String> {
    RUNTIME
        .iter()
        .map(|s| s.to_string())
        .chain(rx_names.iter().map(|n| format!("timeout.{n}")))
        .chain(rx_names.iter().map(|n| format!("echo.{n}")))
        .collect()
}

/// What `@echo.MESSAGE` carries before the message's first accepted frame: the one alive
/// counter value no sender sends.
pub const NO_ECHO: u8 = 15;

/// The loop's counters since it started; each only ever grows (the `max_` one excepted, which is a
/// maximum).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct Counters {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that ended on or after the next deadline.
    pub overruns: u64,
    /// The longest run of consecutive overruns.
    pub max_consecutive_overruns: u32,
    /// Received frames E2E rejected (bad CRC, counter out of sequence).
    pub bad_frames: u64,
    /// Good frames that could not be accepted yet: the first of a sequence (start-up, after a
    /// gap) — E2E accepts the second of two in a row.
    pub unsequenced_frames: u64,
    /// Frames with an ID the map does not receive.
    pub unknown_ids: u64,
    /// Received frames with a value outside its DBC range (decoded clamped to it).
    pub clamped_inputs: u64,
    /// Cycles in which a sent value had to be clamped to its signal's range or width.
    pub clamped_outputs: u64,
    /// Model steps that failed (the model's outputs then held).
    pub model_faults: u64,
    /// Cycles in which an output to be sent was not a finite number.
    pub invalid_outputs: u64,
    /// Cycle records the jitter logger could not take (its channel full): timing lost, the loop not
    /// slowed.
    pub jitter_drops: u64,
    /// Bus sends or reads that failed.
    pub bus_errors: u64,
    /// Times the loop entered FAULT.
    pub fault_entries: u64,
    /// Live-tuning changes applied at a cycle boundary, and refused by the model.
    pub tunes_applied: u64,
    /// Live-tuning changes the model refused.
    pub tunes_refused: u64,
    /// Fault-injection requests the loop refused (the set full, no such message).
    pub faults_refused: u64,
    /// Rebuilt models taken at a cycle boundary, and refused (other ports or step).
    pub model_swaps: u64,
    /// Rebuilt models refused.
    pub swaps_refused: u64,
    /// Samples the sample feed (XCP DAQ) had no room for: a gap in that measurement, which
    /// its reader reports; the loop was not slowed.
    pub feed_drops: u64,
}

/// What one cycle did, in the loop's clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleRecord {
    /// The cycle's number, from 0.
    pub cycle: u64,
    /// The cycle's deadline on the loop's clock \[ns\].
    pub deadline_ns: u64,
    /// Wake time minus deadline.
    pub latency_ns: u64,
    /// Wake to end of transmit.
    pub exec_ns: u64,
    /// Time spent in the transmit calls.
    pub tx_ns: u64,
    /// The cycle ended on or after the next deadline.
    pub overrun: bool,
    /// The state machine's state after this cycle.
    pub state: State,
    /// Receive timeout bits.
    pub timeouts: u32,
    /// Why the loop is in FAULT ([`FaultReason::None`] outside it).
    pub fault_reason: FaultReason,
    /// The CAN controller's state as the bus last reported it (`None`: no controller).
    pub controller: Option<crate::can::link::CanState>,
}
