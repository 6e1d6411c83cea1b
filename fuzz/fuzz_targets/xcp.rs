//! `cargo fuzz run xcp`: leafhil_fuzz's `xcp` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("xcp", data);
});
