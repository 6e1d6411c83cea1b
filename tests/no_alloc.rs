//! No allocation in the hot path, proven: a counting global allocator (as copper-rs does)
//! asserts zero bytes allocated across many model steps. Counting is per thread, so tests
//! running beside this one do not disturb it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

mod common;

use leafhil::config;
use leafhil::model::Model;

struct Counting;

thread_local! {
    static BYTES: Cell<usize> = const { Cell::new(0) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = BYTES.try_with(|b| b.set(b.get() + l.size()));
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = BYTES.try_with(|b| b.set(b.get() + n));
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocated() -> (usize, usize) {
    (BYTES.with(|b| b.get()), COUNT.with(|c| c.get()))
}

/// Steps `model` `n` times over a rig-like stimulus on every port, with preallocated buffers.
fn steps(
    model: &mut dyn Model,
    n: usize,
    mut drive: impl FnMut(usize, &mut [f64]),
) -> (usize, usize, usize) {
    let mut input = model.default_inputs();
    let mut output = vec![0.0; model.outputs().len()];
    let mut ok = 0;
    let before = allocated();
    for k in 0..n {
        drive(k, &mut input);
        if model.step(&input, &mut output).ok() {
            ok += 1;
        }
    }
    let after = allocated();
    (after.0 - before.0, after.1 - before.1, ok)
}

#[test]
fn spring_steps_allocate_nothing() {
    let built = config::load(Path::new("config/rig_spring.toml")).unwrap();
    let mut m = built.into_model();
    let zi = m.input_index("z.z_mm").unwrap();
    let bi = m.input_index("brake.fx_n").unwrap();
    let yi = m.input_index("y.fy_n").unwrap();
    // Vertical sine with braking and lateral load: friction, contact and shackle all active,
    // and a jump at k = 5000 that forces the continuation path.
    let (bytes, count, ok) = steps(m.as_mut(), 10_000, |k, inp| {
        let t = k as f64 * 1e-3;
        inp[zi] = 60.0 * (2.0 * std::f64::consts::PI * 1.5 * t).sin()
            + if k >= 5000 { -40.0 } else { 0.0 };
        inp[bi] = 20_000.0 * (2.0 * std::f64::consts::PI * 0.5 * t).sin();
        inp[yi] = 5_000.0 * (2.0 * std::f64::consts::PI * 0.3 * t).cos();
    });
    assert_eq!(ok, 10_000, "every step converged");
    assert_eq!((bytes, count), (0, 0), "allocations in the step");
}

#[test]
fn bogie_steps_with_friction_allocate_nothing() {
    let mut m = config::load(Path::new("config/bogie_multi_leaf_12.toml"))
        .unwrap()
        .into_model();
    let (bytes, count, ok) = steps(m.as_mut(), 10_000, |k, inp| {
        let t = k as f64 * 1e-3;
        for (i, v) in inp.iter_mut().enumerate() {
            *v = 30.0 * (2.0 * std::f64::consts::PI * (1.0 + i as f64) * t).sin();
        }
    });
    assert_eq!(ok, 10_000);
    assert_eq!((bytes, count), (0, 0), "allocations in the step");
}

#[test]
fn the_counter_counts() {
    let before = allocated();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocated().0 - before.0 >= 100);
    drop(v);
}

#[test]
fn hil_loop_cycles_allocate_nothing() {
    let mut b = common::bench();
    // Warm up: the first frames of each message, the state machine into RUN.
    for _ in 0..300 {
        b.step();
    }
    let before = allocated();
    for k in 0..5000 {
        b.rig.set("z.z_mm", 50.0 * (k as f64 * 3e-3).sin());
        b.rig.set("brake.fx_n", 10_000.0 * (k as f64 * 1e-3).cos());
        b.step();
    }
    let after = allocated();
    assert_eq!(b.hil.state(), leafhil::rt::hil::State::Run);
    assert!(b.rig.frames_seen > 5000);
    assert_eq!(
        (after.0 - before.0, after.1 - before.1),
        (0, 0),
        "allocations in the loop"
    );
}
