//! `cargo fuzz run config_loadcase`: leafhil_fuzz's `config_loadcase` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("config_loadcase", data);
});
