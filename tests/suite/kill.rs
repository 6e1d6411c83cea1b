//! Records that survive a kill, for real: `leafhil run` SIGKILLed at many moments, and every
//! record it leaves checked. Each verifies bit for bit up to its last whole row (so every row
//! it keeps is one the run computed, from the inputs it recorded), says it was killed, and
//! holds at least what its last checkpoint synced. The export and the report of such a record
//! say it was cut short. A checkpoint's promise is held too: a copy cut below what it synced is
//! refused, not taken for a killed run.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use leafhil::replay::record;

/// The child dies with the test, whatever the test does.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("leafhil-kill-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `leafhil run` on the in-process bus with its sine rig, recording into `dir`, syncing every
/// `sync_ms`.
fn start_run(dir: &Path, sync_ms: u64) -> Killed {
    let child = Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args([
            "run", "--iface", "sim", "--rig", "sine", "--no-rt", "--quiet",
        ])
        .args(["--duration", "30", "--record-sync-ms", &sync_ms.to_string()])
        .arg("--record")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    Killed(child)
}

/// SIGKILL (`Child::kill` sends SIGKILL on Unix), and the zombie reaped.
fn kill(mut c: Killed) {
    c.0.kill().unwrap();
    c.0.wait().unwrap();
}

/// The kill moments: spread over 0.15 … 1.5 s by a fixed sequence, the same on every run.
fn moments(n: usize) -> Vec<u64> {
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            150 + x % 1350
        })
        .collect()
}

#[test]
fn a_run_killed_at_any_moment_leaves_a_record_that_verifies_to_its_last_whole_row() {
    let mut with_rows = 0;
    for (i, ms) in moments(12).into_iter().enumerate() {
        let dir = tmp(&format!("run{i}"));
        let child = start_run(&dir, 100);
        std::thread::sleep(Duration::from_millis(ms));
        kill(child);
        if !dir.join("meta.json").exists() {
            continue; // killed before the record began: nothing to keep
        }
        let v = match record::verify(&dir) {
            Ok(v) => v,
            // Killed before the header was whole: the only refusal a kill may leave.
            Err(e) if e.to_string().contains("before loop.csv's header") => continue,
            Err(e) => panic!("killed after {ms} ms: {e}"),
        };
        assert_eq!(v.first_mismatch, None, "killed after {ms} ms");
        let k = v.killed.clone().expect("a killed run's record says so");
        if v.cycles == 0 {
            continue;
        }
        with_rows += 1;
        assert_eq!(k.last_cycle, Some(v.cycles - 1), "{ms} ms: {k:?}");
        // Whatever the checkpoint synced is there: a power loss would not have taken it.
        if let Some(synced) = k.synced_rows {
            assert!(
                synced <= v.cycles,
                "{ms} ms: {synced} synced, {} rows",
                v.cycles
            );
        }
        // The longer it ran, the more a 100 ms checkpoint must have synced.
        if ms > 900 {
            assert!(k.synced_rows.unwrap_or(0) > 0, "{ms} ms: {k:?}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    // The process starts in some tens of milliseconds: most kills find rows to verify.
    eprintln!("{with_rows} of 12 kills left rows, every one verified");
    assert!(with_rows >= 9, "only {with_rows} of 12 kills left rows");
}

/// A record of a run killed after `ms`, with a checkpoint in it.
fn killed_record(name: &str, ms: u64) -> PathBuf {
    let dir = tmp(name);
    let child = start_run(&dir, 50);
    std::thread::sleep(Duration::from_millis(ms));
    kill(child);
    dir
}

#[test]
fn a_killed_runs_export_and_report_say_it_was_cut_short() {
    let dir = killed_record("export", 1200);
    let v = record::verify(&dir).unwrap();
    assert!(v.killed.is_some() && v.cycles > 0, "{v:?}");
    // A torn last row, as a write cut off would leave it.
    let lp = dir.join("loop.csv");
    let mut text = std::fs::read_to_string(&lp).unwrap();
    text.push_str("123456,7");
    std::fs::write(&lp, &text).unwrap();
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_leafhil"))
            .args(args)
            .output()
            .unwrap();
        let all = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "{args:?}: {all}");
        all
    };
    let d = dir.to_str().unwrap();
    let mf4 = dir.join("r.mf4");
    let export = |format: &str, out: &Path| {
        run(&[
            "export",
            d,
            "--format",
            format,
            "--quiet",
            "-o",
            out.to_str().unwrap(),
        ])
    };
    let said = export("mf4", &mf4);
    assert!(said.contains(&format!("{} cycles", v.cycles)), "{said}");
    assert!(said.contains("CUT SHORT"), "{said}");
    let bytes = std::fs::read(&mf4).unwrap();
    let hay = String::from_utf8_lossy(&bytes);
    assert!(
        hay.contains("CUT SHORT: run never finalised"),
        "the file comment"
    );
    let rsp = dir.join("r.rsp");
    let said = export("rpc3", &rsp);
    // As many samples as cycles from the first row to the last whole one (a cycle an overrun
    // skipped holds the one before).
    let samples: u64 = said
        .split(" samples")
        .next()
        .and_then(|h| h.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{said}"));
    assert!(samples >= v.cycles && said.contains("CUT SHORT"), "{said}");
    let h = leafhil_formats::rpc3::read_header(&mut std::fs::File::open(&rsp).unwrap()).unwrap();
    let note = h.get("LEAFHIL_RECORD").unwrap_or_default();
    assert!(note.starts_with("CUT SHORT: run never finalised"), "{note}");
    let out = dir.join("report");
    run(&["report", d, "--out", out.to_str().unwrap()]);
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.starts_with("# leafhil report — CUT SHORT"), "{md}");
    assert!(md.contains("(torn) left out"), "{md}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("<title>leafhil report — CUT SHORT</title>"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_copy_cut_below_its_last_checkpoint_is_refused_not_taken_for_a_kill() {
    let dir = killed_record("cut", 900);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    let cp = &meta["checkpoint"];
    let synced = cp["bytes"].as_u64().expect("a 50 ms checkpoint in 0.9 s");
    assert!(cp["rows"].as_u64().unwrap() > 0, "{cp}");
    let lp = dir.join("loop.csv");
    let bytes = std::fs::read(&lp).unwrap();
    // Cut exactly at what was synced: still what a kill leaves.
    let at = usize::try_from(synced).unwrap();
    std::fs::write(&lp, &bytes[..at]).unwrap();
    let v = record::verify(&dir).unwrap();
    assert_eq!(v.killed.unwrap().synced_rows, cp["rows"].as_u64());
    // One byte less, or one byte changed, and the synced prefix is not what was written.
    std::fs::write(&lp, &bytes[..at - 1]).unwrap();
    let e = record::verify(&dir).unwrap_err().to_string();
    assert!(e.contains("a cut copy"), "{e}");
    let mut changed = bytes[..at].to_vec();
    changed[at - 10] = if changed[at - 10] == b'1' { b'2' } else { b'1' };
    std::fs::write(&lp, &changed).unwrap();
    let e = record::verify(&dir).unwrap_err().to_string();
    assert!(e.contains("SHA-256 differs"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The rig's record as a killed `replay` leaves it (the recorder never finished: forgotten, so
/// nothing flushes it on the way out, as SIGKILL would). It holds every frame and row up to
/// its last flush, whole lines only; `rig.json` says it was not finished and lists what was
/// sent; the export takes it and says it was cut short; a torn last line (a power loss mid
/// write) is named and left out, never read as a frame.
#[test]
fn a_killed_replays_rig_record_holds_everything_to_its_last_flush() {
    use leafhil::can::Frame;
    use leafhil::replay::export::{self, Format};
    use leafhil::replay::record::{RIG_FLUSH_S, RigRecorder, Side};
    let dir = tmp("rig");
    let mut r = RigRecorder::create(&dir, "vcan0", 0, &[("z", "mm")], &[("fz", "N")]).unwrap();
    // 2.5 s at 1 kHz, a frame every 10 ms: the flushes at 1 s and 2 s are on the disk. The
    // last half second's frames are not: 250 lines never fill the 8 KiB buffer, so only the
    // flushes put any of them on the disk.
    let ticks: u32 = 2500;
    for k in 0..ticks {
        let t = f64::from(k) * 1e-3;
        if k % 10 == 0 {
            let cmd = Frame::new(0x100, false, &(k / 10).to_le_bytes()).unwrap();
            r.frame(t, &cmd, Side::Rig);
        }
        r.tick(t, &[f64::from(k)], &[2.0 * f64::from(k)]);
    }
    std::mem::forget(r);
    assert_eq!(RIG_FLUSH_S, 1.0);
    let log = std::fs::read_to_string(dir.join("bus.log")).unwrap();
    assert!(log.ends_with('\n'));
    let rig: Vec<&str> = log.lines().collect();
    assert_eq!(
        rig.len(),
        201,
        "the frames of ticks 0 ..= 2000, flushed at 2.000 s"
    );
    for (k, l) in (0u32..).zip(&rig) {
        let hex: String = k.to_le_bytes().iter().map(|b| format!("{b:02X}")).collect();
        assert!(l.ends_with(&format!("vcan0 100#{hex}")), "frame {k}: {l}");
    }
    // The rows fill their buffer too, and hand it on whole lines at a time.
    let flushed = 2001;
    let commands = std::fs::read_to_string(dir.join("commands.csv")).unwrap();
    assert!(commands.ends_with('\n'));
    let rows: Vec<&str> = commands.lines().skip(1).collect();
    assert!(rows.len() >= flushed, "{} rows", rows.len());
    for (k, row) in (0u32..).zip(&rows) {
        assert_eq!(
            row.split(',').nth(1),
            Some(format!("{:?}", f64::from(k)).as_str())
        );
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rig.json")).unwrap()).unwrap();
    assert_eq!(meta["finished"], false);
    assert_eq!(meta["rig_tx_ids"], serde_json::json!(["100"]));
    let out = dir.join("rig.log");
    let e = export::export(&dir, Side::Rig, None, Format::Log, &out, &mut |_, _| {}).unwrap();
    assert_eq!(e.frames, rig.len());
    assert_eq!(e.cut.as_ref().unwrap().torn_line, None);
    // Power lost in the middle of a write: the last line has no end.
    std::fs::write(dir.join("bus.log"), format!("{log}(0.002001) vcan0 100#D1")).unwrap();
    let e = export::export(&dir, Side::Rig, None, Format::Log, &out, &mut |_, _| {}).unwrap();
    assert_eq!(e.frames, rig.len());
    let torn = e.cut.unwrap();
    assert_eq!(torn.torn_line, Some(log.lines().count() + 1));
    assert!(torn.note().contains("torn and left out"), "{}", torn.note());
    let _ = std::fs::remove_dir_all(&dir);
}
