//! `cargo fuzz run csv_trace`: leafhil_fuzz's `csv_trace` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("csv_trace", data);
});
