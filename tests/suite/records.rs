//! Records never lie: a whole record verifies; an empty, cut, tampered, killed or lossy one
//! is refused by name; virtual time never drops a row; a full disk is reported at once and
//! the run's summary still reaches the screen.

use crate::common;

use std::path::{Path, PathBuf};

use leafhil::replay::record::{self, Delivery};
use leafhil::replay::session::{self, Case, RecordTo};
use leafhil::rt::hil::CycleObserver;
use sha2::{Digest, Sha256};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("leafhil-rec-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A verified sim record of `ticks` cycles of K1.
fn good_record(name: &str, ticks: u64) -> PathBuf {
    let dir = tmp(name);
    let (hil, model, text, mut lc) = common::model_and_case("config/hil.toml", "K1");
    let s = session::run_sim(
        &hil,
        model,
        &text,
        Case {
            name,
            stim: &mut lc,
            ticks,
            record: Some(RecordTo {
                dir: &dir,
                log_iface: "vcan0",
                epoch_ns: 0,
            }),
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(s.verified, Some(true));
    dir
}

fn verify_err(dir: &Path) -> String {
    match record::verify(dir) {
        Ok(v) => panic!("verified: {v:?}"),
        Err(e) => e.to_string(),
    }
}

fn meta(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap()
}

fn set_meta(dir: &Path, key: &str, v: serde_json::Value) {
    let mut m = meta(dir);
    m[key] = v;
    std::fs::write(dir.join("meta.json"), m.to_string()).unwrap();
}

/// Rewrites loop.csv and re-signs it, as a consistent but malformed record would be.
fn rewrite_loop(dir: &Path, edit: impl Fn(Vec<String>) -> Vec<String>) {
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let lines = edit(text.lines().map(str::to_string).collect());
    let out: String = lines.iter().map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.join("loop.csv"), &out).unwrap();
    let sha: String = Sha256::digest(out.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    set_meta(dir, "sha256", sha.into());
    set_meta(dir, "rows", (lines.len() as u64 - 1).into());
}

#[test]
fn a_whole_record_carries_count_range_and_digest() {
    let dir = good_record("whole", 300);
    let m = meta(&dir);
    assert_eq!(m["rows"], 300);
    assert_eq!(m["first_cycle"], 0);
    assert_eq!(m["last_cycle"], 299);
    assert_eq!(m["complete"], true);
    assert_eq!(m["dropped"], 0);
    let bytes = std::fs::read(dir.join("loop.csv")).unwrap();
    let sha: String = Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(m["sha256"], sha.as_str());
    let v = record::verify(&dir).unwrap();
    assert_eq!((v.cycles, v.first_mismatch), (300, None));
}

#[test]
fn cut_emptied_or_tampered_records_are_refused() {
    let dir = good_record("cut", 200);
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    // Emptied to its header.
    std::fs::write(
        dir.join("loop.csv"),
        text.lines().next().unwrap().to_string() + "\n",
    )
    .unwrap();
    let e = verify_err(&dir);
    assert!(
        e.contains("SHA-256 differs") && e.contains("0 rows on disk, 200 recorded"),
        "{e}"
    );
    // Cut in the middle of a row.
    std::fs::write(dir.join("loop.csv"), &text[..text.len() / 2]).unwrap();
    let e = verify_err(&dir);
    assert!(e.contains("SHA-256 differs"), "{e}");
    std::fs::write(dir.join("loop.csv"), &text).unwrap();
    assert!(record::verify(&dir).is_ok());
    // Consistent but malformed: an extra value, a changed cycle number, a missing row.
    rewrite_loop(&dir, |mut l| {
        l[5].push_str(",1.0");
        l
    });
    let e = verify_err(&dir);
    assert!(
        e.contains("loop.csv:6:") && e.contains("values, the header has"),
        "{e}"
    );
    std::fs::write(dir.join("loop.csv"), &text).unwrap();
    rewrite_loop(&dir, |mut l| {
        l[7] = l[7].replacen("6,", "60,", 1);
        l
    });
    let e = verify_err(&dir);
    assert!(
        e.contains("loop.csv:8:") && e.contains("cycle 60 where cycle 6 follows"),
        "{e}"
    );
    std::fs::write(dir.join("loop.csv"), &text).unwrap();
    rewrite_loop(&dir, |mut l| {
        l.remove(3);
        l
    });
    let e = verify_err(&dir);
    assert!(e.contains("cycle 3 where cycle 2 follows"), "{e}");
    // No rows at all, honestly recorded, is still not a verified run.
    rewrite_loop(&dir, |l| l[..1].to_vec());
    let e = verify_err(&dir);
    assert!(e.contains("no cycles"), "{e}");
}

#[test]
fn a_killed_or_lossy_record_says_so() {
    let dir = good_record("killed", 120);
    let mut m = meta(&dir);
    for k in [
        "rows",
        "first_cycle",
        "last_cycle",
        "sha256",
        "dropped",
        "write_error",
    ] {
        m.as_object_mut().unwrap().remove(k);
    }
    m["complete"] = false.into();
    std::fs::write(dir.join("meta.json"), m.to_string()).unwrap();
    // A killed run's record is evidence up to its last whole row: every row verified.
    let v = record::verify(&dir).unwrap();
    assert_eq!((v.cycles, v.first_mismatch.clone()), (120, None), "{v:?}");
    let k = v.killed.expect("said to be killed");
    assert_eq!((k.last_cycle, k.torn), (Some(119), None));
    // A row after a whole one that differs is still a mismatch.
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut f: Vec<String> = lines[50].split(',').map(str::to_string).collect();
    let last = f.len() - 1;
    f[last] = "123.5".into();
    lines[50] = f.join(",");
    std::fs::write(dir.join("loop.csv"), lines.join("\n") + "\n").unwrap();
    let v = record::verify(&dir).unwrap();
    assert_eq!(v.first_mismatch.map(|m| m.cycle), Some(49));
    std::fs::write(dir.join("loop.csv"), &text).unwrap();
    let dir = good_record("lossy", 50);
    for (v, want) in [
        (serde_json::json!(3), "incomplete: 3 rows were dropped"),
        (
            serde_json::json!(-1),
            "`dropped` = -1: must be a whole number",
        ),
        (
            serde_json::json!("x"),
            "`dropped` = \"x\": must be a whole number",
        ),
        (
            serde_json::json!(0.5),
            "`dropped` = 0.5: must be a whole number",
        ),
    ] {
        set_meta(&dir, "dropped", v);
        let e = verify_err(&dir);
        assert!(e.contains(want), "{e}");
    }
    set_meta(&dir, "dropped", 0.into());
    set_meta(
        &dir,
        "write_error",
        "loop.csv: No space left on device".into(),
    );
    let e = verify_err(&dir);
    assert!(e.contains("a write failed while recording"), "{e}");
}

#[test]
fn virtual_time_never_drops_a_row() {
    let dir = tmp("block");
    let model = common::model();
    let (mut rec, w) = record::start_loop(&dir, "x", model.as_ref(), Delivery::Block).unwrap();
    let inputs = model.default_inputs();
    let outputs = vec![0.0; model.outputs().len()];
    // Far faster than the writer drains (it polls every 2 ms, the channel holds 4096 rows):
    // a real-time recorder would drop here; virtual time waits instead.
    for c in 0..50_000 {
        rec.on_cycle(c, c * 1_000_000, &inputs, &outputs);
    }
    drop(rec);
    let o = w.finish().unwrap();
    assert_eq!((o.rows, o.dropped, o.complete), (50_000, 0, true));
}

#[test]
fn a_full_disk_is_reported_at_once_and_the_summary_still_arrives() {
    let dir = tmp("full");
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink("/dev/full", dir.join("loop.csv")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args([
            "run", "--iface", "sim", "--rig", "sine", "--no-rt", "--quiet",
        ])
        .args(["--duration", "0.6", "--record"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "an incomplete record fails the run");
    assert!(
        err.contains("record write failed") && err.contains("No space left on device"),
        "{err}"
    );
    assert!(err.contains("is incomplete"), "{err}");
    assert!(stdout.contains("leafhil run summary"), "{stdout}");
    assert!(
        dir.join("timing.json").exists(),
        "timing reaches the disk where it can"
    );
    let m = meta(&dir);
    assert_eq!(m["complete"], false);
    assert!(m["write_error"].as_str().unwrap().contains("No space left"));
    let e = verify_err(&dir);
    assert!(e.contains("a write failed while recording"), "{e}");
}

#[test]
fn a_checked_in_record_verifies_on_this_machine() {
    // Made once (see tests/fixtures/records/README.md); any CPU and build must agree.
    let v = record::verify(Path::new("tests/fixtures/records/mixed_x86_64")).unwrap();
    assert_eq!((v.cycles, v.first_mismatch), (600, None));
}

/// `dir`'s `loop.csv` cut to `text[..cut]` and verified: every whole row before the cut is
/// verified, a partial last row is named torn by its line.
fn check_cut(dir: &Path, text: &str, ends: &[usize], cut: usize) {
    std::fs::write(dir.join("loop.csv"), &text[..cut]).unwrap();
    let v = record::verify(dir).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
    let whole = ends.iter().filter(|&&e| e <= cut).count() - 1;
    let rows = u64::try_from(whole).unwrap();
    assert_eq!(v.cycles, rows, "cut at {cut}");
    let k = v.killed.expect("killed");
    assert_eq!(k.last_cycle, Some(rows - 1), "cut at {cut}");
    if ends.contains(&cut) {
        assert_eq!(k.torn, None, "cut at {cut}, a line's end");
    } else {
        let t = k
            .torn
            .unwrap_or_else(|| panic!("cut at {cut}: nothing torn"));
        assert_eq!(t.line, whole + 2, "cut at {cut}");
        assert!(
            t.reason.contains("partial row") && t.reason.contains("no end of line"),
            "{t:?}"
        );
    }
}

/// A killed run's `loop.csv` cut at every byte of its last two rows (the page cache never
/// written out, a write cut off): each whole row verifies, the torn one is named by its line
/// and left out; a last row of the wrong width is torn too. `leafhil verify` says how far it
/// verified and exits 3 — neither a clean pass (0) nor a mismatch (1).
#[test]
fn a_torn_last_row_is_named_at_every_byte_and_the_rows_before_it_verify() {
    let dir = good_record("torn", 40);
    let mut m = meta(&dir);
    for k in ["rows", "first_cycle", "last_cycle", "sha256", "events"] {
        m.as_object_mut().unwrap().remove(k);
    }
    std::fs::write(dir.join("meta.json"), m.to_string()).unwrap();
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let ends: Vec<usize> = text.match_indices('\n').map(|(i, _)| i + 1).collect();
    let n = ends.len(); // the header and 40 rows
    let cuts: Vec<usize> = (ends[n - 3]..=text.len()).collect();
    // A verify per byte (some 900, each building the model anew): the cuts are shared out over
    // the cores, each thread on its own copy of the record.
    let threads = std::thread::available_parallelism().map_or(2, usize::from);
    std::thread::scope(|scope| {
        for (k, share) in cuts.chunks(cuts.len().div_ceil(threads)).enumerate() {
            let copy = tmp(&format!("torn-{k}"));
            std::fs::create_dir_all(&copy).unwrap();
            for f in std::fs::read_dir(&dir).unwrap() {
                let f = f.unwrap().path();
                std::fs::copy(&f, copy.join(f.file_name().unwrap())).unwrap();
            }
            let (text, ends) = (&text, &ends);
            scope.spawn(move || {
                for &cut in share {
                    check_cut(&copy, text, ends, cut);
                }
                std::fs::remove_dir_all(&copy).unwrap();
            });
        }
    });
    // A whole line of the wrong width at the end.
    std::fs::write(dir.join("loop.csv"), format!("{text}40,1,2,3\n")).unwrap();
    let v = record::verify(&dir).unwrap();
    assert_eq!(v.cycles, 40);
    let t = v.killed.unwrap().torn.unwrap();
    assert_eq!(t.line, 42);
    assert!(t.reason.contains("4 values, the header has"), "{t:?}");
    // The command line: how far it verified, and an exit status of its own.
    std::fs::write(dir.join("loop.csv"), &text[..text.len() - 7]).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .arg("verify")
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(3), "{stdout}");
    assert!(
        stdout.contains("killed at cycle 38: 39 rows verified bit for bit, every output")
            && stdout.contains("line 41 is torn"),
        "{stdout}"
    );
}

#[test]
fn an_older_formats_record_exports_with_the_ports_it_was_made_with() {
    // Format 3: a summed stack, no per-leaf outputs. Built with today's defaults its model
    // would have outputs loop.csv has no column for.
    let dir = Path::new("tests/fixtures/records/mixed_x86_64");
    let out = tmp("old-export").with_extension("rsp");
    let e = leafhil::replay::export::rpc3::export_rpc3(
        dir,
        &[],
        leafhil_formats::rpc3::DataType::Float32,
        &out,
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(e.samples, 600);
    assert!(e.cut.is_none());
    assert!(
        !e.channels.iter().any(|(n, _)| n.contains(".leaf")),
        "{:?}",
        e.channels
    );
    let _ = std::fs::remove_file(&out);
}
