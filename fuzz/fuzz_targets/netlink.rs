//! `cargo fuzz run netlink`: leafhil_fuzz's `netlink` target under libFuzzer.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    leafhil_fuzz::run("netlink", data);
});
