//! `cargo fuzz run config_plant`: leafhil_fuzz's `config_plant` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("config_plant", data);
});
