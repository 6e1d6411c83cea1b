//! The triple-axle truck of seed 000 Fig. 3 (issue 10): the shipped assembly, its CAN FD map,
//! the ISO 8608 road that drives it, and what the report and the bench make of it.

use crate::common;

use std::path::PathBuf;

use leafhil::replay::columns::LoopData;
use leafhil::replay::road::{self, RoadProfile};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("leafhil-truck-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The road replayed through the truck over the in-process bus verifies bit for bit, and
/// every equalizer angle the emulator sent is eq. 8's Δφ = (h₂ + h₃)/(l_b/2) of the
/// deflections it received through the DBC (0.01 mm steps: within 0.03 mrad).
#[test]
fn the_road_through_the_truck_verifies_and_bends_the_equalizers_by_eq_8() {
    let dir = tmp("road");
    let (ok, out, err) = common::leafhil(&[
        "replay",
        "config/loadcases/road_iso8608_D_15kmh.csv",
        "--config",
        "config/hil_truck.toml",
        "--record",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(ok, "{out}\n{err}");
    assert!(out.contains("verified"), "{out}");
    let d = LoopData::load(&dir.join("road_iso8608_D_15kmh/loop.csv")).unwrap();
    let col = |c: &str| d.col(c).unwrap_or_else(|| panic!("no column {c}"));
    let half_lb_mm = 700.0;
    let mut range = (f64::MAX, f64::MIN);
    for side in ["left", "right"] {
        let h2 = col(&format!("in:rear.axle2.{side}.z_mm"));
        let h3 = col(&format!("in:rear.axle3.{side}.z_mm"));
        let phi = col(&format!("out:rear.{side}.equalizer_angle_mrad"));
        for k in 0..phi.len() {
            let want = (h2[k] + h3[k]) / half_lb_mm * 1e3;
            assert!(
                (phi[k] - want).abs() < 0.03,
                "{side} row {k}: {} vs {want}",
                phi[k]
            );
            range = (range.0.min(phi[k]), range.1.max(phi[k]));
        }
    }
    // A class D road at 15 km/h bends them by tens of mrad both ways (seed 000: ±5°).
    assert!(range.0 < -20.0 && range.1 > 20.0, "{range:?}");
    // Equalizing: both ends of a side carry the same force but for their own dampers.
    let f2 = col("out:rear.axle2.left.fz_n");
    let t = col("out:rear.left.trunnion_fz_n");
    assert!(
        f2.iter().zip(&t).all(|(a, b)| *a > 0.0 && *a < *b),
        "ends share the trunnion"
    );
    let rep = tmp("report");
    let (ok, _, err) = common::leafhil(&[
        "report",
        dir.to_str().unwrap(),
        "--out",
        rep.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    for f in ["equalizer", "axle_loads", "force_deflection"] {
        let p = rep.join(format!("road_iso8608_D_15kmh_{f}.png"));
        assert!(p.exists(), "{} missing", p.display());
    }
    let md = std::fs::read_to_string(rep.join("summary.md")).unwrap();
    assert!(
        md.contains("equalizer range mrad") && md.contains('…'),
        "{md}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&rep);
}

/// The truck's map: CAN FD frames of 20 bytes, within half the bus at 500 k / 2 M — and not
/// within half of it if the data phase ran at the nominal rate.
#[test]
fn the_truck_dbc_binds_within_half_the_fd_bus() {
    let (ok, out, err) = common::leafhil(&[
        "dbc",
        "check",
        "--config",
        "config/hil_truck.toml",
        "--json",
    ]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let load = j["bus_load_percent"].as_f64().unwrap();
    assert!(load > 30.0 && load < 50.0, "{load}");
    let force = j["messages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["message"] == "TRUCK_FORCE")
        .unwrap();
    assert_eq!(force["bytes"], 20);
    // 20 bytes, 11-bit ID: 34 nominal bits at 500 kbit/s; at 2 Mbit/s ESI, DLC and payload
    // 165 bits with 41 stuff bits, the stuff count 4, a 21-bit CRC (over 16 bytes) and its
    // 6 fixed stuff bits: 237.
    let want = 34.0 / 500e3 + 237.0 / 2e6;
    assert!(
        (force["wire_us"].as_f64().unwrap() - want * 1e6).abs() < 1e-9,
        "{force}"
    );
    let text = std::fs::read_to_string("config/hil_truck.toml").unwrap();
    let dir = tmp("nobrs");
    std::fs::create_dir_all(&dir).unwrap();
    let slow = dir.join("hil.toml");
    let here = std::env::current_dir().unwrap();
    std::fs::write(
        &slow,
        text.replace("data_bitrate = 2000000", "")
            .replace(
                "model = \"",
                &format!("model = \"{}/config/", here.display()),
            )
            .replace("dbc = \"../", &format!("dbc = \"{}/", here.display())),
    )
    .unwrap();
    let (ok, out, err) = common::leafhil(&["dbc", "check", "--config", slow.to_str().unwrap()]);
    assert!(!ok, "{out}");
    assert!(err.contains("exceeds 50 %"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `leafhil bench` on an assembly: every part's figures under its prefix.
#[test]
fn bench_of_the_truck_gives_every_part_by_prefix() {
    let (ok, out, err) = common::leafhil(&["bench", "config/truck_3axle.toml", "--json"]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let parts = j["parts"].as_object().unwrap();
    assert_eq!(parts.len(), 3, "{j}");
    for side in ["front.left", "front.right"] {
        let k = parts[side]["vertical_rate_n_per_m"].as_f64().unwrap();
        assert!((k - 481.5e3).abs() < 1e3, "{side}: {k}");
        assert!(parts[side]["secant"]["vertical_rate_n_per_m"].is_number());
    }
    let rear = &parts["rear"];
    assert_eq!(rear["equalizing"], true);
    // few_leaf_3 at 360 kN/m on 1400 mm: C_M = k·l²/16 ≈ 44 kN·m/rad.
    let c_m = rear["c_m_nm_per_rad"].as_f64().unwrap();
    assert!((c_m - 360e3 * 1.96 / 16.0).abs() < 0.01 * c_m, "{c_m}");
}

/// The generator against ISO 8608's definition, through an independent path: the DFT of a
/// sampled 1 km profile, averaged over octave bands, meets class D's G_d(n₀) = 1024·10⁻⁶ m³
/// within ±30 % at every band — well inside the class (the C/D and D/E boundaries are half
/// and twice it), and tight enough that a factor √2 lost in the amplitudes fails.
#[test]
fn the_road_profile_is_iso_8608_class_d() {
    let gd0 = road::class_gd0('D').unwrap();
    let p = RoadProfile::new(gd0, 2000, 7);
    let (len, dx) = (1000.0, 0.1);
    let n = leafhil::num::saturating_usize(len / dx);
    let z: Vec<f64> = (0..n).map(|i| p.height(i as f64 * dx, 1.0, 0.0)).collect();
    let mut checked = 0;
    for (lo, hi) in [
        (0.02, 0.04),
        (0.05, 0.1),
        (0.1, 0.2),
        (0.25, 0.5),
        (0.5, 1.0),
        (1.0, 2.0),
    ] {
        let (k0, k1) = (
            leafhil::num::saturating_usize(lo * len),
            leafhil::num::saturating_usize(hi * len),
        );
        let mut power = 0.0;
        for k in k0..k1 {
            // One-sided PSD estimate at n_k = k/L: 2·|X_k|²·dx/N.
            let w = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            let (mut re, mut im) = (0.0, 0.0);
            for (i, v) in z.iter().enumerate() {
                re += v * (w * i as f64).cos();
                im -= v * (w * i as f64).sin();
            }
            power += 2.0 * (re * re + im * im) * dx / n as f64;
        }
        let est = power / (k1 - k0) as f64;
        let mid = (lo * hi).sqrt();
        // The band mean of n⁻² over [lo, hi] is 1/(lo·hi).
        let class = est * lo * hi / (road::N0 * road::N0);
        eprintln!("band {lo}…{hi}: {:.0}e-6", class * 1e6);
        assert!(
            class > 0.7 * gd0 && class < 1.3 * gd0,
            "band {lo}…{hi} cycle/m (n {mid:.3}): G_d(n0) estimate {:.0}e-6",
            class * 1e6
        );
        checked += 1;
    }
    assert_eq!(checked, 6);
}

/// The road trace starts at the design position and reaches the axles with the wheelbase
/// delay: axle 3's left track is axle 2's, 1.4 m later (at 15 km/h, 336 ms).
#[test]
fn the_road_trace_has_the_wheelbase_delay_and_fades_in() {
    let spec = road::RoadSpec {
        gd0: road::class_gd0('D').unwrap(),
        speed: 15.0 / 3.6,
        duration: 5.0,
        dt: 0.001,
        axle2_behind: 3.1,
        axle3_behind: 4.5,
        front_track: 0.9,
        body_hz: 1.5,
        ramp: 1.0,
        harmonics: 500,
        seed: 3,
    };
    let rows = road::trace(&spec);
    assert!(rows[0].1.iter().all(|v| *v == 0.0), "{:?}", rows[0]);
    // 1.4 m at 15 km/h is 336 ms: 336 samples. Past the fade-in, axle 3 sees what axle 2 saw
    // then, on both tracks; the front axle is 3.1 m (744 samples) ahead of axle 2.
    let lag = 336;
    assert!((1.4 / spec.speed / spec.dt - lag as f64).abs() < 1e-9);
    for k in [2000usize, 3000, 4000] {
        for (a3, a2) in [(6, 4), (7, 5)] {
            let (now, then) = (rows[k].1[a3], rows[k - lag].1[a2]);
            assert!((now - then).abs() < 1e-6, "row {k}: {now} vs {then}");
        }
        assert!((rows[k].1[4] - rows[k - 744].1[0]).abs() < 1e-6, "row {k}");
    }
    assert!(
        rows[4000].1[6] != rows[4000].1[4],
        "axles see different road at once"
    );
    // The front axle's roll is the tracks' difference over the spring track.
    let r = &rows[4000].1;
    assert!((r[2] - (r[0] - r[1]) / 0.9).abs() < 1e-9 && r[2] == r[3]);
}
