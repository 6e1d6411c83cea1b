//! BLF and RPC-III without Python: files python-can and rpc3-file wrote (vendored under
//! `tests/fixtures/formats/`) read as their writers meant; channel maps and broken files get
//! errors that name the file and the line, key and value or the byte offset — never a panic,
//! never a silently short trace; exports hold over a record's gaps and leave nothing behind
//! when they fail.

use crate::common;

use std::path::Path;

use leafhil::replay::rig::Stimulus;
use leafhil::replay::rpc::load_rpc3;
use leafhil::replay::trace::parse_blf;

use common::Scratch;

const FIX: &str = "tests/fixtures/formats";
const PORTS: [(&str, &str); 3] = [("z.z_mm", "mm"), ("y.fy_n", "N"), ("z.mode", "")];

#[test]
fn python_cans_blf_reads_as_python_can_reads_it() {
    let (lines, skips) =
        parse_blf(&Path::new(FIX).join("python_can_4.6.1.blf"), |_, _| true).unwrap();
    // Six messages, a marker, one more message: remote and error frames counted, the marker
    // too, the data frames kept with their flags and lengths.
    assert_eq!((skips.remote, skips.error, skips.other), (1, 1, 1));
    let got: Vec<(u32, bool, bool, usize)> = lines
        .iter()
        .map(|l| {
            let f = &l.frame;
            (f.raw_id(), f.is_extended(), f.is_fd(), f.data().len())
        })
        .collect();
    assert_eq!(
        got,
        [
            (0x100, false, false, 8),
            (0x18FF_1000, true, false, 2),
            (0x101, false, true, 64),
            (0x102, false, true, 12),
            (0x100, false, false, 1)
        ]
    );
    assert_eq!(lines[0].frame.data(), [0x5C, 0x60, 0, 0, 0, 0, 0, 0]);
    assert_eq!(lines[2].frame.data()[63], 63);
    // python-can stamps in ns from its whole-ms start: 0, 1, 2, 3 and 7 ms, to the µs.
    for (l, ms) in lines.iter().zip([0.0, 1.0, 2.0, 3.0, 7.0]) {
        assert!((l.t_s - ms * 1e-3).abs() < 1e-6, "{} s", l.t_s);
    }
}

#[test]
fn rpc3_files_files_read_by_name_and_through_a_map() {
    let p = Path::new(FIX).join("rpc3_file_1.0.0rc6_int16.rsp");
    let (mut t, info) = load_rpc3(&p, None, &PORTS, 1e-3).unwrap();
    assert_eq!((info.channels, info.samples, info.delta_t), (2, 300, 0.002));
    assert_eq!(info.bound.len(), 1);
    assert_eq!(info.unbound, [(2, "Y FORCE".to_string())]);
    // 300 samples at 2 ms: 599 ticks of 1 ms, linear between samples, within one int16 step.
    assert_eq!(t.ticks(), 599);
    let step = 10.0 / 32_752.0;
    let mut cmd = [0.0; 3];
    for k in 0..599u64 {
        t.at(k, &mut cmd);
        let s = (k as f64 * 1e-3 * 2.0 * std::f64::consts::PI).sin();
        // Between samples the trace interpolates the sine's chord: within its sag.
        let sag = if k % 2 == 1 {
            10.0 * 2e-3f64.powi(2) * 39.5 / 8.0
        } else {
            0.0
        };
        assert!(
            (cmd[0] - 10.0 * s).abs() <= step + sag + 1e-9,
            "tick {k}: {}",
            cmd[0]
        );
    }
    let s = Scratch::new("fmt-rpcmap");
    let map = s.p("m.toml");
    std::fs::write(
        &map,
        "[[channel]]\nname = \"Y FORCE\"\nport = \"y.fy_n\"\nunit = \"kN\"\nscale = 1000.0\n",
    )
    .unwrap();
    let (mut t, info) = load_rpc3(&p, Some(&map), &PORTS, 1e-3).unwrap();
    assert_eq!(info.bound[0].channel, 2);
    t.at(0, &mut cmd);
    assert!((cmd[1] - 2000.0).abs() <= 2000.0 / 32_752.0, "{}", cmd[1]);
    // A float file: exact float32 values.
    let f = Path::new(FIX).join("rpc3_file_1.0.0rc6_float.rsp");
    let (mut t, _) = load_rpc3(&f, None, &PORTS, 2e-3).unwrap();
    t.at(75, &mut cmd);
    let t75 = 75.0 * 2e-3;
    #[expect(clippy::cast_possible_truncation, reason = "a float32 channel's value")]
    let single = (10.0 * (2.0 * std::f64::consts::PI * t75).sin()) as f32;
    assert_eq!(cmd[0], f64::from(single));
}

#[test]
fn a_wrong_channel_map_names_its_line_key_and_value() {
    let p = Path::new(FIX).join("rpc3_file_1.0.0rc6_int16.rsp");
    let s = Scratch::new("fmt-maperr");
    let cases = [
        (
            "[[channel]]\nrpc = 3\nport = \"z.z_mm\"\n",
            "m.toml:2: key `channel[0].rpc` = 3: ",
        ),
        (
            "[[channel]]\nrpc = 1\nport = \"z.q\"\n",
            "m.toml:3: key `channel[0].port` = \"z.q\": not a command port",
        ),
        (
            "[[channel]]\nrpc = 1\nname = \"z.z_mm\"\nport = \"z.z_mm\"\n",
            "give exactly one of `rpc`",
        ),
        (
            "[[channel]]\nname = \"nope\"\nport = \"z.z_mm\"\n",
            "key `channel[0].name` = \"nope\": ",
        ),
        (
            "[[channel]]\nrpc = 2\nport = \"y.fy_n\"\n",
            "channel 2 is in `kN`, the port in `N`: give `scale`",
        ),
        (
            "[[channel]]\nrpc = 2\nunit = \"N\"\nport = \"y.fy_n\"\n",
            "m.toml:3: key `channel[0].unit` = \"N\": channel 2 `Y FORCE` says it is in `kN`",
        ),
        (
            "[[channel]]\nrpc = 2\nport = \"y.fy_n\"\nscale = 0.0\n",
            "key `channel[0].scale` = 0: must be a finite number, not 0",
        ),
        (
            "[[channel]]\nrpc = 1\nport = \"z.z_mm\"\n[[channel]]\nrpc = 2\nport = \"z.z_mm\"\nscale = 1.0\n",
            "m.toml:6: key `channel[1].port` = \"z.z_mm\": channel 1 already drives this port",
        ),
        (
            "[[channel]]\nrpc = 1\nport = \"z.z_mm\"\ngain = 2\n",
            "m.toml:4",
        ),
    ];
    for (text, want) in cases {
        let map = s.p("m.toml");
        std::fs::write(&map, text).unwrap();
        let e = load_rpc3(&p, Some(&map), &PORTS, 1e-3)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains(want), "{text:?}: {e}");
    }
}

/// `leafhil replay FILE` fails with a message naming the file and containing `want`.
fn replay_refuses(file: &Path, want: &str) {
    let (ok, out, err) = common::leafhil(&["replay", &file.display().to_string(), "--quiet"]);
    assert!(!ok, "{} replayed: {out}", file.display());
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains(&file.display().to_string()) && err.contains(want),
        "{}: {err}",
        file.display()
    );
}

#[test]
fn broken_binary_files_are_refused_with_their_byte_offset() {
    let s = Scratch::new("fmt-broken");
    let blf = std::fs::read(Path::new(FIX).join("python_can_4.6.1.blf")).unwrap();
    let put = |name: &str, b: &[u8]| {
        let p = s.p(name);
        std::fs::write(&p, b).unwrap();
        p
    };
    let mut magic = blf.clone();
    magic[..4].copy_from_slice(b"LOGX");
    replay_refuses(&put("magic.blf", &magic), "byte 0: not a BLF file");
    replay_refuses(&put("cut.blf", &blf[..blf.len() - 30]), "truncated");
    let mut z = blf.clone();
    for b in &mut z[200..230] {
        *b = !*b;
    }
    replay_refuses(&put("zlib.blf", &z), "byte");
    let mut lie = blf.clone();
    lie[16..24].copy_from_slice(&100_000u64.to_le_bytes());
    replay_refuses(
        &put("lie.blf", &lie),
        "byte 16: truncated: the header says the file is 100000 bytes",
    );

    let rsp = std::fs::read(Path::new(FIX).join("rpc3_file_1.0.0rc6_int16.rsp")).unwrap();
    let set = |key: &str, value: &str| {
        let mut b = rsp.clone();
        let i = (0..b.len() / 128)
            .find(|i| {
                b[i * 128..i * 128 + 32].starts_with(key.as_bytes()) && b[i * 128 + key.len()] == 0
            })
            .unwrap();
        b[i * 128 + 32..i * 128 + 128].fill(0);
        b[i * 128 + 32..i * 128 + 32 + value.len()].copy_from_slice(value.as_bytes());
        b
    };
    replay_refuses(
        &put("chan.rsp", &set("CHANNELS", "3")),
        "the header has no `DESC.CHAN_3`",
    );
    replay_refuses(
        &put("frames.rsp", &set("FRAMES", "9")),
        "truncated: the header's 2 channels × 9 frames",
    );
    replay_refuses(&put("cut.rsp", &rsp[..rsp.len() - 1]), "truncated");
    let mut m = rsp.clone();
    m[0] = b'X';
    replay_refuses(&put("magic.rsp", &m), "byte 0: not an RPC-III file");
    replay_refuses(
        &put("dt.rsp", &set("DELTA_T", "-0.002")),
        "DELTA_T -0.002 s",
    );
}

#[test]
fn an_rpc3_export_holds_over_a_gap_and_a_failed_export_leaves_nothing() {
    let s = Scratch::new("fmt-gap");
    let rec = s.p("rec");
    let (ok, out, err) = common::leafhil(&[
        "replay",
        "config/loadcases/K1.toml",
        "--record",
        &rec.display().to_string(),
        "--mf4",
        "--quiet",
    ]);
    assert!(ok, "{out}{err}");
    let k1 = rec.join("K1");
    // `--mf4` wrote the record as MF4 beside it.
    assert!(
        err.contains("record.mf4: 7000 cycles, 0 events, 14915 frames"),
        "{err}"
    );
    assert_eq!(
        &std::fs::read(k1.join("record.mf4")).unwrap()[..8],
        b"MDF     "
    );
    // Cycle 1000 (in the sine) lost, as an overrun would skip it.
    let text = std::fs::read_to_string(k1.join("loop.csv")).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .enumerate()
        .filter(|(i, _)| *i != 1001)
        .map(|(_, l)| l)
        .collect();
    std::fs::write(k1.join("loop.csv"), kept.join("\n") + "\n").unwrap();
    let o = s.p("gap.rsp");
    let k = k1.display().to_string();
    let (ok, out, err) = common::leafhil(&[
        "export",
        &k,
        "--format",
        "rpc3",
        "--ports",
        "z.fz_n",
        "-o",
        &o.display().to_string(),
        "--quiet",
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("1 channels × 7000 samples") && out.contains("1 cycles the record skipped"),
        "{out}"
    );
    let mut f = std::io::BufReader::new(std::fs::File::open(&o).unwrap());
    let h = leafhil_formats::rpc3::read_header(&mut f).unwrap();
    let mut v = Vec::new();
    leafhil_formats::rpc3::read_data(&mut f, &h, &[0], |_, x| v.push(x[0])).unwrap();
    assert_eq!(v.len(), 7000);
    assert_eq!(v[1000], v[999]);
    assert_ne!(v[1001], v[1000]);
    // An unknown port: refused by name, and neither the output nor its part file is left.
    let bad = s.p("bad.rsp");
    let (ok, _, err) = common::leafhil(&[
        "export",
        &k,
        "--format",
        "rpc3",
        "--ports",
        "z.fz_n,z.nope",
        "-o",
        &bad.display().to_string(),
    ]);
    assert!(!ok && err.contains("no column `in:z.nope`"), "{err}");
    assert!(!bad.exists() && !s.p("bad.rsp.part").exists());
    // MF4 of the record (with the gap: the master has its hole), then a row that is not
    // numbers: refused by line, nothing left behind.
    let m = s.p("k1.mf4");
    let (ok, out, err) = common::leafhil(&[
        "export",
        &k,
        "--format",
        "mf4",
        "-o",
        &m.display().to_string(),
        "--quiet",
    ]);
    assert!(
        ok && out.contains("6999 cycles, 0 events, 14915 frames"),
        "{out}{err}"
    );
    assert_eq!(&std::fs::read(&m).unwrap()[..16], b"MDF     4.10    ");
    let text = std::fs::read_to_string(k1.join("loop.csv")).unwrap();
    std::fs::write(k1.join("loop.csv"), text.replacen("\n5,", "\n5,x", 1)).unwrap();
    let (ok, _, err) = common::leafhil(&[
        "export",
        &k,
        "--format",
        "mf4",
        "-o",
        &bad.display().to_string(),
    ]);
    assert!(!ok && err.contains("loop.csv:7: "), "{err}");
    assert!(!bad.exists() && !s.p("bad.rsp.part").exists());
    // A log format without a side says what to give.
    let (ok, _, err) = common::leafhil(&["export", &k, "--format", "blf"]);
    assert!(
        !ok && err.contains("give --side rig or --side emulator"),
        "{err}"
    );
}
