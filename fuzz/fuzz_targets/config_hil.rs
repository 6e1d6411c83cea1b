//! `cargo fuzz run config_hil`: leafhil_fuzz's `config_hil` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("config_hil", data);
});
