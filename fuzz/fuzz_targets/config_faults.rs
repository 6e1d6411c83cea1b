//! `cargo fuzz run config_faults`: leafhil_fuzz's `config_faults` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("config_faults", data);
});
