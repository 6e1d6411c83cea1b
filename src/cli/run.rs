//! `leafhil run`: the HIL entry point a bench engineer starts next to a rig controller.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use anyhow::Context;
use clap::Args;
use crossbeam_channel::Receiver;

use crate::cli::ui::{Console, Swaps, UiMeta};
use leafhil::can::Bus;
use leafhil::can::map::CanMap;
use leafhil::config;
use leafhil::config::hil::HilConfig;
use leafhil::model::Model;
use leafhil::replay::record::{LoopRecordWriter, LoopRecorder};
use leafhil::replay::rig::{RigPlayer, Sine};
use leafhil::rt::LoopClients;
use leafhil::rt::fault::FaultCommand;
use leafhil::rt::hil::{Hil, LoopSettings, RunSummary};
use leafhil::rt::requests::{RetiredSender, SwapReceiver, TuneRequest, Tuner};
use leafhil::rt::sched::RtSetup;
use leafhil::rt::status::CycleRecord;
use leafhil::rt::tap::{TapReader, TapWriter};
use leafhil::rt::{Clock, MonotonicClock, jitter, sched};

#[derive(Debug, Args)]
pub struct RunArgs {
    /// HIL config (model, DBC, bindings, watchdog, real-time set-up).
    #[arg(long, default_value = "config/hil.toml")]
    pub config: PathBuf,
    /// `sim` for the in-process bus; any other name is a kernel CAN interface (vcan0, can0).
    #[arg(long, default_value = "sim")]
    pub iface: String,
    /// Stop after this many seconds (default: run until Ctrl-C / SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the jitter histograms and summary as JSON.
    #[arg(long)]
    pub jitter_json: Option<PathBuf>,
    /// Write every cycle's timing as CSV.
    #[arg(long)]
    pub jitter_csv: Option<PathBuf>,
    /// Skip mlockall / SCHED_FIFO / affinity (for shared CI machines).
    #[arg(long)]
    pub no_rt: bool,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Record the loop (per-cycle inputs and outputs, the model config) into DIR for
    /// `leafhil verify`.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// With `--record`: the recorder's writer thread syncs what it wrote to the disk (and
    /// checkpoints meta.json) every MS milliseconds, so a power loss costs at most that much
    /// of the record; the loop never waits for the disk (10 … 600000).
    #[arg(long, value_name = "MS", requires = "record",
          default_value_t = leafhil::replay::record::DEFAULT_SYNC_MS,
          value_parser = clap::value_parser!(u64).range(
              leafhil::replay::record::SYNC_MS_RANGE.0..=leafhil::replay::record::SYNC_MS_RANGE.1))]
    pub record_sync_ms: u64,
    /// With `--iface sim`: also start an in-process rig that drives a vertical sine (±30 mm
    /// at 1.5 Hz) on every vertical displacement port, so the whole stack runs without
    /// hardware.
    #[arg(long, value_parser = ["sine"])]
    pub rig: Option<String>,
    /// Hybrid wait: sleep to this many µs before each deadline, then spin (overrides
    /// `realtime.spin_us`).
    #[arg(long)]
    pub spin_us: Option<u32>,
    /// Serve the operator's console (live view and its JSON API) on ADDR, default
    /// 127.0.0.1:8080 (this machine only; a wider address gets a warning). Port 0 takes any
    /// free port; the address and the control token are printed at start-up.
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8080", value_name = "ADDR")]
    pub ui: Option<String>,
    /// A fault scenario (TOML: `[[fault]] kind, message, at_s, for_s …`) the loop plays by its
    /// own cycle count: every fault an event in a `--record`.
    #[arg(long)]
    pub faults: Option<PathBuf>,
    /// With `--ui`: no control endpoints at all.
    #[arg(long, requires = "ui")]
    pub ui_readonly: bool,
    /// Serve XCP (ASAM MCD-1, for CANape, INCA, pyxcp) on TRANSPORT: `udp:ADDR:PORT`, or
    /// `can` / `can:IFACE` (XCP on CAN with the IDs of the HIL config's `[xcp.can]`)
    /// (`udp:127.0.0.1:5555`; port 0 takes any free port; the address is printed at start-up).
    /// Every port a measurement, every tunable a characteristic (see docs/xcp.md).
    #[arg(long, value_name = "TRANSPORT")]
    pub xcp: Option<String>,
    /// With `--xcp`: refuse every write (measure only).
    #[arg(long, requires = "xcp")]
    pub xcp_readonly: bool,
    #[command(flatten)]
    pub link: crate::cli::link::LinkArgs,
}

/// Snapshots the console gets per second: enough for a strip chart, a fraction of the loop.
const UI_SNAPSHOT_HZ: u64 = 50;
/// Samples the DAQ feed holds between the XCP thread's reads: a second of a 1 kHz loop, so
/// only a thread stalled that long loses any (and says so with `EV_DAQ_OVERLOAD`).
const FEED_SAMPLES: usize = 1000;

pub fn run(a: RunArgs) -> anyhow::Result<()> {
    let hil = config::hil::load(&a.config)?;
    let model = hil.model()?;
    let period = model.step_ns();
    let map = hil.emulator_map(model.as_ref(), period)?;
    let stop = Arc::new(AtomicBool::new(false));
    let (bus, rig_thread) = open_emulator_bus(&a, &hil, model.as_ref(), &map, &stop)?;
    let rx_names = map.rx_names().to_vec();
    let logger = jitter::start(a.jitter_csv.clone(), !a.quiet, period, rx_names.clone())
        .context("starting the jitter logger")?;
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM handler")?;
    }
    let duration_ns = duration_ns(a.duration)?;
    let rt = realtime_setup(&a, &hil, period)?;
    announce(&a, &hil, period, &rx_names);
    let schedule = match &a.faults {
        Some(p) => Some(config::faults::load_scenario(
            p,
            &map.tx_messages(),
            period,
        )?),
        None => None,
    };
    // The console and an XCP slave read the loop's snapshots and send it tuning requests.
    let clients = a.ui.is_some() || a.xcp.is_some();
    let taps = clients.then(|| Taps::new(model.as_ref(), &map));
    let (tune_tx, tune_rx) = leafhil::rt::requests::tune_channel();
    let tuner = Tuner::new(tune_tx, model.tunables());
    let handles = taps.as_ref().map(|t| LoopClients {
        reader: t.reader.clone(),
        tuner: tuner.clone(),
        loop_cpu: sched::loop_cpu(&rt),
        stop: stop.clone(),
    });
    let (links, console) = match (&a.ui, &taps, &handles) {
        (Some(addr), Some(t), Some(h)) => {
            let (l, c) = start_console(&a, addr, &hil, model.as_ref(), &map, t.every, h.clone())?;
            (Some(l), Some(c))
        }
        _ => (None, None),
    };
    let (xcp, feed) = match (&a.xcp, handles) {
        (Some(spec), Some(h)) => {
            let (x, w) = start_xcp(&a, spec, &hil, model.as_ref(), &map, h)?;
            (Some(x), Some(w))
        }
        _ => (None, None),
    };
    let (recorder, writer) = match &a.record {
        Some(dir) => {
            let text = hil.model_text()?;
            let (r, w) = leafhil::replay::record::start_loop_synced(
                dir,
                &text,
                model.as_ref(),
                leafhil::replay::record::Delivery::DropCounted,
                std::time::Duration::from_millis(a.record_sync_ms),
            )?;
            (Some(r), Some(w))
        }
        None => (None, None),
    };
    let parts = LoopParts {
        model,
        map,
        bus,
        settings: hil.loop_settings(period),
        rt,
        jitter: logger.tx.clone(),
        tap: taps.map(|t| t.writer),
        feed,
        tunes: clients.then_some(tune_rx),
        links,
        schedule,
        recorder,
    };
    let (summary, hist, cpu) = spawn_loop(parts, stop.clone(), duration_ns)?
        .join()
        .map_err(|_| anyhow::anyhow!("the loop thread panicked"))?;
    stop.store(true, Ordering::SeqCst);
    if let Some(h) = rig_thread {
        let _ = h.join();
    }
    if let Some(c) = console {
        c.join();
    }
    if let Some(x) = xcp {
        x.join();
    }
    // The summary reaches the screen first, whatever the disk does afterwards.
    print_summary(&summary);
    print_cpu(&cpu);
    finish(&a, &summary, hist, &cpu, logger, writer)
}

/// The first line on stderr: what runs where, and what it waits for.
fn announce(a: &RunArgs, hil: &HilConfig, period: u64, rx_names: &[String]) {
    eprintln!(
        "leafhil run: {} on {} at {:.0} Hz, rx {} ({})",
        hil.model_path.display(),
        a.iface,
        1e9 / period as f64,
        rx_names.join(", "),
        if a.iface == "sim" {
            "in-process bus: waiting for a rig node"
        } else {
            "waiting for the rig"
        }
    );
}

/// `--xcp SPEC`: the slave started, and the loop's end of its DAQ feed (every cycle, while a
/// list runs).
fn start_xcp(
    a: &RunArgs,
    spec: &str,
    hil: &HilConfig,
    model: &dyn Model,
    map: &CanMap,
    clients: LoopClients,
) -> anyhow::Result<(crate::cli::xcp::Xcp, leafhil::rt::feed::FeedWriter)> {
    let layout = leafhil::rt::feed::Layout {
        inputs: model.inputs().len(),
        outputs: model.outputs().len(),
        runtime: leafhil::rt::hil::runtime_names(map.rx_names()).len(),
    };
    let (w, r) = leafhil::rt::feed::feed(layout, FEED_SAMPLES);
    let x = crate::cli::xcp::start((spec, a.xcp_readonly), hil, model, &a.iface, clients, r)?;
    Ok((x, w))
}

/// After the loop: the jitter log and the record finished, `timing.json` written; every
/// problem reported together.
fn finish(
    a: &RunArgs,
    summary: &RunSummary,
    hist: Vec<(String, Vec<(u32, u32)>)>,
    cpu: &LoopCpu,
    logger: jitter::Logger,
    writer: Option<LoopRecordWriter>,
) -> anyhow::Result<()> {
    let mut problems = Vec::new();
    if let Err(e) = logger.finish() {
        problems.push(format!("jitter log: {e:#}"));
    }
    if let Some(w) = writer {
        problems.extend(finish_record(w, a.record.as_deref()));
    }
    let v = serde_json::json!({
        "summary": summary,
        "loop_cpu": cpu,
        "histograms_us": hist.into_iter().collect::<std::collections::BTreeMap<_, _>>(),
    });
    let timing = a.record.as_ref().map(|d| d.join("timing.json"));
    for p in a.jitter_json.iter().chain(timing.iter()) {
        if let Err(e) = std::fs::write(p, serde_json::to_string_pretty(&v)?) {
            problems.push(format!("writing {}: {e}", p.display()));
        }
    }
    if !problems.is_empty() {
        anyhow::bail!("{}", problems.join("; "));
    }
    Ok(())
}

/// The emulator's bus, and the in-process rig's thread where there is one.
type EmulatorBus = (Box<dyn Bus>, Option<JoinHandle<()>>);

/// The emulator's bus as the command line names it, after the link's preflight check on a
/// kernel interface; with `--rig sine` on `sim`, the in-process rig's thread beside it.
fn open_emulator_bus(
    a: &RunArgs,
    hil: &HilConfig,
    model: &dyn Model,
    map: &CanMap,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<EmulatorBus> {
    let period = model.step_ns();
    match (&a.rig, a.iface.as_str()) {
        (None, "sim") => Ok((leafhil::can::open_bus("sim", map.needs_fd())?, None)),
        (None, iface) => {
            let need = crate::cli::link::need(hil, map, period);
            crate::cli::link::preflight(iface, &need, a.link)?;
            Ok((leafhil::can::open_bus(iface, map.needs_fd())?, None))
        }
        (Some(_), "sim") => {
            let mut nodes = leafhil::can::sim::bus(2, 1024);
            let rig_node = nodes.pop().ok_or_else(|| anyhow::anyhow!("sim bus"))?;
            let player = RigPlayer::new(
                hil.rig_map(model, period)?,
                Box::new(rig_node),
                model.default_inputs(),
                model.outputs().len(),
            );
            let h = spawn_sine_rig(player, model, stop.clone())?;
            Ok((Box::new(nodes.remove(0)), Some(h)))
        }
        (Some(_), other) => {
            anyhow::bail!("--rig runs an in-process rig and needs --iface sim, not {other}")
        }
    }
}

/// `--rig sine`: a rig thread that drives ±30 mm at 1.5 Hz on every vertical displacement
/// port, half a cycle out of phase with the emulator, like a real peer.
fn spawn_sine_rig(
    mut player: RigPlayer,
    model: &dyn Model,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<JoinHandle<()>> {
    let period = model.step_ns();
    let zs = Sine::vertical_ports(model.inputs());
    if zs.is_empty() {
        anyhow::bail!("the model has no vertical displacement port (…z_mm) to drive");
    }
    let mut stim = Sine {
        ports: zs,
        amplitude: 30.0,
        frequency_hz: 1.5,
        dt: period as f64 * 1e-9,
    };
    Ok(std::thread::Builder::new()
        .name("leafhil-rig".into())
        .spawn(move || {
            let clock = MonotonicClock;
            let mut next = clock.now_ns() + period / 2;
            while !stop.load(Ordering::Relaxed) {
                clock.sleep_until(next);
                player.tick(&mut stim, clock.now_ns());
                next = leafhil::rt::clock::next_deadline(next, clock.now_ns(), period);
            }
        })?)
}

/// `--duration` in wall-clock nanoseconds: a run whose cycles overran still ends on time.
fn duration_ns(duration_s: Option<f64>) -> anyhow::Result<Option<u64>> {
    match duration_s {
        None => Ok(None),
        Some(d) if d.is_finite() && d > 0.0 && d <= 1e8 => {
            Ok(Some(leafhil::num::saturating_u64((d * 1e9).round())))
        }
        Some(d) => anyhow::bail!("--duration {d}: must be a number of seconds > 0 and ≤ 1e8"),
    }
}

/// The real-time set-up of the config with the command line's overrides, refused where the
/// hybrid wait would spin more than half a cycle.
fn realtime_setup(a: &RunArgs, hil: &HilConfig, period: u64) -> anyhow::Result<RtSetup> {
    let mut rt = hil.spec.realtime;
    rt.disabled |= a.no_rt;
    if let Some(us) = a.spin_us {
        rt.spin_us = us;
    }
    if u64::from(rt.spin_us) * 2000 > period {
        anyhow::bail!(
            "{}: key `realtime.spin_us` = {}: more than half the {} µs cycle would be spent \
             spinning",
            a.config.display(),
            rt.spin_us,
            period / 1000
        );
    }
    Ok(rt)
}

/// The loop's snapshots for the clients that read them (the console, an XCP slave): the
/// loop's writer, and one reader they share.
struct Taps {
    writer: TapWriter,
    reader: Arc<std::sync::Mutex<TapReader>>,
    /// Cycles between snapshots.
    every: u64,
}

impl Taps {
    fn new(model: &dyn Model, map: &CanMap) -> Self {
        let every = (1_000_000_000 / UI_SNAPSHOT_HZ / model.step_ns()).max(1);
        let runtime = leafhil::rt::hil::runtime_names(map.rx_names());
        let (writer, reader) = leafhil::rt::tap::tap(
            model.inputs().len(),
            model.outputs().len(),
            runtime.len(),
            every,
        );
        Self {
            writer,
            reader: Arc::new(std::sync::Mutex::new(reader)),
            every,
        }
    }
}

/// The loop's ends of the console's own channels: faults and model swaps.
struct ConsoleLinks {
    faults: Receiver<FaultCommand>,
    swaps: SwapReceiver,
    retired: RetiredSender,
}

/// `--ui ADDR`: the console's server started, its address and token printed (with a warning
/// for an address beyond this machine); the loop's ends of its channels returned.
fn start_console(
    a: &RunArgs,
    addr: &str,
    hil: &HilConfig,
    model: &dyn Model,
    map: &CanMap,
    every: u64,
    clients: LoopClients,
) -> anyhow::Result<(ConsoleLinks, Console)> {
    let rx_names = map.rx_names().to_vec();
    let runtime = leafhil::rt::hil::runtime_names(&rx_names);
    let meta = UiMeta {
        iface: a.iface.clone(),
        runtime,
        rx_names,
        tx_messages: map.tx_messages(),
        record_dir: a.record.clone(),
        ..UiMeta::of(hil.model_path.display().to_string(), model, map, hil, every)
    };
    let (ftx, frx) = leafhil::rt::fault::fault_channel();
    let ((stx, srx), (rtx, rrx)) = leafhil::rt::requests::swap_channels();
    let c = crate::cli::ui::start(
        (addr, a.ui_readonly),
        clients,
        ftx,
        Swaps {
            tx: stx,
            retired: rrx,
        },
        meta,
    )?;
    eprintln!(
        "leafhil ui: http://{}/ {}",
        c.addr,
        if a.ui_readonly {
            "(read-only)".to_string()
        } else {
            format!(
                "(control token: {}; with it: http://{}/?token={})",
                c.token, c.addr, c.token
            )
        }
    );
    if !crate::cli::ui::is_loopback(&c.addr) {
        eprintln!(
            "warning: the console listens on {}, beyond this machine: anyone who can reach it \
             sees the run{}",
            c.addr,
            if a.ui_readonly {
                ""
            } else {
                ", and with the token can control it"
            }
        );
    }
    let links = ConsoleLinks {
        faults: frx,
        swaps: srx,
        retired: rtx,
    };
    Ok((links, c))
}

/// Everything the loop thread takes with it.
struct LoopParts {
    model: Box<dyn Model>,
    map: CanMap,
    bus: Box<dyn Bus>,
    settings: LoopSettings,
    rt: RtSetup,
    jitter: crossbeam_channel::Sender<CycleRecord>,
    tap: Option<TapWriter>,
    feed: Option<leafhil::rt::feed::FeedWriter>,
    tunes: Option<Receiver<TuneRequest>>,
    links: Option<ConsoleLinks>,
    schedule: Option<Vec<(u64, FaultCommand)>>,
    recorder: Option<LoopRecorder>,
}

/// What the loop thread hands back: its summary, the histograms [µs], what it cost.
type LoopResult = (RunSummary, Vec<(String, Vec<(u32, u32)>)>, LoopCpu);

/// The loop's thread: the real-time set-up applied on it (a refusal is a warning, not an
/// end), the loop built and run until `stop` or `duration_ns`.
fn spawn_loop(
    p: LoopParts,
    stop: Arc<AtomicBool>,
    duration_ns: Option<u64>,
) -> anyhow::Result<JoinHandle<LoopResult>> {
    Ok(std::thread::Builder::new()
        .name("leafhil-rt".into())
        .stack_size(8 << 20)
        .spawn(move || {
            for w in sched::apply(&p.rt) {
                eprintln!("warning: {w}");
            }
            let cpu0 = sched::thread_cpu_ns();
            let wall0 = MonotonicClock.now_ns();
            let mut hil = Hil::new(
                p.model,
                p.map,
                p.bus,
                leafhil::rt::clock::realtime(p.rt.spin_us),
                p.settings,
            )
            .with_jitter(p.jitter);
            if let Some(f) = p.feed {
                hil = hil.with_feed(f);
            }
            if let Some(t) = p.tap {
                hil = hil.with_tap(t);
            }
            if let Some(t) = p.tunes {
                hil = hil.with_tunes(t);
            }
            if let Some(l) = p.links {
                hil = hil.with_faults(l.faults).with_swaps(l.swaps, l.retired);
            }
            if let Some(s) = p.schedule {
                hil.set_fault_schedule(s);
            }
            if let Some(r) = p.recorder {
                hil = hil.with_observer(Box::new(r));
            }
            let summary = hil.run(&stop, duration_ns);
            let cpu = LoopCpu {
                cpu_s: (sched::thread_cpu_ns() - cpu0) as f64 * 1e-9,
                wall_s: (MonotonicClock.now_ns() - wall0) as f64 * 1e-9,
                spin_us: p.rt.spin_us,
            };
            drop(hil.take_observer());
            let hist = hil
                .histograms()
                .iter()
                .map(|(n, h)| (n.to_string(), h.buckets()))
                .collect();
            (summary, hist, cpu)
        })?)
}

/// The loop thread's CPU share: a thread that sleeps should be far below 100 %, a spinning
/// hybrid wait says how much it spins.
fn print_cpu(cpu: &LoopCpu) {
    println!(
        "  loop thread CPU {:.2} s of {:.2} s ({:.1} %{})",
        cpu.cpu_s,
        cpu.wall_s,
        100.0 * cpu.cpu_s / cpu.wall_s.max(1e-9),
        if cpu.spin_us > 0 {
            format!(", hybrid wait spinning {} µs a cycle", cpu.spin_us)
        } else {
            String::new()
        }
    );
}

/// Finalises the loop record; what went wrong with it, if anything.
fn finish_record(w: LoopRecordWriter, dir: Option<&std::path::Path>) -> Option<String> {
    let dir = dir.map_or(String::new(), |d| d.display().to_string());
    match w.finish() {
        Ok(o) if o.complete => {
            eprintln!("recorded {} cycles into {dir}", o.rows);
            None
        }
        Ok(o) => Some(format!(
            "record {dir} is incomplete: {} rows written, {} dropped{}",
            o.rows,
            o.dropped,
            o.write_error
                .map_or(String::new(), |e| format!(", write failed: {e}"))
        )),
        Err(e) => Some(format!("record {dir}: {e}")),
    }
}

/// What the loop thread cost its core.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct LoopCpu {
    cpu_s: f64,
    wall_s: f64,
    spin_us: u32,
}

pub fn print_summary(s: &RunSummary) {
    println!(
        "leafhil run summary: state {}{}, {} cycles at {:.0} µs (last fault: {})",
        s.state,
        if s.fault_reason == "-" {
            String::new()
        } else {
            format!(" ({})", s.fault_reason)
        },
        s.counters.cycles,
        s.period_us,
        s.last_fault_reason
    );
    println!(
        "  {:<18} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "µs", "min", "p50", "p90", "p99", "p99.9", "max"
    );
    let answered =
        (s.command_to_answer.count > 0).then_some(("command→answer", &s.command_to_answer));
    for (n, h) in [
        ("wake latency", &s.wake_latency),
        ("execution", &s.execution),
        ("wake→tx done", &s.wake_to_tx_done),
    ]
    .into_iter()
    .chain(answered)
    {
        use leafhil::rt::histogram::show_us;
        println!(
            "  {:<18} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8.1}{}",
            n,
            show_us(h.min_us),
            show_us(h.p50_us),
            show_us(h.p90_us),
            show_us(h.p99_us),
            show_us(h.p999_us),
            h.max_us,
            if h.over_range > 0 {
                format!("  ({} samples > 20 ms)", h.over_range)
            } else {
                String::new()
            }
        );
    }
    let c = &s.counters;
    println!(
        "  overruns {} (longest run {}), faults {}, bad frames {}, unknown IDs {}, clamped inputs {}, model faults {}, jitter records dropped {}",
        c.overruns,
        c.max_consecutive_overruns,
        c.fault_entries,
        c.bad_frames,
        c.unknown_ids,
        c.clamped_inputs,
        c.model_faults,
        c.jitter_drops
    );
    let b = &s.bus;
    println!(
        "  bus: tx {} rx {} (remote {}, error frames {}) tx dropped {} kernel rx drops {} errors: bus-off {} no-ack {} protocol {} controller {} reopens {}",
        b.tx_frames,
        b.rx_frames,
        b.rx_remote,
        b.rx_error_frames,
        b.tx_dropped,
        b.kernel_drops,
        b.err_bus_off,
        b.err_no_ack,
        b.err_protocol,
        b.err_controller,
        b.reopens
    );
    if let Some(c) = b.controller {
        println!(
            "  controller {} at the end, {} state changes",
            c.name(),
            b.controller_changes
        );
    }
    let drops: Vec<String> = s
        .tx_drops
        .iter()
        .filter(|d| d.1 > 0)
        .map(|(m, n)| format!("{m} {n}"))
        .collect();
    if !drops.is_empty() {
        println!(
            "  frames not sent (a full transmit queue or a failed bus): {}",
            drops.join(", ")
        );
    }
}
