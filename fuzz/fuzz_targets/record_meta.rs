//! `cargo fuzz run record_meta`: leafhil_fuzz's `record_meta` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("record_meta", data);
});
