//! leafhil's BLF and RPC-III files against other people's readers and writers: python-can's
//! `BLFReader` reads leafhil's BLF frame for frame, and a BLF python-can's `BLFWriter` made of
//! K1's rig frames replays bit-identically to the candump route; `rpc3-file` reads leafhil's
//! RPC-III responses (float32 exactly, int16 within a step), and a drive file it wrote
//! replays into the same loop as the equivalent CSV trace; asammdf and mdfreader read
//! leafhil's MF4 bit for bit, and asammdf's bus-logging extraction with the DBC gives the
//! values the rig decoded. Needs `pip install python-can rpc3-file asammdf mdfreader`; runs with `--features formats` (as `.ci/run` does) and fails — never skips —
//! if they are missing.
#![cfg(feature = "formats")]

mod common;

use std::path::Path;
use std::process::Command;

use common::Scratch;

fn py(args: &[&str]) -> String {
    let out = common::output_within(
        Command::new("python3")
            .arg("tools/formats_xcheck.py")
            .args(args),
    );
    assert!(
        out.status.success(),
        "formats_xcheck.py {args:?} failed (pip install python-can rpc3-file asammdf mdfreader):\n{}{}",
        out.stdout,
        out.stderr
    );
    out.stdout
}

fn leafhil_ok(args: &[&str]) -> String {
    let (ok, out, err) = common::leafhil(args);
    assert!(ok, "leafhil {args:?} failed:\n{out}{err}");
    out + &err
}

/// K1 replayed in process and recorded into `d/rec/K1`.
fn record_k1(d: &Scratch) {
    leafhil_ok(&[
        "replay",
        "config/loadcases/K1.toml",
        "--record",
        &d.s("rec"),
        "--quiet",
    ]);
}

fn same_file(a: &Path, b: &Path) {
    let (x, y) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(!x.is_empty());
    if x != y {
        let line = x
            .split(|&c| c == b'\n')
            .zip(y.split(|&c| c == b'\n'))
            .position(|(p, q)| p != q)
            .unwrap_or(0);
        panic!(
            "{} and {} differ from line {}",
            a.display(),
            b.display(),
            line + 1
        );
    }
}

#[test]
fn python_can_reads_our_blf_and_its_blf_replays_like_the_candump_log() {
    let d = Scratch::new("formats-blf");
    record_k1(&d);
    let rec = d.s("rec/K1");
    leafhil_ok(&[
        "export",
        &rec,
        "--format",
        "log",
        "--side",
        "rig",
        "-o",
        &d.s("rig.log"),
    ]);
    let out = leafhil_ok(&[
        "export",
        &rec,
        "--format",
        "blf",
        "--side",
        "rig",
        "-o",
        &d.s("rig.blf"),
    ]);
    assert!(out.contains("7070 frames the rig sent"), "{out}");
    assert_eq!(
        py(&["blf-read", &d.s("rig.blf"), &d.s("rig.log")]).trim(),
        "ok 7070"
    );
    // The emulator's side too: other IDs, other payloads.
    leafhil_ok(&[
        "export",
        &rec,
        "--format",
        "log",
        "--side",
        "emulator",
        "-o",
        &d.s("emu.log"),
    ]);
    leafhil_ok(&[
        "export",
        &rec,
        "--format",
        "blf",
        "--side",
        "emulator",
        "-o",
        &d.s("emu.blf"),
    ]);
    assert!(py(&["blf-read", &d.s("emu.blf"), &d.s("emu.log")]).starts_with("ok "));

    // python-can's BLF of the rig's frames, replayed, gives the candump route's loop, bit for bit.
    py(&["blf-write", &d.s("rig.log"), &d.s("py_rig.blf")]);
    leafhil_ok(&[
        "replay",
        &d.s("rig.log"),
        &d.s("py_rig.blf"),
        "--record",
        &d.s("out"),
        "--quiet",
    ]);
    same_file(&d.p("out/rig/loop.csv"), &d.p("out/py_rig/loop.csv"));
    same_file(&d.p("out/rig/signals.csv"), &d.p("out/py_rig/signals.csv"));
}

#[test]
fn python_can_reads_fd_and_29_bit_frames_from_our_blf() {
    // A rig record made by hand: CAN FD frames of every length, 29-bit IDs, remote and error
    // frames (not exported: they are nobody's commands).
    let d = Scratch::new("formats-blf-fd");
    let rec = d.p("rec");
    std::fs::create_dir_all(&rec).unwrap();
    std::fs::write(
        rec.join("rig.json"),
        r#"{"format":"leafhil rig record 1","epoch_ns":1797285806123456789,"iface":"can1",
            "rig_tx_ids":["100","18FF1000"],"emulator_tx_ids":["200"]}"#,
    )
    .unwrap();
    let mut log = String::new();
    let lens = [0usize, 1, 8, 12, 16, 20, 24, 32, 48, 64];
    for (i, n) in lens.iter().enumerate() {
        let data: String = (0..*n)
            .map(|j| format!("{:02X}", (i * 7 + j) % 256))
            .collect();
        let t = 1_797_285_806_123_456 + i as u64 * 997;
        let (s, us) = (t / 1_000_000, t % 1_000_000);
        log += &format!("({s}.{us:06}) can1 100##1{data}\n");
        log += &format!(
            "({s}.{us:06}) can1 18FF1000#{}\n",
            &data[..data.len().min(16)]
        );
        log += &format!("({s}.{us:06}) can1 200#0102\n");
        log += &format!("({s}.{us:06}) can1 100#R\n");
    }
    std::fs::write(rec.join("bus.log"), &log).unwrap();
    let r = rec.display().to_string();
    leafhil_ok(&[
        "export",
        &r,
        "--format",
        "blf",
        "--side",
        "rig",
        "-o",
        &d.s("rig.blf"),
    ]);
    leafhil_ok(&[
        "export",
        &r,
        "--format",
        "log",
        "--side",
        "rig",
        "-o",
        &d.s("rig.log"),
    ]);
    assert_eq!(
        py(&["blf-read", &d.s("rig.blf"), &d.s("rig.log")]).trim(),
        "ok 20"
    );
    // ASC cannot carry FD: refused by line, and nothing is left behind.
    let (ok, _, err) = common::leafhil(&[
        "export",
        &r,
        "--format",
        "asc",
        "--side",
        "rig",
        "-o",
        &d.s("rig.asc"),
    ]);
    assert!(
        !ok && err.contains("bus.log:1: CAN FD frames are not exported to ASC"),
        "{err}"
    );
    assert!(!d.p("rig.asc").exists() && !d.p("rig.asc.part").exists());
}

#[test]
fn rpc3_file_reads_our_responses_and_its_drive_file_replays_like_the_csv_trace() {
    let d = Scratch::new("formats-rpc");
    record_k1(&d);
    let rec = d.s("rec/K1");
    let lc = d.s("rec/K1/loop.csv");
    let out = leafhil_ok(&["export", &rec, "--format", "rpc3", "-o", &d.s("f.rsp")]);
    assert!(
        out.contains("47 channels × 7000 samples (RPC-III float32)"),
        "{out}"
    );
    let names: Vec<(String, String)> =
        serde_json::from_str(&py(&["rpc-read", &d.s("f.rsp"), &lc, "float"])).unwrap();
    // Every output, named as loop.csv names it, with the model port's unit.
    let model = leafhil::config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let want: Vec<(String, String)> = model
        .outputs()
        .iter()
        .map(|p| (format!("out:{}", p.name), p.unit.to_string()))
        .collect();
    assert_eq!(names, want);
    leafhil_ok(&[
        "export",
        &rec,
        "--format",
        "rpc3",
        "--rpc-data",
        "int16",
        "--ports",
        "z.fz_n,z.z_mm,in:z.z_mm,windup.my_nm",
        "-o",
        &d.s("i.rsp"),
    ]);
    let names: Vec<(String, String)> =
        serde_json::from_str(&py(&["rpc-read", &d.s("i.rsp"), &lc, "int16"])).unwrap();
    assert_eq!(
        names,
        [
            ("out:z.fz_n", "N"),
            ("out:z.z_mm", "mm"),
            ("in:z.z_mm", "mm"),
            ("out:windup.my_nm", "N·m")
        ]
        .map(|(a, b)| (a.to_string(), b.to_string()))
    );

    // A 2 kHz drive file from rpc3-file, in m and kN, through a channel map, against the
    // same drive as a CSV trace in mm and N: the same loop, bit for bit.
    std::fs::write(
        d.p("drive.map.toml"),
        "[[channel]]\nname = \"VERT_DISP\"\nport = \"z.z_mm\"\nunit = \"m\"\nscale = 1000.0\n\n\
         [[channel]]\nrpc = 2\nport = \"y.fy_n\"\nunit = \"kN\"\nscale = 1000.0\n",
    )
    .unwrap();
    for kind in ["float", "int16"] {
        let (drv, csv) = (d.s(&format!("{kind}.drv")), d.s(&format!("{kind}.csv")));
        py(&["rpc-write", &drv, &csv, kind]);
        let out = leafhil_ok(&[
            "replay",
            &drv,
            &csv,
            "--rpc-map",
            &d.s("drive.map.toml"),
            "--record",
            &d.s(&format!("o-{kind}")),
            "--quiet",
        ]);
        assert!(
            out.contains("2 channels × 6000 samples at 0.0005 s; 1 `VERT_DISP` → z.z_mm ×1000, 2 `LAT_FORCE` → y.fy_n ×1000"),
            "{out}"
        );
        // Both are named after their stem: the second lands in `<stem>_2`.
        same_file(
            &d.p(&format!("o-{kind}/{kind}/loop.csv")),
            &d.p(&format!("o-{kind}/{kind}_2/loop.csv")),
        );
    }
}

#[test]
fn asammdf_and_mdfreader_read_our_mf4_and_its_bus_log_decodes_to_what_the_rig_saw() {
    let d = Scratch::new("formats-mf4");
    record_k1(&d);
    let rec = d.p("rec/K1");
    // Two events, as a live-tuned run and a fault injection would have left them.
    std::fs::write(
        rec.join("events.csv"),
        "cycle,name,old,new,who\n1500,friction.mu,0.1,0.2,console\n3000,fault.drop_rx,0,1,cli\n",
    )
    .unwrap();
    let r = rec.display().to_string();
    let out = leafhil_ok(&["export", &r, "--format", "mf4", "-o", &d.s("k1.mf4")]);
    assert!(
        out.contains("7000 cycles, 2 events, 14915 frames of the bus log"),
        "{out}"
    );
    // Every signal the emulator sends for a port, with the column signals.csv holds it in.
    let model = leafhil::config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let hil: toml::Value =
        toml::from_str(&std::fs::read_to_string("config/hil.toml").unwrap()).unwrap();
    let n_in = model.inputs().len();
    let mut binds = Vec::new();
    for tx in hil["tx"].as_array().unwrap() {
        let msg = tx["message"].as_str().unwrap();
        for (sig, port) in tx["bind"].as_table().unwrap() {
            let port = port.as_str().unwrap();
            if let Some(i) = model.outputs().iter().position(|p| p.name == port) {
                binds.push(serde_json::json!([msg, sig, 1 + n_in + i]));
            }
        }
    }
    assert!(binds.len() >= 14, "{binds:?}");
    std::fs::write(d.p("binds.json"), serde_json::to_string(&binds).unwrap()).unwrap();
    let got: serde_json::Value = serde_json::from_str(&py(&[
        "mf4-read",
        &d.s("k1.mf4"),
        &d.s("rec/K1/loop.csv"),
        &d.s("rec/K1/signals.csv"),
        &d.s("binds.json"),
        "dbc/leafhil.dbc",
    ]))
    .unwrap();
    assert_eq!(got["signals"], binds.len());
    let units: Vec<(String, String)> = got["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c[0].as_str().unwrap().into(), c[1].as_str().unwrap().into()))
        .collect();
    let mut want = vec![
        ("cycle".to_string(), String::new()),
        ("t_ns".into(), "ns".into()),
    ];
    for (side, ports) in [("in", model.inputs()), ("out", model.outputs())] {
        want.extend(
            ports
                .iter()
                .map(|p| (format!("{side}:{}", p.name), p.unit.to_string())),
        );
    }
    assert_eq!(units, want);
    assert_eq!(
        got["events"],
        serde_json::json!([
            [
                1.501,
                "friction.mu",
                "cycle 1500: friction.mu 0.1 → 0.2 by console"
            ],
            [
                3.001,
                "fault.drop_rx",
                "cycle 3000: fault.drop_rx 0 → 1 by cli"
            ]
        ])
    );
}
