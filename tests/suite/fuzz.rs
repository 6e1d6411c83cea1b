//! A stable-Rust mutation fuzzer over the shipped files, through the same entry points the
//! commands use: model configs, the HIL config (bound to its DBC), load cases, DBCs, candump
//! and ASC logs, CSV traces, records, and XCP-on-UDP datagrams (as hex lines, one datagram
//! each) into the XCP slave over a live memory map. Each input is mutated (bytes flipped, inserted,
//! deleted; numbers swapped for extremes; lines dropped or doubled; multibyte text; cuts)
//! and fed to its parser on a worker thread. BLF logs and RPC-III files (seeded with files
//! python-can and rpc3-file wrote, and ours) go through their streaming readers, mutated at
//! the byte level (32-bit fields set to extremes among the flips, cuts and copies): a panic or a case that takes over 20 s fails
//! the test, and the input is kept under `tests/fixtures/fuzz/` as a regression fixture
//! (every file there is replayed first, through the entry point its name starts with).
//!
//! The budget is fixed and the generator seeded, so CI runs the same cases every time;
//! `LEAFHIL_FUZZ_CASES=N` (per entry point) and `LEAFHIL_FUZZ_SEED=S` run a longer or
//! different campaign by hand.

use std::path::{Path, PathBuf};

use proptest::test_runner::{RngAlgorithm, TestRng};
use rand_core::RngCore;

const EXTREMES: [&str; 16] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e300",
    "-1e300",
    "1e-300",
    "9223372036854775807",
    "18446744073709551615",
    "4294967301",
    "65552",
    "256",
    "65",
    "2147483648",
    "\"x\"",
];

struct Rng(TestRng);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        usize::try_from(self.0.next_u64() % n.max(1) as u64).unwrap()
    }
}

/// One mutation of `text`, kept valid UTF-8 (the entry points take `&str`; byte-level
/// damage to encodings is the DBC reader's own test).
fn mutate(text: &str, r: &mut Rng) -> String {
    let mut s = text.to_string();
    for _ in 0..1 + r.below(3) {
        let b = s.as_bytes();
        if b.is_empty() {
            s.push_str(EXTREMES[r.below(EXTREMES.len())]);
            continue;
        }
        let at = {
            let mut i = r.below(b.len());
            while !s.is_char_boundary(i) {
                i -= 1;
            }
            i
        };
        match r.below(9) {
            0 => {
                // Replace the number at (or after) `at` with an extreme.
                let start = s[at..].find(|c: char| c.is_ascii_digit()).map(|o| at + o);
                if let Some(st) = start {
                    let end = s[st..]
                        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '.' || c == '-'))
                        .map_or(s.len(), |o| st + o);
                    s.replace_range(st..end, EXTREMES[r.below(EXTREMES.len())]);
                }
            }
            1 => {
                let c = [
                    "€", "µ", "°", "\u{0}", "\"", "[", "]", "=", "#", "\n", ",", ":", "|",
                ][r.below(13)];
                s.insert_str(at, c);
            }
            2 => {
                let end = (at + 1 + r.below(16)).min(s.len());
                let mut e = end;
                while !s.is_char_boundary(e) {
                    e += 1;
                }
                s.replace_range(at..e, "");
            }
            3 => s.truncate(at),
            4 => {
                // Drop a line.
                let lines: Vec<&str> = s.lines().collect();
                let k = r.below(lines.len());
                s = lines
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != k)
                    .map(|(_, l)| format!("{l}\n"))
                    .collect();
            }
            5 => {
                // Double a line.
                let lines: Vec<&str> = s.lines().collect();
                let k = r.below(lines.len());
                s = lines
                    .iter()
                    .enumerate()
                    .flat_map(|(i, l)| {
                        if i == k {
                            vec![format!("{l}\n"), format!("{l}\n")]
                        } else {
                            vec![format!("{l}\n")]
                        }
                    })
                    .collect();
            }
            6 => {
                // Flip an ASCII byte to another printable one.
                if s.as_bytes()[at].is_ascii() {
                    let c = char::from(b' ' + u8::try_from(r.below(95)).unwrap());
                    s.replace_range(at..at + 1, &c.to_string());
                }
            }
            7 => s.insert_str(at, EXTREMES[r.below(EXTREMES.len())]),
            _ => {
                // Swap two lines (time going backwards, sections out of order).
                let mut lines: Vec<String> = s.lines().map(String::from).collect();
                if lines.len() > 1 {
                    let (a, b) = (r.below(lines.len()), r.below(lines.len()));
                    lines.swap(a, b);
                }
                s = lines.iter().map(|l| format!("{l}\n")).collect();
            }
        }
    }
    s
}

type Entry = fn(&str);

// The entry points are leafhil-fuzz's (the cargo fuzz targets' own), fed text.
fn model_config(t: &str) {
    leafhil_fuzz::text::config_model(t.as_bytes());
}

fn hil_config(t: &str) {
    leafhil_fuzz::text::config_hil(t.as_bytes());
}

fn load_case(t: &str) {
    leafhil_fuzz::text::config_loadcase(t.as_bytes());
}

fn dbc(t: &str) {
    leafhil_fuzz::text::dbc(t.as_bytes());
}

fn candump(t: &str) {
    leafhil_fuzz::text::candump(t.as_bytes());
}

fn asc(t: &str) {
    leafhil_fuzz::text::asc(t.as_bytes());
}

fn csv(t: &str) {
    leafhil_fuzz::text::csv_trace(t.as_bytes());
}

fn record_meta(t: &str) {
    leafhil_fuzz::text::record_meta(t.as_bytes());
}

/// Hex lines as datagrams (a non-hex character ends its line's bytes), each through the
/// XCP-on-UDP framing into a slave with a secret over the rig spring's memory map.
fn xcp(t: &str) {
    let grams: Vec<Vec<u8>> = t
        .lines()
        .map(|line| {
            line.as_bytes()
                .chunks(2)
                .map_while(|c| {
                    std::str::from_utf8(c)
                        .ok()
                        .and_then(|h| u8::from_str_radix(h, 16).ok())
                })
                .collect()
        })
        .collect();
    leafhil_fuzz::structured::xcp_session(
        &grams,
        t.len().is_multiple_of(2),
        t.len().is_multiple_of(4),
    );
}

fn entries() -> Vec<(&'static str, Entry, Vec<String>, usize)> {
    let read = |p: &str| std::fs::read_to_string(p).unwrap();
    let mut loadcases = Vec::new();
    for k in 1..=8 {
        loadcases.push(read(&format!("config/loadcases/K{k}.toml")));
    }
    let mut models = Vec::new();
    for f in [
        "config/rig_spring.toml",
        "config/parabolic_spring.toml",
        "config/bogie_multi_leaf_12.toml",
    ] {
        models.push(read(f));
    }
    let log = "(1797285806.000000) vcan0 100#5C60000000000000\n\
               (1797285806.001000) vcan0 101##1000102030405060708090A0B\n\
               (1797285806.002000) vcan0 18FF1000#R8\n\
               (1797285806.003000) vcan0 20000080#0000000000000000\n\
               (1797285806.004000) vcan0 200#11223344 T\n"
        .to_string();
    let asc_text = "date Mon Dec 14 10:03:26.000 pm 2026\nbase hex  timestamps absolute\n\
               Begin Triggerblock\n   0.000000 Start of measurement\n\
               0.001000 1  100             Rx   d 8 5C 60 00 00 00 00 00 00\n\
               0.002000 1  18FF1000x       Tx   d 2 01 02\n\
               0.003000 1  123             Rx   r\nEnd TriggerBlock\n"
        .to_string();
    let csv_text =
        "time [s],z.z_mm [mm],brake.fx_n [N]\n0,0,0\n0.001,0.5,-10\n0.002,1.0,-20\n0.5,3,-100\n"
            .to_string();
    let dbcs = vec![
        read("dbc/leafhil.dbc"),
        String::from_utf8_lossy(&std::fs::read("tests/fixtures/rig/rig_foreign.dbc").unwrap())
            .to_string(),
    ];
    vec![
        ("model", model_config as Entry, models, 150),
        (
            "hil",
            hil_config as Entry,
            vec![read("config/hil.toml")],
            150,
        ),
        ("loadcase", load_case as Entry, loadcases, 600),
        ("dbc", dbc as Entry, dbcs, 400),
        ("candump", candump as Entry, vec![log], 1500),
        ("asc", asc as Entry, vec![asc_text], 1500),
        ("csv", csv as Entry, vec![csv_text], 1500),
        (
            "xcp",
            xcp as Entry,
            // CONNECT, GET_STATUS, GET_ID 4, UPLOAD, SHORT_UPLOAD of output 0, GET_SEED,
            // UNLOCK (wrong), CONNECT, SHORT_DOWNLOAD of tunable 0, BUILD_CHECKSUM, SYNCH.
            vec![
                "0200 0000 FF00\n0100 0100 FD\n0200 0200 FA04\n0200 0300 F508\n\
                 0800 0400 F408000000000200\n0300 0500 F80001\n\
                 1200 0600 F71000000000000000000000000000000000\n0200 0700 FF00\n\
                 1000 0800 ED080000000004000000000000006A40\n\
                 0800 0900 F300000008000000\n0100 0A00 FC\n"
                    .replace(' ', ""),
            ],
            400,
        ),
        (
            "meta",
            record_meta as Entry,
            vec![read("tests/fixtures/records/mixed_x86_64/meta.json")],
            40,
        ),
    ]
}

/// Runs `f(input)` on a worker; `Err` with what happened if it panicked or hung.
fn run_guarded(f: Entry, input: String) -> Result<(), String> {
    run_job(move || f(&input))
}

/// Runs `job` on a worker thread: `Err` if it panicked (with its message) or took over 20 s.
fn run_job(job: impl FnOnce() + Send + 'static) -> Result<(), String> {
    leafhil_fuzz::guarded(job)
}

/// Crash inputs kept in the source tree: each once failed and was fixed; they replay as tests.
fn fixtures() -> PathBuf {
    PathBuf::from("tests/fixtures/fuzz")
}

/// Where a fuzz run writes a new crash input: under the build directory, never into the
/// source tree (a developer moves one into [`fixtures`] when its fix lands).
fn new_crashes() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("fuzz-crashes")
}

#[test]
fn kept_crashes_stay_fixed() {
    let dir =
        std::fs::read_dir(fixtures()).expect("tests/fixtures/fuzz holds the kept crash inputs");
    let table = entries();
    let mut n = 0;
    for e in dir {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        let Some((_, f, _, _)) = table
            .iter()
            .find(|(k, ..)| name.starts_with(&format!("{k}-")))
        else {
            continue;
        };
        let text = String::from_utf8_lossy(&std::fs::read(&p).unwrap()).to_string();
        run_guarded(*f, text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        n += 1;
    }
    eprintln!("{n} kept fuzz inputs replayed");
    assert!(
        n > 0,
        "no kept fuzz input was replayed: {}",
        fixtures().display()
    );
}

/// Runs a seeded campaign over `table` (name, entry, seeds, cases): each case a mutation of a
/// seed through `run`; a failing input is kept under [`new_crashes`] as `<name>-<seed>-<i>.<ext>`.
/// `LEAFHIL_FUZZ_CASES` overrides every budget, `LEAFHIL_FUZZ_SEED` the seed. Returns the
/// cases run and the failures.
fn campaign<E: Copy, T: Clone + AsRef<[u8]>>(
    table: Vec<(&'static str, E, Vec<T>, usize)>,
    mutate: impl Fn(&T, &mut Rng) -> T,
    run: impl Fn(E, T) -> Result<(), String>,
    ext: &str,
) -> (usize, Vec<String>) {
    let scale: usize = std::env::var("LEAFHIL_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let seed: u64 = std::env::var("LEAFHIL_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(7);
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut r = Rng(TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes));
    let mut failures = Vec::new();
    let mut total = 0;
    for (name, f, seeds, budget) in table {
        let cases = if scale > 0 { scale } else { budget };
        for i in 0..cases {
            let input = mutate(&seeds[i % seeds.len()], &mut r);
            total += 1;
            if let Err(e) = run(f, input.clone()) {
                let _ = std::fs::create_dir_all(new_crashes());
                let keep = new_crashes().join(format!("{name}-{seed}-{i}.{ext}"));
                let _ = std::fs::write(&keep, input.as_ref());
                failures.push(format!("{name} case {i}: {e} (kept as {})", keep.display()));
            }
        }
    }
    (total, failures)
}

#[test]
fn mutated_inputs_never_panic_or_hang() {
    let (total, failures) = campaign(entries(), |s: &String, r| mutate(s, r), run_guarded, "txt");
    eprintln!(
        "fuzz: {total} mutated inputs through 9 entry points, {} failures",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

type BinEntry = fn(&[u8]);

/// A BLF from bytes through the streaming reader to its end (leafhil-fuzz's target, its
/// plain-bytes path).
fn blf(b: &[u8]) {
    leafhil_fuzz::structured::blf(&[&[1u8][..], b].concat());
}

/// An RPC-III file from bytes: header, length check, every channel's data.
fn rpc3(b: &[u8]) {
    leafhil_fuzz::structured::rpc3(&[&[1u8][..], b].concat());
}

/// One byte-level mutation: flips, 32-bit fields set to extremes (sizes, counts, offsets),
/// cuts, insertions, deletions, duplicated spans.
fn mutate_bytes(b: &[u8], r: &mut Rng) -> Vec<u8> {
    let mut v = b.to_vec();
    for _ in 0..1 + r.below(3) {
        if v.is_empty() {
            v.push(0);
        }
        let at = r.below(v.len());
        match r.below(6) {
            0 => v[at] ^= 1 << r.below(8),
            1 => {
                let x = [0u32, 1, 0x7FFF_FFFF, u32::MAX, 0x1_0000, 144, 512][r.below(7)];
                let at = at & !3;
                for (i, byte) in x.to_le_bytes().iter().enumerate() {
                    if let Some(p) = v.get_mut(at + i) {
                        *p = *byte;
                    }
                }
            }
            2 => v.truncate(at),
            3 => {
                let junk: Vec<u8> = (0..1 + r.below(16))
                    .map(|_| u8::try_from(r.below(256)).unwrap())
                    .collect();
                v.splice(at..at, junk);
            }
            4 => {
                let end = (at + 1 + r.below(64)).min(v.len());
                v.drain(at..end);
            }
            _ => {
                let end = (at + 1 + r.below(64)).min(v.len());
                let span = v[at..end].to_vec();
                v.splice(at..at, span);
            }
        }
    }
    v
}

/// The binary entry points, their seeds (files python-can and rpc3-file wrote, and ours)
/// and their budgets.
fn bin_entries() -> Vec<(&'static str, BinEntry, Vec<Vec<u8>>, usize)> {
    let fix = |f: &str| std::fs::read(Path::new("tests/fixtures/formats").join(f)).unwrap();
    // Ours: a compressed BLF of a few frames, classic and FD.
    let mut w =
        leafhil_formats::blf::Writer::new(std::io::Cursor::new(Vec::new()), 1_797_285_806_000)
            .unwrap();
    for i in 0..40u64 {
        let data = vec![u8::try_from(i).unwrap(); if i % 2 == 0 { 8 } else { 24 }];
        let m = leafhil_formats::blf::CanMessage::new(
            i * 1_000_000,
            1,
            (0x100, false),
            i % 2 == 1,
            &data,
        )
        .unwrap();
        w.push(&m).unwrap();
    }
    let ours_blf = w.finish().unwrap().0.into_inner();
    vec![
        (
            "blf",
            blf as BinEntry,
            vec![fix("python_can_4.6.1.blf"), ours_blf],
            1500,
        ),
        (
            "rpc3",
            rpc3 as BinEntry,
            vec![
                fix("rpc3_file_1.0.0rc6_int16.rsp"),
                fix("rpc3_file_1.0.0rc6_float.rsp"),
            ],
            1500,
        ),
    ]
}

fn run_guarded_bin(f: BinEntry, input: Vec<u8>) -> Result<(), String> {
    run_job(move || f(&input))
}

#[test]
fn mutated_binary_files_never_panic_or_hang() {
    let table = bin_entries();
    // Kept crash inputs first (`blf-*.bin`, `rpc3-*.bin` under tests/fixtures/fuzz).
    for e in std::fs::read_dir(fixtures()).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if let Some((_, f, _, _)) = table
            .iter()
            .find(|(k, ..)| name.starts_with(&format!("{k}-")))
        {
            run_guarded_bin(*f, std::fs::read(&p).unwrap())
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
    }
    let (total, failures) = campaign(
        table,
        |b: &Vec<u8>, r| mutate_bytes(b, r),
        run_guarded_bin,
        "bin",
    );
    eprintln!(
        "fuzz: {total} mutated binary files, {} failures",
        failures.len()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
