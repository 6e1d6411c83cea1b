//! `cargo fuzz run rpc3`: leafhil_fuzz's `rpc3` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("rpc3", data);
});
