//! The whole emulator cycle and how the step scales. `cargo bench --bench cycle`.
//!
//! - `cycle_shipped`: one `Hil::cycle` of the shipped set-up on the in-process bus in RUN —
//!   drain the rig's frames, E2E, decode, the spring step, encode and send — timed alone (the
//!   rig's own encode and read are outside the timed part; each sample adds one clock read,
//!   some 20 ns).
//! - `cycle_shipped_tapped`: the same with the console's tap publishing a snapshot every
//!   cycle (the worst case: `run --ui` publishes every 20th) — what the console costs the loop.
//! - `cycle_shipped_daq`: the same with the XCP DAQ feed armed (a list running): every cycle
//!   written into the ring, drained between cycles as the XCP thread does — what DAQ costs
//!   the loop.
//! - `daq_dtos_all_outputs`: the XCP thread's side of one sample, a list of every output
//!   on the cycle event turned into its DTO (off the loop, timed for the record).
//! - `cycle_truck`: the same for the triple-axle truck (two springs and a bogie,
//!   `config/hil_truck.toml`): two 20-byte CAN FD frames with CRC-16 a cycle.
//! - `spring_step_elements_N`: the model step with N beam elements per half (the
//!   stiffness-based parabolic spring, no S-bump or leaf ends to force nodes).
//! - `assembly_step_N_springs`: an assembly of N shipped rig springs (1 … 64), the cost
//!   against the number of springs.
//! - `spring_step_shipped` (friction, the rear shackle's swing and three force-driven axes
//!   in the rig solve) and the same spring without friction. (Both eyes on shackles is not a
//!   spring the model accepts: with no fixed eye the rig holds it only through the brake
//!   axis.)

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use leafhil::config;
use leafhil::model::Model;

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "support/ripple.rs"]
mod ripple;

/// What rides on the loop beside the step.
#[derive(Clone, Copy, PartialEq)]
enum Rider {
    None,
    /// The console's tap, publishing every cycle, read every 20th.
    Tap,
    /// The DAQ feed armed, drained between cycles.
    Feed,
}

/// The sample layout of the shipped set-up.
fn layout(b: &common::Bench) -> leafhil::rt::feed::Layout {
    let m = b.hil.model();
    leafhil::rt::feed::Layout {
        inputs: m.inputs().len(),
        outputs: m.outputs().len(),
        runtime: leafhil::rt::hil::RUNTIME.len() + b.hil.map().rx_count(),
    }
}

/// Times `Hil::cycle` alone on the shipped set-up in RUN, the rig's ripple outside the timing,
/// with `rider` on the loop.
fn shipped(c: &mut Criterion, name: &str, rider: Rider) {
    let mut b = common::bench();
    let mut reader = None;
    let mut feed = None;
    let l = layout(&b);
    match rider {
        Rider::None => {}
        Rider::Tap => {
            let (w, r) = leafhil::rt::tap::tap(l.inputs, l.outputs, l.runtime, 1);
            b.hil.set_tap(w);
            reader = Some(r);
        }
        Rider::Feed => {
            let (w, mut r) = leafhil::rt::feed::feed(l, 1000);
            r.arm(true);
            b.hil.set_feed(w);
            feed = Some(r);
        }
    }
    for _ in 0..400 {
        b.step();
    }
    assert_eq!(b.hil.state(), leafhil::rt::hil::State::Run);
    let mut k = 0u64;
    c.bench_function(name, |bench| {
        bench.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                k += 1;
                b.rig.set("z.z_mm", 20.0 + ((k % 64) as f64 - 32.0) * 0.05);
                b.rig.send();
                let t0 = Instant::now();
                black_box(b.hil.cycle());
                total += t0.elapsed();
                b.rig.recv();
                if let Some(r) = reader.as_mut().filter(|_| k.is_multiple_of(20)) {
                    black_box(r.latest().seq);
                }
                if let Some(f) = feed.as_mut() {
                    while let Some(s) = f.pop() {
                        black_box(s.values[0]);
                    }
                }
            }
            total
        })
    });
    assert_eq!(b.hil.counters().feed_drops, 0);
}

/// The XCP side of one sample: a list of every output on the cycle event, with timestamps,
/// turned into its DTO.
fn daq_dtos(c: &mut Criterion) {
    use leafhil::xcp::daq::{cmd, loop_events};
    use leafhil::xcp::memory::{LoopMemory, Region};
    use leafhil::xcp::protocol::{Slave, SlaveInfo};
    let b = common::bench();
    let l = layout(&b);
    let m = b.hil.model();
    let (_tw, tr) = leafhil::rt::tap::tap(l.inputs, l.outputs, l.runtime, 20);
    let (tx, _rx) = leafhil::rt::requests::tune_channel();
    let tuner = leafhil::rt::requests::Tuner::new(tx, m.tunables());
    let (_fw, fr) = leafhil::rt::feed::feed(l, 1);
    let reader = std::sync::Arc::new(std::sync::Mutex::new(tr));
    let mut mem = LoopMemory::new(reader, tuner, Vec::new(), true).with_daq(l, fr.clock());
    let mut slave = Slave::new(
        SlaveInfo::plain(255, 1400, loop_events(1_000_000)),
        Box::new(|_: &mut [u8]| true),
    );
    let n = u8::try_from(l.outputs).unwrap();
    let base = Region::Outputs.address(0).unwrap();
    let mut setup: Vec<Vec<u8>> = vec![
        vec![0xFF, 0],
        vec![cmd::ALLOC_DAQ, 0, 1, 0],
        vec![cmd::ALLOC_ODT, 0, 0, 0, 1],
        vec![cmd::ALLOC_ODT_ENTRY, 0, 0, 0, 0, n],
        vec![cmd::SET_DAQ_PTR, 0, 0, 0, 0, 0],
    ];
    for i in 0..u32::from(n) {
        let mut w = vec![cmd::WRITE_DAQ, 0xFF, 8, 0];
        w.extend_from_slice(&(base + 8 * i).to_le_bytes());
        setup.push(w);
    }
    setup.push(vec![cmd::SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0]);
    setup.push(vec![cmd::START_STOP_DAQ_LIST, 1, 0, 0]);
    let mut res = Vec::new();
    for p in &setup {
        assert!(slave.handle(p, &mut mem, &mut res) && res[0] == 0xFF);
    }
    let values: Vec<f64> = (0..l.width()).map(|i| i as f64 * 1.25).collect();
    let mut wire = Vec::with_capacity(4096);
    let mut cycle = 0u64;
    c.bench_function("daq_dtos_all_outputs", |bench| {
        bench.iter(|| {
            cycle += 1;
            wire.clear();
            let s = leafhil::rt::feed::Sample {
                cycle,
                t_ns: cycle * 1_000_000,
                values: &values,
            };
            slave.daq_sample(&s, &mut |d| wire.extend_from_slice(d));
            black_box(wire.len())
        })
    });
}

fn cycle(c: &mut Criterion) {
    shipped(c, "cycle_shipped", Rider::None);
}

fn tapped(c: &mut Criterion) {
    shipped(c, "cycle_shipped_tapped", Rider::Tap);
}

fn daq(c: &mut Criterion) {
    shipped(c, "cycle_shipped_daq", Rider::Feed);
    daq_dtos(c);
}

fn truck(c: &mut Criterion) {
    use leafhil::replay::rig::{RigPlayer, Sine};
    let hil = config::hil::load(Path::new("config/hil_truck.toml")).unwrap();
    let model = config::load(&hil.model_path).unwrap().into_model();
    let period = model.step_ns();
    let mut nodes = leafhil::can::sim::bus(2, 4096);
    let rig_node = nodes.pop().unwrap();
    let emu_node = nodes.pop().unwrap();
    let mut rig = RigPlayer::new(
        hil.rig_map(model.as_ref(), period).unwrap(),
        Box::new(rig_node),
        model.default_inputs(),
        model.outputs().len(),
    );
    let mut stim = Sine {
        ports: Sine::vertical_ports(model.inputs()),
        amplitude: 5.0,
        frequency_hz: 1.5,
        dt: period as f64 * 1e-9,
    };
    let map = hil.emulator_map(model.as_ref(), period).unwrap();
    let clock = leafhil::rt::MockClock::new(1_000_000_000);
    let mut h = leafhil::rt::hil::Hil::new(
        model,
        map,
        Box::new(emu_node),
        Box::new(clock),
        hil.loop_settings(period),
    );
    for _ in 0..400 {
        rig.tick(&mut stim, 0);
        h.cycle();
    }
    assert_eq!(h.state(), leafhil::rt::hil::State::Run);
    c.bench_function("cycle_truck", |bench| {
        bench.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                rig.tick(&mut stim, 0);
                let t0 = Instant::now();
                black_box(h.cycle());
                total += t0.elapsed();
            }
            total
        })
    });
}

fn step_bench(c: &mut Criterion, name: &str, mut m: Box<dyn Model>, z0_mm: f64) {
    ripple::spring_ripple(c, name, m.as_mut(), z0_mm, 5_000.0, |_, _, st| {
        assert!(st.ok(), "{name} settles")
    });
}

fn model_from(path: &str, edit: impl Fn(String) -> String) -> Box<dyn Model> {
    let text = edit(std::fs::read_to_string(path).unwrap());
    config::parse(Path::new(path), &text).unwrap().into_model()
}

fn scale(c: &mut Criterion) {
    for n in [2, 4, 6, 8, 10] {
        let m = model_from("config/parabolic_spring.toml", |t| {
            t.replace("elements = 8", &format!("elements = {n}"))
        });
        step_bench(c, &format!("spring_step_elements_{n}"), m, 20.0);
    }
    step_bench(
        c,
        "spring_step_shipped",
        model_from("config/rig_spring.toml", |t| t),
        20.0,
    );
    let no_friction = model_from("config/rig_spring.toml", |t| {
        let cut = t.find("[friction]").unwrap();
        let rest = &t[cut..];
        let end = rest[1..].find("\n[").map_or(t.len(), |i| cut + 1 + i + 1);
        format!("{}{}", &t[..cut], &t[end..])
    });
    step_bench(c, "spring_step_shipped_no_friction", no_friction, 20.0);
}

/// An assembly of `n` shipped rig springs, each driven by its own vertical ripple.
fn springs(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("leafhil-bench-asm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spring = std::env::current_dir()
        .unwrap()
        .join("config/rig_spring.toml")
        .display()
        .to_string();
    for n in [1usize, 2, 4, 8, 16, 64] {
        let mut text = String::from("kind = \"assembly\"\n");
        for i in 0..n {
            text += &format!("[[part]]\nname = \"s{i}\"\nconfig = {spring:?}\n");
        }
        let path = dir.join(format!("springs_{n}.toml"));
        std::fs::write(&path, text).unwrap();
        let mut m = config::load(&path).unwrap().into_model();
        let mut input = m.default_inputs();
        let mut output = vec![0.0; m.outputs().len()];
        let zs: Vec<usize> = (0..n)
            .map(|i| m.input_index(&format!("s{i}.z.z_mm")).unwrap())
            .collect();
        let bs: Vec<usize> = (0..n)
            .map(|i| m.input_index(&format!("s{i}.brake.fx_n")).unwrap())
            .collect();
        for &b in &bs {
            input[b] = 5_000.0;
        }
        for (j, &z) in zs.iter().enumerate() {
            input[z] = 20.0 + j as f64 * 0.1;
        }
        for _ in 0..50 {
            assert!(m.step(&input, &mut output).ok());
        }
        let mut k = 0u64;
        c.bench_function(&format!("assembly_step_{n}_springs"), |b| {
            b.iter(|| {
                k += 1;
                for (j, &z) in zs.iter().enumerate() {
                    input[z] = 20.0 + j as f64 * 0.1 + 0.5 * ((k % 16) as f64 / 8.0 - 1.0);
                }
                black_box(m.step(black_box(&input), &mut output))
            })
        });
    }
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group! {
    name = g;
    config = Criterion::default().sample_size(50).measurement_time(Duration::from_secs(3));
    targets = cycle, tapped, daq, truck, scale, springs
}
criterion_main!(g);
