//! `cargo fuzz run dbc`: leafhil_fuzz's `dbc` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("dbc", data);
});
