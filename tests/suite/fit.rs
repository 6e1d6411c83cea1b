//! `leafhil fit` finds the truth: a config with known values generates "measured" K1–K8 (noise,
//! the DBC's quantisation, a 2 ms delay of the responses), and the fit, started 20–50 % away,
//! recovers every identifiable parameter within two standard errors with a residual RMS within
//! 1.1× the measurement error it was given. Bad input gets a clear error, never a panic.

use crate::common;

use std::path::Path;

use common::{Scratch, leafhil, spawn_until_line_with_rest};

use leafhil::config::DiskFiles;
use leafhil::fit::{self, FitError, FreeSpec, Measured, Options, Quiet, TargetSpec};
use leafhil::model::Model;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::measured::{self, Synth};

const CONFIG: &str = "config/rig_spring.toml";

fn rig_text() -> String {
    std::fs::read_to_string(CONFIG).unwrap()
}

/// The truth: the shipped spring with its friction moved off the defaults.
fn truth_text() -> String {
    rig_text()
        .replace("coulomb_n = 2500", "coulomb_n = 3000")
        .replace("beta_c_loading_mm = 1.5", "beta_c_loading_mm = 2.0")
        .replace("beta_c_unloading_mm = 1.5", "beta_c_unloading_mm = 1.0")
}

/// The start: every fitted value 20–50 % away from the truth.
fn start_text() -> String {
    rig_text()
        .replace("thickness_mm = 15,", "thickness_mm = 12,")
        .replace("coulomb_n = 2500", "coulomb_n = 2000")
        .replace("beta_c_loading_mm = 1.5", "beta_c_loading_mm = 1.4")
        .replace(
            "eye_radial_stiffness_n_per_mm = 60000",
            "eye_radial_stiffness_n_per_mm = 80000",
        )
}

fn model_of(text: &str) -> Box<dyn Model> {
    leafhil::config::parse(Path::new(CONFIG), text)
        .unwrap()
        .into_model()
}

/// The rig's measurement of `case` on the truth: the commanded inputs as the DBC carries them
/// (0.01 mm, 5 N), the responses 2 ms late with noise (40 N, 0.01 mm), quantised likewise.
fn measure(case: &str, seed: u64) -> (Measured, Vec<f64>) {
    let mut model = model_of(&truth_text());
    let dt = model.step_ns() as f64 * 1e-9;
    let mut lc = LoadCase::load(
        Path::new(&format!("config/loadcases/{case}.toml")),
        &model.input_defaults(),
        dt,
    )
    .unwrap();
    let synth = Synth::rig_dbc(2, seed);
    let ticks = lc.ticks();
    measured::synthesize(case, model.as_mut(), &mut lc, ticks, &synth)
}

fn free(args: &[&str]) -> Vec<FreeSpec> {
    args.iter().map(|a| FreeSpec::parse(a).unwrap()).collect()
}

const FREE: [&str; 6] = [
    "spring.*.leaves[*].thickness_mm=*0.8..1.6",
    "friction.coulomb_n=500..6000",
    "friction.beta_c_loading_mm=0.3..5",
    "friction.beta_c_unloading_mm=0.3..5",
    "spring.*.eye_radial_stiffness_n_per_mm=20000..150000",
    "delay_ms=0..5",
];

/// `--free` for the three friction parameters, as the command line takes them.
fn friction_flags() -> Vec<String> {
    FREE[1..4]
        .iter()
        .flat_map(|f| ["--free".to_string(), f.to_string()])
        .collect()
}

/// (key, truth) of the fitted parameters.
const TRUTH: [(&str, f64); 6] = [
    ("spring.*.leaves[*].thickness_mm", 1.25),
    ("friction.coulomb_n", 3000.0),
    ("friction.beta_c_loading_mm", 2.0),
    ("friction.beta_c_unloading_mm", 1.0),
    ("spring.*.eye_radial_stiffness_n_per_mm", 60000.0),
    ("delay_ms", 2.0),
];

#[test]
fn the_fit_recovers_a_known_spring_from_noisy_quantised_delayed_k1_to_k8() {
    let cases = ["K1", "K2", "K3", "K4", "K5", "K6", "K7", "K8"];
    let (runs, errs): (Vec<Measured>, Vec<Vec<f64>>) = cases
        .iter()
        .enumerate()
        .map(|(i, c)| measure(c, 7 + i as u64))
        .unzip();
    let start = start_text();
    let problem = fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &start,
        free(&FREE),
        &runs,
        None,
    )
    .unwrap();
    let r = fit::fit(&problem, Options::default(), &mut Quiet);
    let mut report = String::new();
    for p in &r.params {
        report.push_str(&format!(
            "{}: start {} fitted {} ± {:?} identifiable {}\n",
            p.key, p.start, p.value, p.se, p.identifiable
        ));
    }
    for t in &r.targets {
        report.push_str(&format!(
            "{}: rms {} (start {})\n",
            t.port, t.rms, t.rms_start
        ));
    }
    report.push_str(&format!(
        "cost {} from {}, {} evaluations\n",
        r.cost, r.start_cost, r.evaluations
    ));
    for (p, (key, truth)) in r.params.iter().zip(TRUTH) {
        assert_eq!(p.key, key);
        if p.identifiable {
            let se = p.se.unwrap();
            assert!(
                (p.value - truth).abs() <= 2.0 * se,
                "{key}: {} is {} standard errors from the truth {truth}\n{report}",
                p.value,
                (p.value - truth).abs() / se
            );
        } else {
            assert_eq!(p.value, p.start, "{report}");
        }
    }
    // The residual is the measurement error, no more: per target, its RMS against the RMS of
    // the error that was put into that column (noise and quantisation).
    for t in &r.targets {
        let i = Synth::rig_dbc(2, 0)
            .ports
            .iter()
            .position(|p| *p == t.port)
            .unwrap();
        let given = (errs.iter().map(|e| e[i] * e[i]).sum::<f64>() / errs.len() as f64).sqrt();
        assert!(
            t.rms <= 1.1 * given,
            "{}: residual RMS {} against a measurement error of {given}\n{report}",
            t.port,
            t.rms
        );
    }
    let identified = r.params.iter().filter(|p| p.identifiable).count();
    assert!(identified >= 5, "{report}");
    eprintln!("{report}");
}

#[test]
fn the_fitted_config_is_complete_and_says_what_was_fitted() {
    let (k1, _) = measure("K1", 3);
    let start = start_text();
    let problem = fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &start,
        free(&[
            "friction.coulomb_n=500..6000",
            "spring.*.leaves[*].thickness_mm=*1.0..1.5",
        ]),
        &[k1],
        Some(&[TargetSpec::parse("z.fz_n").unwrap()]),
    )
    .unwrap();
    let r = fit::fit(
        &problem,
        Options {
            starts: 1,
            ..Options::default()
        },
        &mut Quiet,
    );
    let text = fit::fitted_text(&problem, &r, "start.toml");
    assert!(text.starts_with(fit::HEADER_OPEN), "{text}");
    assert!(text.contains("# fitted friction.coulomb_n = "), "{text}");
    assert!(text.contains("# RMS residual z.fz_n = "), "{text}");
    // It builds, and it is the fitted model: its residuals are the fit's.
    let m = model_of(&text);
    assert_eq!(m.step_ns(), 1_000_000);
    let again = fit::fitted_text(&problem, &r, "start.toml");
    assert_eq!(again, text, "deterministic");
    assert!(
        (r.params[0].value - 3000.0).abs() < 200.0,
        "{}",
        r.params[0].value
    );
}

fn problem_err(free_args: &[&str], runs: &[Measured]) -> String {
    match fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &rig_text(),
        free(free_args),
        runs,
        None,
    ) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("{free_args:?} was taken"),
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let (k1, _) = measure("K1", 1);
    // A value outside what the model takes, at a bound.
    let e = problem_err(
        &["spring.clamp_length_mm=100..5000"],
        std::slice::from_ref(&k1),
    );
    assert!(e.contains("--free spring.clamp_length_mm=100..5000"), "{e}");
    assert!(e.contains("refuses the upper bound 5000"), "{e}");
    // A key that is not there.
    let e = problem_err(&["friction.no_such_key=1..2"], std::slice::from_ref(&k1));
    assert!(e.contains("names no key"), "{e}");
    // A NaN in a column.
    let mut nan = k1.clone();
    nan.columns[4].values[100] = f64::NAN;
    let e = problem_err(&["friction.coulomb_n=500..6000"], &[nan]);
    assert!(e.contains("column `z.fz_n`: sample 100 is NaN"), "{e}");
    // What drives the model but is not measured is held at its default, and said so.
    let mut no_brake = k1.clone();
    no_brake.columns.retain(|c| c.name != "brake.fx_n");
    let p = fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &rig_text(),
        free(&["friction.coulomb_n=500..6000"]),
        &[no_brake],
        None,
    )
    .unwrap();
    let held = p.held();
    assert_eq!(held.len(), 1);
    assert!(
        held[0].1.contains(&("brake.fx_n".to_string(), 0.0)),
        "{held:?}"
    );
    assert!(
        held[0].1.iter().all(|(p, _)| !p.ends_with(".mode")),
        "{held:?}"
    );
    // No target: only what drives the model.
    let mut inputs_only = k1.clone();
    inputs_only.columns.retain(|c| c.name == "z.z_mm");
    let e = problem_err(&["friction.coulomb_n=500..6000"], &[inputs_only]);
    assert!(e.contains("no target column"), "{e}");
    // A column that is no port.
    let mut odd = k1.clone();
    odd.columns[3].name = "z.zz_mm".into();
    let e = problem_err(&["friction.coulomb_n=500..6000"], &[odd]);
    assert!(e.contains("column `z.zz_mm` is not a port"), "{e}");
    // A target asked for that drives the model.
    let e = match fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &rig_text(),
        free(&["friction.coulomb_n=500..6000"]),
        std::slice::from_ref(&k1),
        Some(&[TargetSpec::parse("z.z_mm").unwrap()]),
    ) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a driving input taken as a target"),
    };
    assert!(e.contains("drives the model"), "{e}");
    // A delay longer than the run.
    let mut short = k1.clone();
    short.times.truncate(3);
    for c in &mut short.columns {
        c.values.truncate(3);
    }
    let e = problem_err(&["delay_ms=0..50"], &[short]);
    assert!(e.contains("shorter than the delay's bounds"), "{e}");
}

/// β from a run with no reversal: a monotone ramp never leaves the envelope's approach, so
/// the data cannot say how fast it approaches; the fit says so and keeps the start value.
#[test]
fn a_parameter_the_data_does_not_see_is_reported_and_left_at_its_start() {
    let (k1, _) = measure("K1", 5);
    // Only the first rising quarter of K1's sine after its hold: no reversal.
    let keep = 750;
    let mut ramp = k1.clone();
    ramp.times.truncate(keep);
    for c in &mut ramp.columns {
        c.values.truncate(keep);
    }
    let problem = fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &rig_text(),
        free(&[
            "friction.coulomb_n=500..6000",
            "friction.beta_c_unloading_mm=0.3..5",
        ]),
        &[ramp],
        None,
    )
    .unwrap();
    let r = fit::fit(&problem, Options::default(), &mut Quiet);
    let beta = &r.params[1];
    assert!(!beta.identifiable, "{beta:?}");
    assert_eq!(beta.value, 1.5);
    assert!(beta.se.is_none());
    assert!(r.params[0].identifiable, "{:?}", r.params[0]);
}

#[test]
fn a_model_that_fails_at_the_start_is_named() {
    let (k1, _) = measure("K1", 2);
    let mut wild = k1.clone();
    // A displacement no spring reaches: the step cannot converge.
    for v in &mut wild.columns[3].values {
        *v *= 100.0;
    }
    let r = fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &rig_text(),
        free(&["friction.coulomb_n=500..6000"]),
        &[wild],
        None,
    );
    match r {
        Err(FitError::Start(e)) => assert!(e.to_string().contains("step failed"), "{e}"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("a failing model was taken"),
    }
}

/// K1 replayed through the whole stack on the spring `truth` (a config text), recorded into
/// `s/rec/K1/`.
fn record_k1(s: &Scratch, truth: &str) {
    common::record_case_on(s, truth, "config/loadcases/K1.toml");
}

/// The truth recorded by leafhil itself (`replay --record`: the loop's own inputs and outputs,
/// no noise) is fitted back from its `loop.csv` through the command line; the fitted config is
/// complete (`bench` takes it) and the JSON says what was found.
#[test]
fn leafhil_fit_takes_a_record_and_writes_a_config_every_command_takes() {
    let s = Scratch::new("fit-record");
    record_k1(&s, &truth_text());
    let (record, fitted) = (s.s("rec/K1/loop.csv"), s.s("fitted.toml"));
    let mut args = vec!["fit", &record, "--config", CONFIG];
    let flags = friction_flags();
    args.extend(flags.iter().map(String::as_str));
    args.extend([
        "--target", "z.fz_n", "-o", &fitted, "--json", "--starts", "1",
    ]);
    let (ok, out, err) = leafhil(&args);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let coulomb = v["params"][0]["value"].as_f64().unwrap();
    assert!((coulomb - 3000.0).abs() < 1.0, "{out}");
    let beta = v["params"][1]["value"].as_f64().unwrap();
    assert!((beta - 2.0).abs() < 0.01, "{out}");
    let beta = v["params"][2]["value"].as_f64().unwrap();
    assert!((beta - 1.0).abs() < 0.01, "{out}");
    assert_eq!(v["targets"][0]["port"], "z.fz_n");
    assert!(v["targets"][0]["rms"].as_f64().unwrap() < 1.0, "{out}");
    let (ok, _, err) = leafhil(&["bench", &s.s("fitted.toml"), "--json"]);
    assert!(ok, "the fitted config does not bench: {err}");
}

#[test]
fn leafhil_fit_names_a_bad_argument_and_a_bad_file() {
    let s = Scratch::new("fit-bad");
    let (k1, _) = measure("K1", 4);
    std::fs::write(s.p("K1.csv"), measured::write_csv(&k1)).unwrap();
    let fit = |free: &str, file: &str| {
        leafhil(&[
            "fit",
            file,
            "--config",
            CONFIG,
            "--free",
            free,
            "-o",
            &s.s("o.toml"),
        ])
    };
    let (ok, _, err) = fit("friction.coulomb_n=6000..500", &s.s("K1.csv"));
    assert!(!ok);
    assert!(
        err.contains("--free friction.coulomb_n=6000..500: the bounds are reversed"),
        "{err}"
    );
    // A gap in the time column and a NaN, each named with its file.
    let text = std::fs::read_to_string(s.p("K1.csv")).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.drain(1000..1500);
    std::fs::write(s.p("gap.csv"), lines.join("\n")).unwrap();
    let (ok, _, err) = fit("friction.coulomb_n=500..6000", &s.s("gap.csv"));
    assert!(!ok);
    assert!(
        err.contains("gap.csv") && err.contains("a gap of 0.5010 s"),
        "{err}"
    );
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut f: Vec<&str> = lines[20].split(',').collect();
    f[5] = "NaN";
    lines[20] = f.join(",");
    std::fs::write(s.p("nan.csv"), lines.join("\n")).unwrap();
    let (ok, _, err) = fit("friction.coulomb_n=500..6000", &s.s("nan.csv"));
    assert!(!ok);
    assert!(
        err.contains("nan.csv:21") && err.contains("not a finite number"),
        "{err}"
    );
    assert!(
        !s.p("o.toml").exists(),
        "no config is written for a failed fit"
    );
}

/// Ctrl-C (SIGINT) stops the search and keeps the best config so far, marked as stopped.
#[test]
fn ctrl_c_keeps_the_best_config_so_far() {
    let s = Scratch::new("fit-stop");
    let mut paths = Vec::new();
    for (i, c) in ["K1", "K2", "K7"].iter().enumerate() {
        let (m, _) = measure(c, 20 + i as u64);
        let p = s.s(&format!("{c}.csv"));
        std::fs::write(&p, measured::write_csv(&m)).unwrap();
        paths.push(p);
    }
    let out = s.s("fitted.toml");
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_leafhil"));
    cmd.arg("fit").args(&paths).args(["--config", CONFIG]);
    cmd.args(friction_flags())
        .args(["--starts", "50", "-o", &out]);
    let (mut child, line, rest) = spawn_until_line_with_rest(&mut cmd, "leafhil fit: search", 50);
    assert!(line.contains("evaluations"), "{line}");
    child.signal(libc::SIGINT);
    let status = child.wait_within(std::time::Duration::from_secs(60));
    let err = rest.join().unwrap();
    assert!(status.success(), "{err}");
    assert!(err.contains("stopped (Ctrl-C)"), "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("STOPPED before the end"), "{text}");
    leafhil::config::parse(Path::new(CONFIG), &text).unwrap();
}

/// The record's rig side as RPC-III (`export --format rpc3`: the displacement it was driven
/// with, the force it answered), fitted through the channels' names: the force comes back to
/// the RPC-III file's float32 resolution.
#[test]
fn an_rpc3_response_file_is_fitted_through_its_channel_names() {
    let s = Scratch::new("fit-rpc3");
    record_k1(
        &s,
        &rig_text().replace("coulomb_n = 2500", "coulomb_n = 3000"),
    );
    let (ok, _, err) = leafhil(&[
        "export",
        &s.s("rec/K1"),
        "--format",
        "rpc3",
        "--ports",
        "in:z.z_mm,out:z.fz_n",
        "-o",
        &s.s("k1.rsp"),
    ]);
    assert!(ok, "{err}");
    let (ok, out, err) = leafhil(&[
        "fit",
        &s.s("k1.rsp"),
        "--config",
        CONFIG,
        "--free",
        "friction.coulomb_n=500..6000",
        "-o",
        &s.s("f.toml"),
        "--json",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((v["x"][0].as_f64().unwrap() - 3000.0).abs() < 0.01, "{out}");
    assert!(v["targets"][0]["rms"].as_f64().unwrap() < 0.01, "{out}");
}

/// A rig that logs at 500 Hz against the model's 1 kHz: the inputs are resampled to the
/// model's step (as `replay` resamples a trace), each measured sample compared at its own time.
#[test]
fn data_at_another_rate_than_the_model_is_resampled() {
    let (k1, _) = measure("K1", 9);
    let mut slow = k1.clone();
    let keep: Vec<usize> = (0..k1.times.len()).step_by(2).collect();
    slow.times = keep.iter().map(|&k| k1.times[k]).collect();
    for (c, d) in slow.columns.iter_mut().zip(&k1.columns) {
        c.values = keep.iter().map(|&k| d.values[k]).collect();
    }
    let problem = fit::Problem::new(
        &DiskFiles,
        Path::new(CONFIG),
        &rig_text(),
        free(&[
            "friction.coulomb_n=500..6000",
            "friction.beta_c_loading_mm=0.3..5",
            "friction.beta_c_unloading_mm=0.3..5",
            "delay_ms=0..5",
        ]),
        &[slow],
        Some(&[TargetSpec::parse("z.fz_n").unwrap()]),
    )
    .unwrap();
    // Every measured sample but those before the delay's upper bound (0, 2 and 4 ms).
    assert_eq!(problem.residual_count(), 3500 - 3);
    let r = fit::fit(&problem, Options::default(), &mut Quiet);
    for (p, truth) in r.params.iter().zip([3000.0, 2.0, 1.0, 2.0]) {
        let se = p.se.unwrap();
        assert!(
            (p.value - truth).abs() <= 3.0 * se,
            "{}: {} ± {se} against {truth}",
            p.key,
            p.value
        );
    }
}
