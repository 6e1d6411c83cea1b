//! `leafhil report` on a recorded replay: plots (PNG and SVG), index.html, summary.md.

use std::process::Command;

fn leafhil(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "leafhil {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn replay_record_verify_report() {
    let root = std::env::temp_dir().join(format!("leafhil-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let rec = root.join("rec");
    let out = root.join("report");
    let r = leafhil(&[
        "replay",
        "config/loadcases/K1.toml",
        "config/loadcases/K3.toml",
        "--quiet",
        "--record",
        rec.to_str().unwrap(),
    ]);
    let table = String::from_utf8_lossy(&r.stdout);
    assert!(
        table.contains("K1") && table.contains("K3") && table.matches("verified").count() == 2,
        "{table}"
    );
    let v = leafhil(&["verify", rec.to_str().unwrap()]);
    assert_eq!(
        String::from_utf8_lossy(&v.stdout)
            .matches("bit-identical")
            .count(),
        2
    );
    leafhil(&[
        "report",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for stem in [
        "K1_force_deflection",
        "K1_timeseries",
        "K1_fig6",
        "K3_fig6",
        "K3_timeseries",
    ] {
        let png = std::fs::read(out.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png is a PNG");
        assert!(png.len() > 10_000, "{stem}.png has content");
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("<polyline"),
            "{stem}.svg has a line"
        );
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    let row = md
        .lines()
        .find(|l| l.starts_with("| K1 |"))
        .expect("a K1 row");
    assert!(row.ends_with("| yes |"), "{row}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("<table>") && html.contains("K1_fig6.png"));
    let _ = std::fs::remove_dir_all(&root);
}
