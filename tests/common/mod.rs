//! A test rig: the emulator from `config/hil.toml` on the in-process bus with a mock clock,
//! and a rig node that speaks the other side of `dbc/leafhil.dbc`.
#![allow(dead_code)]

use std::path::Path;

use leafhil::can::sim;
use leafhil::can::{Bus, Frame};
use leafhil::config;
use leafhil::config::hil::HilConfig;
use leafhil::model::Model;
use leafhil::replay::rig::RigPlayer;
use leafhil::rt::MockClock;
use leafhil::rt::hil::{Hil, LoopSettings};

/// The rig of a HIL config on the test's bus node: leafhil's own rig player
/// ([`RigPlayer`], the one `replay` and `run --rig` drive), stepped by hand so a test can
/// put the emulator's cycle between the rig's send and its read.
pub struct Rig {
    pub player: RigPlayer,
    /// Command port names (the model's inputs), in port order.
    inputs: Vec<String>,
    /// Feedback port names (the model's outputs), in port order.
    outputs: Vec<String>,
}

impl Rig {
    /// The rig side of `hil` for `model`'s ports on `node`.
    pub fn new(hil: &HilConfig, model: &dyn Model, node: Box<dyn Bus>) -> Self {
        let owned = |v: Vec<&str>| v.into_iter().map(String::from).collect();
        Self {
            player: RigPlayer::for_hil(hil, model, node).unwrap(),
            inputs: owned(model.input_names()),
            outputs: owned(model.output_names()),
        }
    }

    /// Sets a command port (an emulator input: `z.z_mm`, `brake.fx_n`).
    pub fn set(&mut self, port: &str, v: f64) {
        let i = self.inputs.iter().position(|n| n == port);
        self.player.cmd[i.unwrap_or_else(|| panic!("no command port {port}"))] = v;
    }

    /// The last decoded feedback port (an emulator output: `z.fz_n`), or the emulator's
    /// state code for `"state"`.
    pub fn get(&self, port: &str) -> f64 {
        if port == "state" {
            return self.player.watch.state.map_or(f64::NAN, |s| s as f64);
        }
        let i = self.outputs.iter().position(|n| n == port);
        self.player.fb[i.unwrap_or_else(|| panic!("no feedback port {port}"))]
    }

    /// Sends what is due this tick and closes it; a failed bus fails the test.
    pub fn send(&mut self) {
        let errors = self.player.bus_errors;
        self.player.send_due(0);
        assert_eq!(self.player.bus_errors, errors, "the rig's bus failed");
        self.player.end_tick();
    }

    /// Reads what the emulator sent.
    pub fn recv(&mut self) {
        self.player.drain(0);
    }

    /// Ticks sent so far.
    pub fn cycle(&self) -> u64 {
        self.player.tick
    }

    /// Frames received from the emulator so far.
    pub fn frames_seen(&self) -> u64 {
        self.player.frames_in
    }

    pub fn send_raw(&mut self, f: &Frame) {
        self.player.bus.send(f).unwrap();
    }
}

pub struct Bench {
    pub hil: Hil,
    pub rig: Rig,
    pub clock: MockClock,
}

pub fn model() -> Box<dyn Model> {
    config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model()
}

pub fn bench_with(model: Box<dyn Model>, tweak: impl FnOnce(&mut LoopSettings)) -> Bench {
    bench_clocked(|_| model, tweak)
}

/// As [`bench_with`], with the model built knowing the bench's mock clock.
pub fn bench_clocked(
    make: impl FnOnce(&MockClock) -> Box<dyn Model>,
    tweak: impl FnOnce(&mut LoopSettings),
) -> Bench {
    let clock = MockClock::new(1_000_000_000);
    let model = make(&clock);
    let h = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let period = model.step_ns();
    let map = h.emulator_map(model.as_ref(), period).unwrap();
    let mut nodes = sim::bus(2, 4096);
    let rig = Rig::new(&h, model.as_ref(), Box::new(nodes.pop().unwrap()));
    let emu = nodes.pop().unwrap();
    let mut set = h.loop_settings(period);
    tweak(&mut set);
    let hil = Hil::new(model, map, Box::new(emu), Box::new(clock.clone()), set);
    Bench { hil, rig, clock }
}

/// The bench on given buses (two sockets on vcan0, say).
pub fn bench_on(emu: Box<dyn Bus>, rig: Box<dyn Bus>) -> Bench {
    bench_on_config(Path::new("config/hil.toml"), emu, rig)
}

/// As [`bench_on`] under another HIL config of the rig spring on leafhil's DBC.
pub fn bench_on_config(hil_path: &Path, emu: Box<dyn Bus>, rig: Box<dyn Bus>) -> Bench {
    let clock = MockClock::new(1_000_000_000);
    let model = model();
    let h = config::hil::load(hil_path).unwrap();
    let period = model.step_ns();
    let map = h.emulator_map(model.as_ref(), period).unwrap();
    let rig = Rig::new(&h, model.as_ref(), rig);
    let hil = Hil::new(
        model,
        map,
        emu,
        Box::new(clock.clone()),
        h.loop_settings(period),
    );
    Bench { hil, rig, clock }
}

pub fn bench() -> Bench {
    bench_with(model(), |_| {})
}

impl Bench {
    /// One rig cycle then one emulator cycle, then the rig reads the answer.
    pub fn step(&mut self) -> leafhil::rt::status::CycleRecord {
        self.rig.send();
        let r = self.hil.cycle();
        self.rig.recv();
        r
    }
}

/// A HIL config's model (with its config text, for records) and a shipped load case
/// (`K1` … `K8`) on the model's command ports.
pub fn model_and_case(
    hil_path: &str,
    case: &str,
) -> (
    config::hil::HilConfig,
    Box<dyn Model>,
    String,
    leafhil::replay::loadcase::LoadCase,
) {
    let hil = config::hil::load(Path::new(hil_path)).unwrap();
    let text = std::fs::read_to_string(&hil.model_path).unwrap();
    let model = config::parse(&hil.model_path, &text).unwrap().into_model();
    let lc = leafhil::replay::loadcase::LoadCase::load(
        Path::new(&format!("config/loadcases/{case}.toml")),
        &model.input_defaults(),
        model.step_ns() as f64 * 1e-9,
    )
    .unwrap();
    (hil, model, text, lc)
}

/// `leafhil ARGS…` to its end: (success, stdout, stderr).
pub fn leafhil(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// A child process that dies with its test: killed (SIGKILL) and reaped when the guard drops,
/// however the test ends — a failed assertion included — so one failure stays one failure and
/// no process of a finished test is left sending on a shared bus.
pub struct ChildGuard(Option<std::process::Child>);

impl ChildGuard {
    /// Spawns `cmd` under the guard.
    pub fn spawn(cmd: &mut std::process::Command) -> Self {
        Self(Some(
            cmd.spawn()
                .unwrap_or_else(|e| panic!("spawning {cmd:?}: {e}")),
        ))
    }

    /// The child, still running or not yet reaped.
    pub fn child(&mut self) -> &mut std::process::Child {
        self.0
            .as_mut()
            .expect("a guarded child is present until waited for")
    }

    /// Its process ID.
    pub fn id(&self) -> u32 {
        self.0.as_ref().map_or(0, std::process::Child::id)
    }

    /// Sends it `sig` (SIGINT: the operator's Ctrl-C).
    pub fn signal(&self, sig: libc::c_int) {
        if let Some(c) = &self.0 {
            let pid = i32::try_from(c.id()).expect("a PID fits i32");
            // SAFETY: signalling our own, not yet reaped child by its PID.
            unsafe {
                libc::kill(pid, sig);
            }
        }
    }

    /// Waits for its exit, at most `limit`; past it the child is killed and the test fails
    /// with the limit named (a hung child must not hang the suite).
    pub fn wait_within(&mut self, limit: std::time::Duration) -> std::process::ExitStatus {
        // Past the limit the panic unwinds through the guard's owner: Drop kills and reaps.
        self.exit_within(limit)
            .unwrap_or_else(|| panic!("a child did not exit within {limit:?}: killed"))
    }

    /// SIGINT, then up to `grace` for it to exit, then SIGKILL: never panics, so it may run
    /// in a `Drop`. Returns its exit status if it exited on the SIGINT.
    pub fn interrupt_or_kill(
        &mut self,
        grace: std::time::Duration,
    ) -> Option<std::process::ExitStatus> {
        self.signal(libc::SIGINT);
        self.exit_within(grace) // if None, Drop kills and reaps it
    }

    /// Its exit status if it exits within `limit` (then reaped and out of the guard).
    fn exit_within(&mut self, limit: std::time::Duration) -> Option<std::process::ExitStatus> {
        let nap = std::time::Duration::from_millis(10);
        let mut waited = std::time::Duration::ZERO;
        loop {
            if let Ok(Some(st)) = self.0.as_mut()?.try_wait() {
                self.0 = None;
                return Some(st);
            }
            if waited >= limit {
                return None;
            }
            std::thread::sleep(nap);
            waited += nap;
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// What [`output_within`] gives: exit status, stdout and stderr.
pub struct Output {
    /// Its exit status.
    pub status: std::process::ExitStatus,
    /// All it wrote to stdout.
    pub stdout: String,
    /// All it wrote to stderr.
    pub stderr: String,
}

/// Runs `cmd` to its end as [`std::process::Command::output`] does, but under a
/// [`ChildGuard`] with a generous limit (`LIMIT_S`): a child that hangs is killed, and the
/// panic says what it had printed.
pub fn output_within(cmd: &mut std::process::Command) -> Output {
    use std::process::Stdio;
    const LIMIT_S: u64 = 600;
    let mut g = ChildGuard::spawn(cmd.stdout(Stdio::piped()).stderr(Stdio::piped()));
    let drain = |r: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut s = Vec::new();
            if let Some(mut r) = r {
                let _ = r.read_to_end(&mut s);
            }
            String::from_utf8_lossy(&s).into_owned()
        })
    };
    let out = drain(g.child().stdout.take().map(|r| Box::new(r) as _));
    let err = drain(g.child().stderr.take().map(|r| Box::new(r) as _));
    let status = g.wait_within(std::time::Duration::from_secs(LIMIT_S));
    Output {
        status,
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
    }
}

/// A `leafhil run` in the background; killed and reaped if the test ends before
/// [`Running::stop`].
pub struct Running {
    child: ChildGuard,
    /// Its first stderr line.
    pub first: String,
    rest: std::thread::JoinHandle<String>,
}

/// Starts `leafhil run ARGS…` and returns once it printed its first stderr line, which comes
/// after its socket is open: only then may a peer start, however slowly a loaded machine
/// starts the process (no sleep-and-hope).
pub fn spawn_run(args: &[&str]) -> Running {
    use std::process::{Command, Stdio};
    let mut child = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_leafhil"))
            .arg("run")
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let mut err = std::io::BufReader::new(child.child().stderr.take().unwrap());
    let mut first = String::new();
    std::io::BufRead::read_line(&mut err, &mut first).unwrap();
    assert!(first.starts_with("leafhil run:"), "{first}");
    let rest = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut err, &mut s);
        s
    });
    Running { child, first, rest }
}

/// `leafhil run --config CONFIG --iface vcan0` (no real-time set-up, at most 120 s),
/// recording into `record`: the emulator side of a vcan test.
pub fn spawn_run_on_vcan0(config: &str, record: &Path) -> Running {
    spawn_run(&[
        "--config",
        config,
        "--iface",
        "vcan0",
        "--no-rt",
        "--quiet",
        "--duration",
        "120",
        "--record",
        record.to_str().unwrap(),
    ])
}

impl Running {
    /// Stops it as an operator would (SIGINT) and asserts it exited cleanly; returns all its
    /// stderr.
    pub fn stop(self) -> String {
        let Running {
            mut child,
            first,
            rest,
        } = self;
        child.signal(libc::SIGINT);
        let status = child.wait_within(std::time::Duration::from_secs(60));
        let stderr = format!("{first}{}", rest.join().unwrap());
        assert!(status.success(), "{stderr}");
        stderr
    }
}

/// Spawns `cmd` (its stderr piped) and reads its stderr until a line starting with `prefix`
/// (at most `lines` lines); the rest of stderr is drained on a thread so the child never
/// blocks on it. Returns the guard and the line.
pub fn spawn_until_line(
    cmd: &mut std::process::Command,
    prefix: &str,
    lines: usize,
) -> (ChildGuard, String) {
    let (child, line, _) = spawn_until_line_with_rest(cmd, prefix, lines);
    (child, line)
}

/// [`spawn_until_line`], and the rest of the child's stderr once it ends (its summary).
pub fn spawn_until_line_with_rest(
    cmd: &mut std::process::Command,
    prefix: &str,
    lines: usize,
) -> (ChildGuard, String, std::thread::JoinHandle<String>) {
    use std::io::{BufRead, Read};
    let mut child = ChildGuard::spawn(cmd.stderr(std::process::Stdio::piped()));
    let mut err = std::io::BufReader::new(child.child().stderr.take().unwrap());
    let mut line = String::new();
    for _ in 0..lines {
        line.clear();
        err.read_line(&mut line).unwrap();
        if line.starts_with(prefix) {
            break;
        }
    }
    let rest = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    (child, line, rest)
}

/// `loop.csv` of a record: each row's `t_ns`, `cycle` and its input and output columns as
/// IEEE 754 bits, in port order.
pub fn loop_rows(dir: &Path) -> Vec<(u64, u64, Vec<u64>)> {
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let ports: Vec<usize> = (0..head.len())
        .filter(|&i| head[i].starts_with("in:") || head[i].starts_with("out:"))
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let bits = ports
                .iter()
                .map(|&i| f[i].parse::<f64>().unwrap().to_bits())
                .collect();
            (f[1].parse().unwrap(), f[0].parse().unwrap(), bits)
        })
        .collect()
}

/// The named columns of a record's `loop.csv` (`out:compensation.delay_ms`), row by row.
#[allow(dead_code)]
pub fn loop_columns(dir: &Path, names: &[&str]) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at: Vec<usize> = names
        .iter()
        .map(|n| {
            head.iter()
                .position(|h| h == n)
                .unwrap_or_else(|| panic!("no {n}"))
        })
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            at.iter().map(|&i| f[i].parse().unwrap()).collect()
        })
        .collect()
}

/// What `tools/xcp_daq.py` measured (its JSON) against the record in `rec`: every sample at
/// a row's `t_ns` (anchored by the first DTO's own timestamp), its values those of the row's
/// ports bit for bit (`columns`: which of the row's input-then-output columns, if not all), and every row from the first sample to the last whose cycle
/// is a multiple of `every` there once, in order; the decimated list's cycle counter in steps
/// of ten. Returns the samples checked.
pub fn daq_matches_record(v: &serde_json::Value, rec: &Path, every: u64) -> usize {
    let rows = loop_rows(rec);
    let by_t: std::collections::HashMap<u64, usize> =
        rows.iter().enumerate().map(|(i, r)| (r.0, i)).collect();
    let t0 = v["first_raw_us"].as_u64().expect("a first DTO") * 1000;
    let picks: Vec<usize> = v["columns"]
        .as_array()
        .map(|c| {
            c.iter()
                .map(|x| usize::try_from(x.as_u64().unwrap()).unwrap())
                .collect()
        })
        .unwrap_or_default();
    let samples = v["ports"].as_array().unwrap();
    assert!(!samples.is_empty(), "no samples");
    let mut at = Vec::new();
    for s in samples {
        let t = t0 + s[0].as_u64().unwrap();
        let i = *by_t
            .get(&t)
            .unwrap_or_else(|| panic!("no loop.csv row at t_ns {t}"));
        let bits: Vec<u64> = s[1]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b.as_u64().unwrap())
            .collect();
        let want: Vec<u64> = if picks.is_empty() {
            rows[i].2.clone()
        } else {
            picks.iter().map(|&c| rows[i].2[c]).collect()
        };
        assert_eq!(bits, want, "the sample at t_ns {t}");
        at.push(i);
    }
    let (first, last) = (at[0], *at.last().unwrap());
    let expected: Vec<usize> = (first..=last)
        .filter(|&i| rows[i].1.is_multiple_of(every))
        .collect();
    assert_eq!(
        at, expected,
        "every cycle (every {every}th) from the first sample to the last, once, in order"
    );
    let dec: Vec<u64> = v["decimated"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| leafhil::num::saturating_u64(f64::from_bits(s[1].as_u64().unwrap())))
        .collect();
    assert!(!dec.is_empty() && dec[0].is_multiple_of(10), "{dec:?}");
    assert!(
        dec.windows(2).all(|w| (w[1] + 65536 - w[0]) % 65536 == 10),
        "{dec:?}"
    );
    samples.len()
}

/// The shipped HIL config with its model and DBC as absolute paths and `tables` (TOML)
/// inserted before its `[watchdog]`, written as `dir/name`; its path.
pub fn hil_config_with(dir: &Path, name: &str, tables: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let root = std::env::current_dir().unwrap();
    let text = std::fs::read_to_string("config/hil.toml")
        .unwrap()
        .replace(
            "model = \"rig_spring.toml\"",
            &format!("model = {:?}", root.join("config/rig_spring.toml")),
        )
        .replace(
            "dbc = \"../dbc/leafhil.dbc\"",
            &format!("dbc = {:?}", root.join("dbc/leafhil.dbc")),
        )
        .replace("[watchdog]", &format!("{tables}\n\n[watchdog]"));
    assert!(text.contains(tables));
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// One side of the rig record in `dir` exported as text (candump or ASC) through a file
/// beside it: (the text, the frames).
#[allow(dead_code)]
pub fn export_text(
    dir: &Path,
    side: leafhil::replay::record::Side,
    iface: Option<&str>,
    format: leafhil::replay::export::Format,
) -> (String, usize) {
    let out = dir.join(format!("export-{}.txt", std::process::id()));
    let n = leafhil::replay::export::export(dir, side, iface, format, &out, &mut |_, _| {})
        .unwrap()
        .frames;
    let text = std::fs::read_to_string(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    (text, n)
}

/// A scratch folder under the build's temporary directory, removed with everything in it
/// when the guard drops, however the test ends.
#[allow(dead_code)]
pub struct Scratch(pub std::path::PathBuf);

#[allow(dead_code)]
impl Scratch {
    /// `CARGO_TARGET_TMPDIR/<name>-<pid>`, empty.
    pub fn new(name: &str) -> Self {
        let d = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
    /// A path inside it.
    pub fn p(&self, f: &str) -> std::path::PathBuf {
        self.0.join(f)
    }
    /// A path inside it, as text for a command line.
    pub fn s(&self, f: &str) -> String {
        self.p(f).display().to_string()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Load case `case` replayed through the whole stack on a spring given as config text
/// (`spring.toml` in `s`), with the shipped HIL config's bindings, recorded into
/// `s/rec/<case's name>/`. Panics with the command's error if the replay fails.
#[allow(dead_code)]
pub fn record_case_on(s: &Scratch, spring_text: &str, case: &str) {
    std::fs::write(s.p("spring.toml"), spring_text).unwrap();
    let hil = std::fs::read_to_string(hil_config_with(&s.0, "hil0.toml", ""))
        .unwrap()
        .replace(
            &format!(
                "{:?}",
                std::env::current_dir()
                    .unwrap()
                    .join("config/rig_spring.toml")
            ),
            &format!("{:?}", s.p("spring.toml")),
        );
    assert!(hil.contains("spring.toml"), "{hil}");
    std::fs::write(s.p("hil.toml"), hil).unwrap();
    let (ok, _, err) = leafhil(&[
        "replay",
        case,
        "--config",
        &s.s("hil.toml"),
        "--record",
        &s.s("rec"),
        "--quiet",
    ]);
    assert!(ok, "{err}");
}
