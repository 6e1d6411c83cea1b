//! `cargo fuzz run config_model`: leafhil_fuzz's `config_model` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("config_model", data);
});
