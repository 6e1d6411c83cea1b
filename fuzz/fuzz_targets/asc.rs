//! `cargo fuzz run asc`: leafhil_fuzz's `asc` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("asc", data);
});
