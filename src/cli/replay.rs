//! `leafhil replay LOADCASE|TRACE… [--all] --iface sim|vcan0 [--record DIR]` and
//! `leafhil verify RECORD`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use leafhil::config;
use leafhil::replay::record;
use leafhil::replay::rig::Stimulus;
use leafhil::replay::session::{self, CaseStats};
use leafhil::rt::status::State;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Load cases (`.toml`), CSV traces (`.csv`), CAN logs (candump `.log`, Vector `.asc`
    /// and `.blf`) or RPC-III time histories (`.rsp`, `.drv`, `.tim`, `.rpc`).
    pub cases: Vec<PathBuf>,
    /// RPC-III: a channel map (TOML `[[channel]]` tables: `rpc` or `name`, `port`, `unit`,
    /// `scale`, `offset`); without one, channels bind to the ports they are named after.
    #[arg(long, value_name = "MAP.toml")]
    pub rpc_map: Option<PathBuf>,
    /// All of K1–K8 (`config/loadcases/K*.toml`).
    #[arg(long)]
    pub all: bool,
    #[arg(long, default_value = "config/hil.toml")]
    pub config: PathBuf,
    /// `sim`: the whole stack in this process, faster than real time. Any other name: play
    /// the rig in real time on that interface against an emulator running elsewhere.
    #[arg(long, default_value = "sim")]
    pub iface: String,
    /// Record every case into DIR/<case>/ (loop record, candump log, CSV); with `sim` each
    /// loop record is verified at once.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// With `--record` (and `sim`): also write each case's record as `record.mf4` (ASAM MDF
    /// 4: the loop, its events, the rig's bus log), as `leafhil export --format mf4` would.
    #[arg(long, requires = "record")]
    pub mf4: bool,
    /// The interface name recorded `bus.log`s carry, so `canplayer -I` plays them as they
    /// are (default: the `--iface` name; `vcan0` for `sim`).
    #[arg(long)]
    pub log_iface: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// With a real-time `--iface`: serve a read-only console of the rig's side on ADDR
    /// (default 127.0.0.1:8080): its commands, the emulator's answers as decoded, the
    /// emulator's state as its frames report it.
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8080", value_name = "ADDR")]
    pub ui: Option<String>,
    #[command(flatten)]
    pub link: crate::cli::link::LinkArgs,
}

#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// A record folder (with loop.csv), or a folder of them.
    pub record: PathBuf,
}

/// The stimulus `path` plays, with what a person should hear about it said on stderr.
fn stimulus(
    path: &Path,
    hil: &config::hil::HilConfig,
    model: &dyn leafhil::model::Model,
    model_text: &str,
    rpc_map: Option<&Path>,
) -> anyhow::Result<(Box<dyn Stimulus>, u64)> {
    let o = leafhil::replay::stimulus::open(path, hil, model, model_text, rpc_map)?;
    for n in &o.notes {
        eprintln!("{n}");
    }
    Ok((o.stim, o.ticks))
}

pub fn case_list(a: &ReplayArgs) -> anyhow::Result<Vec<PathBuf>> {
    let mut cases = a.cases.clone();
    if a.all {
        for k in 1..=8 {
            cases.push(PathBuf::from(format!("config/loadcases/K{k}.toml")));
        }
    }
    if cases.is_empty() {
        bail!("nothing to replay: name load cases or traces, or pass --all");
    }
    Ok(cases)
}

/// The rig side's console: read-only, its ports the model's (commands in, answers out).
fn rig_console(
    addr: &str,
    hil: &config::hil::HilConfig,
    model: &dyn leafhil::model::Model,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<(leafhil::rt::tap::TapWriter, crate::cli::ui::Console)> {
    let period = model.step_ns();
    let every = (20_000_000 / period).max(1);
    let (w, r) = leafhil::rt::tap::tap(model.inputs().len(), model.outputs().len(), 0, every);
    let rig_map = hil.rig_map(model, period)?;
    let meta = crate::cli::ui::UiMeta {
        tunables: Vec::new(),
        ..crate::cli::ui::UiMeta::of(
            format!("rig side of {}", hil.model_path.display()),
            model,
            &rig_map,
            hil,
            every,
        )
    };
    // Nothing on the rig side takes changes: the console is read-only, the channels idle.
    let (ttx, _) = leafhil::rt::requests::tune_channel();
    let (ftx, _) = leafhil::rt::fault::fault_channel();
    let ((stx, _), (_, rrx)) = leafhil::rt::requests::swap_channels();
    let swaps = crate::cli::ui::Swaps {
        tx: stx,
        retired: rrx,
    };
    let tuner = leafhil::rt::requests::Tuner::new(ttx, Vec::new());
    let reader = std::sync::Arc::new(std::sync::Mutex::new(r));
    let clients = leafhil::rt::LoopClients {
        reader,
        tuner,
        loop_cpu: None,
        stop,
    };
    let c = crate::cli::ui::start((addr, true), clients, ftx, swaps, meta)?;
    eprintln!("leafhil ui: http://{}/ (read-only: the rig side)", c.addr);
    Ok((w, c))
}

/// A case's progress bar (hidden when `quiet`), `ticks` long.
fn progress_bar(name: &str, ticks: u64, quiet: bool) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(ticks)
    };
    bar.set_style(
        ProgressStyle::with_template("{prefix:>4} [{bar:40}] {msg} {pos}/{len} ms")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(name.to_string());
    bar
}

/// The rig player's tick `k` on the rig side's console.
fn publish_rig(w: &mut leafhil::rt::tap::TapWriter, k: u64, rig: &leafhil::replay::rig::RigPlayer) {
    w.publish(|s| {
        s.cycle = k;
        s.t_ns = leafhil::num::saturating_u64(k as f64 * rig.dt * 1e9);
        // A code no state has reads as FAULT, never as a benign state.
        s.state = rig
            .watch
            .state
            .map_or(State::Init, |c| State::from_code(c).unwrap_or(State::Fault));
        s.fault_reason = rig.watch.fault_reason().unwrap_or_default();
        leafhil::rt::tap::copy_into(&mut s.inputs, &rig.cmd);
        leafhil::rt::tap::copy_into(&mut s.outputs, &rig.fb);
    });
}

/// A case's record in `d` exported as `record.mf4` beside it.
fn write_mf4(d: &Path) -> anyhow::Result<()> {
    let e = leafhil::replay::export::mf4::export_mf4(d, &d.join("record.mf4"), &mut |_, _| {})?;
    eprintln!(
        "{}: {} cycles, {} events, {} frames (MDF 4.10)",
        d.join("record.mf4").display(),
        e.cycles,
        e.events,
        e.frames
    );
    Ok(())
}

/// The rig's console, where `--ui` asks for one.
type RigConsole = Option<(leafhil::rt::tap::TapWriter, crate::cli::ui::Console)>;

/// Before the first case: the link's preflight on a kernel interface, the stop flag that
/// SIGINT and SIGTERM set, and the rig side's console if `--ui` asks for one.
fn prepare(
    a: &ReplayArgs,
    hil: &config::hil::HilConfig,
    model_text: &str,
) -> anyhow::Result<(Arc<AtomicBool>, RigConsole)> {
    if a.iface != "sim" {
        // The rig side's link: what the rig player sends must fit it.
        let model = config::parse(&hil.model_path, model_text)?.into_model();
        let rig_map = hil.rig_map(model.as_ref(), model.step_ns())?;
        let need = crate::cli::link::need(hil, &rig_map, model.step_ns());
        crate::cli::link::preflight(&a.iface, &need, a.link)?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, std::sync::atomic::Ordering::SeqCst))
            .context("installing the signal handler")?;
    }
    let mut console = None;
    if let Some(addr) = &a.ui {
        if a.iface == "sim" {
            bail!(
                "--ui watches a real-time rig: give --iface (vcan0, can0); a `sim` replay runs faster than real time"
            );
        }
        let model = config::parse(&hil.model_path, model_text)?.into_model();
        console = Some(rig_console(addr, hil, model.as_ref(), stop.clone())?);
    }
    Ok((stop, console))
}

pub fn run(a: ReplayArgs) -> anyhow::Result<()> {
    let hil = config::hil::load(&a.config)?;
    // What records store: an assembly with its parts inlined, so a record verifies alone.
    let model_text = hil.model_text()?;
    let (stop, mut console) = prepare(&a, &hil, &model_text)?;
    let mut results: Vec<CaseStats> = Vec::new();
    // A sim replay's bus log names the interface a candump of it would replay on.
    let log_iface = a
        .log_iface
        .clone()
        .unwrap_or_else(|| match a.iface.as_str() {
            "sim" => "vcan0".into(),
            other => other.to_string(),
        });
    let mut used_names: Vec<String> = Vec::new();
    for path in case_list(&a)? {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        let model = config::parse(&hil.model_path, &model_text)?.into_model();
        let (mut stim, ticks) = stimulus(
            &path,
            &hil,
            model.as_ref(),
            &model_text,
            a.rpc_map.as_deref(),
        )?;
        let name = session::unique_name(
            &mut used_names,
            &path
                .file_stem()
                .map_or("case".into(), |s| s.to_string_lossy().to_string()),
        );
        let dir = a.record.as_ref().map(|d| d.join(&name));
        let bar = progress_bar(&name, ticks, a.quiet);
        let tick = |k: u64| {
            if k.is_multiple_of(100) {
                bar.set_position(k);
                bar.set_message(format!("t={:.1} s", k as f64 * 1e-3));
            }
        };
        let case = session::Case {
            name: &name,
            stim: stim.as_mut(),
            ticks,
            record: dir.as_deref().map(|d| session::RecordTo {
                dir: d,
                log_iface: &log_iface,
                epoch_ns: session::wall_clock_ns(),
            }),
        };
        let s = if a.iface == "sim" {
            session::run_sim_until(&hil, model, &model_text, case, &stop, |k, _| tick(k))?
        } else {
            let fd = hil.rig_map(model.as_ref(), model.step_ns())?.needs_fd();
            let bus = leafhil::can::open_bus(&a.iface, fd)?;
            let tap = &mut console;
            session::run_rig_realtime(&hil, model.as_ref(), case, bus, &stop, |k, rig| {
                tick(k);
                if let Some((w, _)) = tap.as_mut().filter(|(w, _)| w.due(k)) {
                    publish_rig(w, k, rig);
                }
            })?
        };
        bar.finish_and_clear();
        // A sim case's loop record is there now; a real-time one's is the emulator's.
        if let Some(d) = dir
            .as_deref()
            .filter(|d| a.mf4 && d.join("loop.csv").exists())
        {
            write_mf4(d)?;
        }
        results.push(s);
    }
    print_table(&results);
    if let Some((_, c)) = console {
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        c.join();
    }
    conclude(a.record.as_deref(), &results)
}

/// The run's end: `summary.json` beside the records in `record`, and an error naming every
/// case that failed.
fn conclude(record: Option<&Path>, results: &[CaseStats]) -> anyhow::Result<()> {
    if let Some(d) = record {
        std::fs::write(
            d.join("summary.json"),
            serde_json::to_string_pretty(&results)?,
        )?;
        println!("records in {}", d.display());
    }
    let failures: Vec<String> = results.iter().filter_map(CaseStats::failure).collect();
    if !failures.is_empty() {
        bail!("{}", failures.join("; "));
    }
    Ok(())
}

pub fn print_table(rs: &[CaseStats]) {
    println!(
        "{:<5} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>13} {:>6} {:>6} {:>9} {:>8}",
        "case",
        "s",
        "Fz min N",
        "Fz max N",
        "|Fx| N",
        "windup",
        "y mm",
        "rate",
        "hyst J",
        "S-bump",
        "equalizer",
        "bad",
        "faults",
        "clamp i/o",
        "state"
    );
    for s in rs {
        println!(
            "{:<5} {} {:>6} {:>6} {:>9} {:>8}{}",
            s.name,
            s.cells()
                .iter()
                .zip([7, 9, 9, 9, 9, 9, 9, 8, 8, 13])
                .map(|(c, w)| format!("{c:>w$}"))
                .collect::<Vec<_>>()
                .join(" "),
            s.bad_frames,
            s.model_faults,
            format!("{}/{}", s.clamped_inputs, s.clamped_outputs),
            s.final_state,
            match (s.verified, s.stopped) {
                (_, true) => "  STOPPED",
                (Some(true), _) => "  verified",
                (Some(false), _) => "  NOT VERIFIED",
                (None, _) => "",
            }
        );
    }
    println!(
        "(windup: range in mrad; y: lateral range; rate: least-squares dFz/dz in N/mm; hyst: ∮Fz dz;\n faults: model steps that failed; clamp i/o: inputs clamped to the DBC range / cycles with a sent value clamped)"
    );
    for r in rs {
        if let Some(t) = &r.round_trip {
            println!(
                "{}: round trip command → force {} commands: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms{}",
                r.name,
                t.count,
                t.p50_us * 1e-3,
                t.p99_us * 1e-3,
                t.max_us * 1e-3,
                if t.unmatched > 0 {
                    format!(" ({} answers unmatched)", t.unmatched)
                } else {
                    String::new()
                }
            );
        }
        if let Some(e) = &r.closed_loop {
            println!("{}: {}", r.name, closed_loop_line(e));
        }
    }
}

/// A closed loop's figures in a line: the energy the rig recorded and the spring's own per
/// cycle, what the loop added, and whether the motion grew.
fn closed_loop_line(e: &leafhil::model::closed_loop::LoopEnergy) -> String {
    if let Some(t) = e.diverged_at_s {
        return format!(
            "closed loop DIVERGED at {t:.3} s: the motion grew past a metre (the loop fed the \
             mass; compensate the delay: docs/rig.md)"
        );
    }
    let motion = if e.stable() {
        format!("stable ({:.2} → {:.2} mm)", e.peak_mm.0, e.peak_mm.1)
    } else {
        format!("GROWING ({:.2} → {:.2} mm)", e.peak_mm.0, e.peak_mm.1)
    };
    format!(
        "closed loop over {} cycles: the rig recorded {:.3} J a cycle, the spring's own {:.3} J; \
         the loop added {:+.3} J ({:+.1} % of the spring's); motion {motion}",
        e.cycles,
        e.rig_j,
        e.spring_j,
        e.added_j,
        100.0 * e.added_share()
    )
}

pub fn verify(a: VerifyArgs) -> anyhow::Result<()> {
    let dirs: Vec<PathBuf> = if a.record.join("loop.csv").exists() {
        vec![a.record.clone()]
    } else {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&a.record)
            .with_context(|| format!("reading {}", a.record.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("loop.csv").exists())
            .collect();
        v.sort();
        v
    };
    if dirs.is_empty() {
        bail!("{}: no loop record (loop.csv) here", a.record.display());
    }
    let mut failed = false;
    let mut killed = 0;
    for d in dirs {
        let v = record::verify(&d)?;
        match v.first_mismatch {
            None if v.killed.is_some() => {
                killed += 1;
                println!("{}: {}", d.display(), killed_line(&v));
            }
            None => println!(
                "{}: {} cycles, every output bit-identical",
                d.display(),
                v.cycles
            ),
            Some(m) => {
                failed = true;
                println!(
                    "{}: differs at cycle {}, output {}: recorded {:?}, recomputed {:?}",
                    d.display(),
                    m.cycle,
                    m.output,
                    m.recorded,
                    m.recomputed
                );
            }
        }
    }
    if failed {
        bail!("verification failed");
    }
    if killed > 0 {
        return Err(crate::cli::Status {
            code: crate::cli::EXIT_KILLED_VERIFIED,
            message: format!(
                "{killed} record(s) of a killed run: verified up to the last whole row, not finalised"
            ),
        }
        .into());
    }
    Ok(())
}

/// A killed run's verification in a line: where it was cut, how much verified, the torn row.
fn killed_line(v: &record::Verified) -> String {
    let Some(k) = &v.killed else {
        return String::new();
    };
    let at = k
        .last_cycle
        .map_or("before its first whole row".to_string(), |c| {
            format!("at cycle {c}")
        });
    let torn = k.torn.as_ref().map_or(String::new(), |t| {
        format!("; loop.csv line {} is torn, left out: {}", t.line, t.reason)
    });
    let synced = k.synced_rows.map_or(String::new(), |n| {
        format!(" (its last checkpoint had synced {n} of them to the disk)")
    });
    format!(
        "killed {at}: {} rows verified bit for bit, every output{synced}; the run was not \
         finalised{torn}",
        v.cycles
    )
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A record folder (from `replay --record` or `run --record`).
    pub record: PathBuf,
    /// Where to write the PNG/SVG plots, index.html and summary.md.
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
}

pub fn report(a: ReportArgs) -> anyhow::Result<()> {
    let stats = crate::cli::report::write(&a.record, &a.out)?;
    print_table(&stats);
    println!("report: {}", a.out.join("index.html").display());
    Ok(())
}
