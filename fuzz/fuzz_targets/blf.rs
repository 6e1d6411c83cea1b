//! `cargo fuzz run blf`: leafhil_fuzz's `blf` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("blf", data);
});
