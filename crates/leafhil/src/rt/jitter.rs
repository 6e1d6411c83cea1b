//! The jitter log: one record per cycle handed to a logger thread over a bounded channel the
//! loop never waits on (a full channel counts a drop), a progress line while running, and
//! the per-cycle CSV. The exact histograms live in the loop itself ([`super::hil`]).

use std::io::Write;
use std::path::PathBuf;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, bounded};

use super::status::{CycleRecord, FaultReason, State, timed_out};

/// The jitter logger's thread: it takes the loop's cycle records off the loop, writes the CSV,
/// prints the progress line.
pub struct Logger {
    /// Where the loop hands its cycle records (bounded; the loop never waits on it).
    pub tx: Sender<CycleRecord>,
    handle: JoinHandle<std::io::Result<()>>,
}

/// Starts the logger thread. `csv` gets every record; `progress` prints a status line to
/// stderr about once a second of loop time.
pub fn start(
    csv: Option<PathBuf>,
    progress: bool,
    period_ns: u64,
    rx_names: Vec<String>,
) -> std::io::Result<Logger> {
    let (tx, rx) = bounded::<CycleRecord>(8192);
    let mut out = match &csv {
        Some(p) => {
            let mut w = std::io::BufWriter::new(std::fs::File::create(p)?);
            writeln!(
                w,
                "cycle,deadline_ns,latency_ns,exec_ns,tx_ns,overrun,state,timeouts"
            )?;
            Some(w)
        }
        None => None,
    };
    let handle = std::thread::Builder::new()
        .name("leafhil-log".into())
        .spawn(move || {
            run(&rx, out.as_mut(), progress, period_ns, &rx_names)?;
            if let Some(w) = out.as_mut() {
                w.flush()?;
            }
            Ok(())
        })?;
    Ok(Logger { tx, handle })
}

fn run(
    rx: &Receiver<CycleRecord>,
    mut csv: Option<&mut std::io::BufWriter<std::fs::File>>,
    progress: bool,
    period_ns: u64,
    rx_names: &[String],
) -> std::io::Result<()> {
    let every = (1_000_000_000 / period_ns.max(1)).max(1);
    let (mut max_lat, mut max_exec, mut overruns) = (0u64, 0u64, 0u64);
    // Wake latencies of the last second, for the progress line's percentiles.
    let mut window: Vec<u64> = Vec::with_capacity(usize::try_from(every).unwrap_or(1000) + 1);
    // Poll rather than block: a blocked receiver would make the loop's every send a futex
    // wake-up (a syscall and an IPI from the real-time thread); polling costs the loop nothing.
    let mut batch = Vec::with_capacity(8192);
    loop {
        let mut closed = false;
        loop {
            match rx.try_recv() {
                Ok(r) => batch.push(r),
                Err(crossbeam_channel::TryRecvError::Empty) => break,
                Err(crossbeam_channel::TryRecvError::Disconnected) => {
                    closed = true;
                    break;
                }
            }
        }
        for r in batch.drain(..) {
            if let Some(w) = csv.as_deref_mut() {
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{}",
                    r.cycle,
                    r.deadline_ns,
                    r.latency_ns,
                    r.exec_ns,
                    r.tx_ns,
                    r.overrun as u8,
                    r.state.code(),
                    r.timeouts
                )?;
            }
            max_lat = max_lat.max(r.latency_ns);
            window.push(r.latency_ns);
            max_exec = max_exec.max(r.exec_ns);
            overruns += r.overrun as u64;
            if progress && r.cycle % every == 0 && r.cycle > 0 {
                let waiting = timed_out(r.timeouts, rx_names);
                let wd = if waiting.is_empty() {
                    "ok".to_string()
                } else {
                    format!("timeout {}", waiting.join(","))
                };
                let hint = match (r.state, r.fault_reason) {
                    (State::WaitRig, _) => "  (waiting for the rig)",
                    (State::Fault, FaultReason::RxTimeout) => "  (FAULT: receive timeout)",
                    (State::Fault, FaultReason::Overrun) => "  (FAULT: overruns)",
                    (State::Fault, FaultReason::Bus) => "  (FAULT: bus)",
                    (State::Fault, FaultReason::Injected) => "  (FAULT: injected)",
                    _ => "",
                };
                window.sort_unstable();
                let q = |p: f64| {
                    window
                        .get(
                            crate::num::saturating_usize(window.len() as f64 * p)
                                .min(window.len().saturating_sub(1)),
                        )
                        .map_or(0.0, |v| *v as f64 / 1e3)
                };
                let can = r
                    .controller
                    .map_or(String::new(), |c| format!("  can {}", c.name()));
                eprintln!(
                    "t={:>7.1} s  {:<8} watchdog {}  latency p50 {:.0} p99 {:.0} max {:.0} µs  max exec {:.0} µs  overruns {}{can}{}",
                    r.cycle as f64 * period_ns as f64 / 1e9,
                    r.state.name(),
                    wd,
                    q(0.5),
                    q(0.99),
                    max_lat as f64 / 1e3,
                    max_exec as f64 / 1e3,
                    overruns,
                    hint
                );
                max_lat = 0;
                max_exec = 0;
                window.clear();
            }
        }
        if closed {
            return Ok(());
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

impl Logger {
    /// Closes the channel and waits for the thread to write everything out.
    pub fn finish(self) -> std::io::Result<()> {
        drop(self.tx);
        self.handle
            .join()
            .unwrap_or_else(|_| Err(std::io::Error::other("logger thread panicked")))
    }
}
