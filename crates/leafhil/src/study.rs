//! One task of a design study: a design (a config with settings written over its keys) played
//! straight into its model over a load case or a CSV trace, or put on the virtual bench, each
//! giving flat, named metrics. What a study's task runs, on whichever engine runs it (the
//! Python package's `leafhil.study` on a thread, a Ray or a Dask worker).
//!
//! Owns the case-to-model path without a bus: no DBC map, no quantisation, no clock, so the
//! figures are the spring's, not the link's (a replay through the whole stack is
//! [`crate::replay::session`]'s). It reads no file: the config and the cases arrive as text,
//! with the names their errors carry, so a task runs the same on a machine that has none of
//! the study's files. Nothing here schedules: the caller's engine does.

use std::path::{Path, PathBuf};

use leafhil_fit::path::{self, Setting};
use leafhil_model::Model;
use leafhil_model::bench;
use leafhil_model::config::{Built, ConfigError};

use crate::replay::rig::Stimulus;
use crate::replay::session::{CaseStats, Tracker};
use crate::replay::stimulus::StimulusError;

/// The case name that puts a design on the virtual bench instead of playing a case.
pub const BENCH: &str = "bench";

/// Why a design or one of its tasks could not be run: the library's message, with the file,
/// line, key and value where there are some.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// A setting that cannot be written into the config (its path, why).
    #[error("{config}: setting {path}: {reason}")]
    Setting {
        /// The design's config.
        config: PathBuf,
        /// The key path.
        path: String,
        /// Why not.
        reason: String,
    },
    /// The model refuses the design's config, or a load case's.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A load case or trace that cannot be played.
    #[error(transparent)]
    Stimulus(#[from] StimulusError),
    /// The design's own error (a setting, its config), repeated for each of its cases.
    #[error("{0}")]
    Design(String),
    /// A case this path cannot play, or a bench of a model that is not a spring.
    #[error("{file}: {reason}")]
    Case {
        /// The case (or the config, for the bench).
        file: PathBuf,
        /// Why not.
        reason: String,
    },
}

/// A case as text: `file` names it in errors and its extension says its kind (`.toml` a load
/// case, `.csv` a trace); the name [`BENCH`] is the virtual bench.
#[derive(Debug, Clone)]
pub struct CaseText {
    /// What a study's row calls it (`K1`, a trace's stem, `bench`).
    pub name: String,
    /// The file it came from.
    pub file: PathBuf,
    /// Its content.
    pub text: String,
}

/// A metric's name and value (SI or as its name's unit says; NaN where the model has no port
/// for it).
pub type Metric = (&'static str, f64);

/// `text` with each `(key path, setting)` written over it (see [`path::apply`]); `config`
/// names the file in the error.
pub fn design_text(
    config: &Path,
    text: &str,
    settings: &[(String, Setting)],
) -> Result<String, StudyError> {
    path::apply(text, settings).map_err(|reason| StudyError::Setting {
        config: config.to_path_buf(),
        path: settings
            .iter()
            .map(|(p, _)| p.as_str())
            .find(|p| reason.contains(&format!("`{p}`")))
            .unwrap_or("")
            .to_string(),
        reason,
    })
}

/// The stimulus a case plays into `model`, and its length in model steps.
pub fn stimulus(
    case: &CaseText,
    model: &dyn Model,
) -> Result<(Box<dyn Stimulus>, u64), StudyError> {
    let plant = case.file.extension().is_some_and(|e| e == "toml")
        && crate::replay::plant::is_plant_file(&case.text);
    let known = matches!(
        case.file.extension().and_then(|e| e.to_str()),
        Some("toml" | "csv")
    );
    if plant || !known {
        return Err(StudyError::Case {
            file: case.file.clone(),
            reason: if plant {
                "a plant closes the loop through a rig: `leafhil replay` plays it, a study \
                 plays cases straight into the model"
            } else {
                "a study plays load cases (.toml) and CSV traces (.csv), or `bench`"
            }
            .into(),
        });
    }
    crate::replay::stimulus::from_text(&case.file, &case.text, model).map_err(StudyError::from)
}

/// The inputs a case plays, row by row (`ticks × inputs`, row-major), from the model's
/// defaults: what [`play`] feeds the model.
pub fn case_inputs(case: &CaseText, model: &dyn Model) -> Result<Vec<f64>, StudyError> {
    let (mut stim, ticks) = stimulus(case, model)?;
    let mut row = model.default_inputs();
    let n = usize::try_from(ticks)
        .ok()
        .and_then(|t| t.checked_mul(row.len()))
        .ok_or_else(|| StudyError::Case {
            file: case.file.clone(),
            reason: format!("{ticks} steps do not fit in memory"),
        })?;
    let mut all = Vec::with_capacity(n);
    for k in 0..ticks {
        stim.at(k, &mut row);
        all.extend_from_slice(&row);
    }
    Ok(all)
}

/// What one case did to a model.
#[derive(Debug, Clone)]
pub struct Played {
    /// The case's statistics, as a replay's summary has them.
    pub stats: CaseStats,
    /// The largest |leaf stress| over every `…stress_mpa` output and step \[MPa\] (NaN: no
    /// such output).
    pub peak_leaf_stress_mpa: f64,
    /// Steps that did not converge or saw invalid input.
    pub failed_steps: u64,
}

impl Played {
    /// Its figures by name ([`CASE_METRICS`]): the summary's and the peak leaf stress. A
    /// figure the model has no port for is NaN (the summary's ±∞ markers are not numbers a
    /// table should average).
    pub fn metrics(&self) -> Vec<Metric> {
        let s = &self.stats;
        let finite = |v: f64| if v.is_finite() { v } else { f64::NAN };
        let values = [
            s.ticks as f64 * 1e-3,
            finite(s.fz_min_n),
            finite(s.fz_max_n),
            s.seat_fx_absmax_n,
            finite(s.windup_min_mrad),
            finite(s.windup_max_mrad),
            finite(s.y_min_mm),
            finite(s.y_max_mm),
            s.fy_absmax_n,
            s.sbump_max_n,
            s.vertical_rate_n_per_mm,
            s.hysteresis_j,
            finite(s.equalizer_min_mrad),
            finite(s.equalizer_max_mrad),
            self.peak_leaf_stress_mpa,
            self.failed_steps as f64,
        ];
        CASE_METRICS.into_iter().zip(values).collect()
    }
}

/// The metrics of a played case, in the order [`Played::metrics`] gives them.
pub const CASE_METRICS: [&str; 16] = [
    "duration_s",
    "fz_min_n",
    "fz_max_n",
    "seat_fx_absmax_n",
    "windup_min_mrad",
    "windup_max_mrad",
    "y_min_mm",
    "y_max_mm",
    "fy_absmax_n",
    "sbump_max_n",
    "vertical_rate_n_per_mm",
    "hysteresis_j",
    "equalizer_min_mrad",
    "equalizer_max_mrad",
    "peak_leaf_stress_mpa",
    "failed_steps",
];

/// The metrics of the bench, in the order [`bench_metrics`] gives them.
pub const BENCH_METRICS: [&str; 9] = [
    "bench.design_load_n",
    "bench.vertical_rate_n_per_m",
    "bench.torsional_rate_nm_per_rad",
    "bench.windup_rate_nm_per_rad",
    "bench.lateral_rate_n_per_m",
    "bench.longitudinal_rate_n_per_m",
    "bench.main_leaf_stress_mpa",
    "bench.peak_leaf_stress_mpa",
    "bench.hysteresis_j",
];

/// Plays `ticks` steps of `stim` into `model` from its present state, as the loop would but
/// without a bus: each step's inputs are the stimulus's at that tick.
pub fn play(model: &mut dyn Model, stim: &mut dyn Stimulus, ticks: u64, name: &str) -> Played {
    let names = model.output_names();
    let stress: Vec<usize> = (0..names.len())
        .filter(|&i| names[i].ends_with("stress_mpa"))
        .collect();
    let mut tracker = Tracker::new(name, &names);
    let mut input = model.default_inputs();
    let mut output: Vec<f64> = model.outputs().iter().map(|p| p.default).collect();
    let (mut peak, mut failed) = (f64::NAN, 0u64);
    for k in 0..ticks {
        stim.at(k, &mut input);
        if !model.step(&input, &mut output).ok() {
            failed += 1;
        }
        tracker.update(&output);
        for &i in &stress {
            peak = peak.max(output[i].abs());
        }
    }
    let mut stats = tracker.finish();
    stats.model_faults = failed;
    Played {
        stats,
        peak_leaf_stress_mpa: peak,
        failed_steps: failed,
    }
}

/// The virtual bench's figures of a spring: its tangent rates (SI), its design load, the main
/// leaf's and the most loaded leaf's stress, the friction loop's area where it has friction.
pub fn bench_metrics(config: &Path, built: Built) -> Result<Vec<Metric>, StudyError> {
    let Built::Spring {
        mut model,
        design_load,
        bench: set,
        ..
    } = built
    else {
        return Err(StudyError::Case {
            file: config.to_path_buf(),
            reason: "the bench measures a spring (`kind = \"spring\"`); this design is not one"
                .into(),
        });
    };
    let r = bench::run(&mut model, design_load, &set).map_err(|reason| StudyError::Case {
        file: config.to_path_buf(),
        reason: format!("bench: {reason}"),
    })?;
    let t = r.tangent;
    let peak = r
        .leaves
        .iter()
        .map(|l| l.peak_stress_mpa)
        .fold(f64::NAN, f64::max);
    let values = [
        r.design_load_n,
        t.vertical_rate_n_per_m,
        t.torsional_rate_nm_per_rad,
        t.windup_rate_nm_per_rad,
        t.lateral_rate_n_per_m,
        t.longitudinal_rate_n_per_m,
        r.main_leaf_stress_mpa,
        peak,
        r.hysteresis.as_ref().map_or(f64::NAN, |h| h.loop_area_j),
    ];
    Ok(BENCH_METRICS.into_iter().zip(values).collect())
}

/// One design over `cases`: the config text with `settings` written over it, built once and
/// reset before each case (each case starts from the model as built; the bench builds its own
/// spring, which it moves), each case's metrics or why it failed. A design the model refuses
/// fails every one of its cases with the same reason.
pub fn run_design(
    config: &Path,
    text: &str,
    settings: &[(String, Setting)],
    cases: &[CaseText],
) -> Vec<Result<Vec<Metric>, StudyError>> {
    let built = design_text(config, text, settings)
        .and_then(|t| Ok((crate::config::parse(config, &t)?, t)));
    let (built, text) = match built {
        Ok(b) => b,
        Err(e) => {
            let why = e.to_string();
            return cases
                .iter()
                .map(|_| Err(StudyError::Design(why.clone())))
                .collect();
        }
    };
    let mut model = built.into_model();
    cases
        .iter()
        .map(|case| {
            if case.name == BENCH {
                return bench_metrics(config, crate::config::parse(config, &text)?);
            }
            model.reset();
            let (mut stim, ticks) = stimulus(case, model.as_ref())?;
            Ok(play(model.as_mut(), stim.as_mut(), ticks, &case.name).metrics())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(rel: &str) -> (PathBuf, String) {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel);
        let t = std::fs::read_to_string(&p).unwrap();
        (p, t)
    }

    fn case(rel: &str) -> CaseText {
        let (file, text) = file(rel);
        let name = file.file_stem().unwrap().to_string_lossy().to_string();
        CaseText { name, file, text }
    }

    fn bench_case() -> CaseText {
        CaseText {
            name: BENCH.into(),
            file: PathBuf::new(),
            text: String::new(),
        }
    }

    fn get(m: &[Metric], name: &str) -> f64 {
        m.iter().find(|(n, _)| *n == name).unwrap().1
    }

    #[test]
    fn a_case_played_twice_on_one_design_gives_the_same_bits_and_the_bench_agrees() {
        let (p, t) = file("config/rig_spring.toml");
        let k1 = case("config/loadcases/K1.toml");
        let out = run_design(&p, &t, &[], &[k1.clone(), bench_case(), k1]);
        let [a, b, c] = [&out[0], &out[1], &out[2]].map(|r| r.as_ref().unwrap());
        assert_eq!(a.len(), c.len());
        for ((n, x), (_, y)) in a.iter().zip(c.iter()) {
            assert_eq!(x.to_bits(), y.to_bits(), "{n}: {x} then {y}");
        }
        // K1 is ±40 mm at 1 Hz: its fitted rate is the bench's vertical rate, give or take the
        // friction loop and the shortening over the stroke.
        let rate = get(a, "vertical_rate_n_per_mm");
        let bench = get(b, "bench.vertical_rate_n_per_m") * 1e-3;
        assert!(
            (rate / bench - 1.0).abs() < 0.1,
            "{rate} against {bench} N/mm"
        );
        assert!(get(a, "hysteresis_j") > 0.0);
        assert!(get(a, "peak_leaf_stress_mpa") > get(b, "bench.main_leaf_stress_mpa") * 0.5);
        assert_eq!(get(a, "failed_steps"), 0.0);
        assert_eq!(get(a, "duration_s"), 7.0);
    }

    #[test]
    fn a_stiffer_design_is_stiffer_and_the_inputs_are_the_ones_played() {
        let (p, t) = file("config/rig_spring.toml");
        let bench = [bench_case()];
        let base = run_design(&p, &t, &[], &bench).remove(0).unwrap();
        let thick = [(
            "spring.*.leaves[*].thickness_mm".to_string(),
            Setting::Number(16.0),
        )];
        let stiff = run_design(&p, &t, &thick, &bench).remove(0).unwrap();
        let r = |m: &[Metric]| get(m, "bench.vertical_rate_n_per_m");
        assert!(
            r(&stiff) > 1.05 * r(&base),
            "{} against {}",
            r(&stiff),
            r(&base)
        );

        let k2 = case("config/loadcases/K2.toml");
        let mut model = crate::config::parse(&p, &t).unwrap().into_model();
        let rows = case_inputs(&k2, model.as_ref()).unwrap();
        let n = model.inputs().len();
        let (mut stim, ticks) = stimulus(&k2, model.as_ref()).unwrap();
        assert_eq!(rows.len() as u64, ticks * n as u64);
        let mut row = model.default_inputs();
        for k in [0, ticks / 2, ticks - 1] {
            stim.at(k, &mut row);
            let at = usize::try_from(k).unwrap() * n;
            assert_eq!(row, rows[at..at + n], "tick {k}");
        }
        model.reset();
    }

    #[test]
    fn errors_name_the_setting_the_key_or_the_case() {
        let (p, t) = file("config/rig_spring.toml");
        let k1 = case("config/loadcases/K1.toml");
        let two = [k1.clone(), k1.clone()];
        let bad = [("spring.nothing[3].x".to_string(), Setting::Number(1.0))];
        let out = run_design(&p, &t, &bad, &two);
        for r in &out {
            let e = r.as_ref().unwrap_err().to_string();
            assert!(
                e.contains("spring.nothing[3].x") && e.contains("rig_spring.toml"),
                "{e}"
            );
        }
        let refused = [("spring.design_load_n".to_string(), Setting::Number(-5.0))];
        let e = run_design(&p, &t, &refused, &two)[1]
            .as_ref()
            .unwrap_err()
            .to_string();
        assert!(e.contains("design_load_n") && e.contains("-5"), "{e}");
        let mut odd = k1.clone();
        odd.file = PathBuf::from("case.blf");
        let e = run_design(&p, &t, &[], &[odd])
            .remove(0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("case.blf") && e.contains(".csv"), "{e}");
        let plant = case("config/plant/light_mass.toml");
        let e = run_design(&p, &t, &[], &[plant])
            .remove(0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("light_mass.toml") && e.contains("plant"), "{e}");
        let (bp, bt) = file("config/bogie_few_leaf_3.toml");
        let e = run_design(&bp, &bt, &[], &[bench_case()])
            .remove(0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not one"), "{e}");
    }
}
