//! `cargo fuzz run can_e2e`: leafhil_fuzz's `can_e2e` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("can_e2e", data);
});
