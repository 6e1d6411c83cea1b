//! leafhil's integration tests, one binary: each module was its own test binary, and each of
//! those linked the whole library again and ran after the one before it. As one they are
//! compiled and linked once, and libtest runs every test of every module side by side (a slow
//! test no longer holds the rest up). Run one area with `cargo test --test suite records::`.
//!
//! Kept as their own binaries: `no_alloc` (its counting global allocator would count every
//! other test's allocations), and the referees' files CI runs each under its feature
//! (`cantools_xcheck`, `formats_xcheck`, `fmu`, `xcp`, `vcan`).
//!
//! A module names its scratch directories after itself and the process id: the modules share
//! one process now, so two of them must not pick the same name.

#[path = "../common/mod.rs"]
mod common;

mod assembly;
mod closed_loop;
mod config_errors;
mod dbc_corpus;
mod dbc_packing;
mod e2e_garbage;
mod faults;
mod fit;
mod formats;
mod friction_and_bench;
mod fuzz;
mod fuzz_corpus;
mod hil_loop;
mod input_guard;
mod kill;
mod link;
mod loadcases;
mod model_analytic;
mod model_props;
mod rate;
mod records;
mod report;
mod solver_effort;
mod truck;
mod tuning;
mod ui;
