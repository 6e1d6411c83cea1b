//! `cargo fuzz run candump`: leafhil_fuzz's `candump` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("candump", data);
});
