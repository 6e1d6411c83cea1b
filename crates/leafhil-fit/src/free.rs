//! Free parameters: what `--free KEY=LO..HI` says, checked against the start config, and
//! the config text at a point of the parameter space.
//!
//! Owns the argument grammar and writing values into the start document. Three kinds:
//! a key's value (`friction.coulomb_n=1000..5000`; a wildcard path ties every key it names to
//! one value), a scale of a group (`spring.*.leaves[*].thickness_mm=*0.8..1.2`: each key its
//! start value times one factor), and the measurement delay of the responses
//! (`delay_ms=0..5`), which is not a config key. Whether a value is one the model takes is
//! the model's own validation's say ([`crate::Problem::new`] builds it at both bounds).

use toml_edit::DocumentMut;

use crate::path::{KeyPath, set_number};

/// The name of the delay parameter: the responses' lag behind the inputs \[ms\].
pub const DELAY: &str = "delay_ms";

/// What a free parameter moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The keys' value itself, in the key's unit.
    Value,
    /// A factor on each key's start value (dimensionless; start 1).
    Scale,
    /// The lag of the measured responses behind the inputs \[ms\] (start 0).
    Delay,
}

/// One `--free` argument, parsed.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeSpec {
    /// The argument as given, for messages.
    pub arg: String,
    /// The key path (or [`DELAY`]).
    pub key: String,
    /// Lower bound, in the parameter's unit.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Value, scale or delay.
    pub kind: Kind,
}

/// A free-parameter argument that cannot be taken, naming the argument.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--free {arg}: {reason}")]
pub struct FreeError {
    /// The argument as given.
    pub arg: String,
    /// What is wrong, with the value.
    pub reason: String,
}

fn bound(arg: &str, s: &str) -> Result<f64, FreeError> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| FreeError {
            arg: arg.into(),
            reason: format!("bound `{}` is not a finite number", s.trim()),
        })
}

impl FreeSpec {
    /// Parses `KEY=LO..HI`, `KEY=*LO..HI` (a scale) or `delay_ms=LO..HI`.
    pub fn parse(arg: &str) -> Result<Self, FreeError> {
        let err = |reason: String| FreeError {
            arg: arg.into(),
            reason,
        };
        let (key, range) = arg
            .split_once('=')
            .ok_or_else(|| err("write KEY=LO..HI (or KEY=*LO..HI for a scale)".into()))?;
        let key = key.trim();
        let (scale, range) = match range.trim().strip_prefix('*') {
            Some(r) => (true, r),
            None => (false, range),
        };
        let (lo, hi) = range
            .split_once("..")
            .ok_or_else(|| err(format!("`{range}` is not a range LO..HI")))?;
        let (lo, hi) = (bound(arg, lo)?, bound(arg, hi)?);
        if lo >= hi {
            return Err(err(format!(
                "the bounds are reversed or empty: {lo} ≥ {hi}"
            )));
        }
        let kind = match (key == DELAY, scale) {
            (true, true) => {
                return Err(err("the delay is not a scale: write delay_ms=LO..HI".into()));
            }
            (true, false) => Kind::Delay,
            (false, true) => Kind::Scale,
            (false, false) => Kind::Value,
        };
        if kind == Kind::Scale && lo <= 0.0 {
            return Err(err(format!("a scale's bounds must be positive, not {lo}")));
        }
        if kind == Kind::Delay && (lo < -1000.0 || hi > 1000.0) {
            return Err(err(format!("a delay within ±1000 ms, not {lo}..{hi}")));
        }
        if kind != Kind::Delay {
            KeyPath::parse(key).map_err(err)?;
        }
        Ok(Self {
            arg: arg.into(),
            key: key.into(),
            lo,
            hi,
            kind,
        })
    }
}

/// A free parameter bound to the start document.
#[derive(Debug, Clone)]
pub struct Free {
    /// What the argument said.
    pub spec: FreeSpec,
    /// Its start value, in the parameter's unit (a scale starts at 1, the delay at 0 —
    /// each clamped into its bounds).
    pub start: f64,
    /// The keys it writes and their start values.
    pub keys: Vec<(String, f64)>,
    path: Option<KeyPath>,
}

impl Free {
    /// Binds `spec` to the start document: the keys must be there and be numbers, and a tied
    /// group must start at one value.
    pub fn bind(spec: FreeSpec, doc: &mut DocumentMut) -> Result<Self, FreeError> {
        let err = |reason: String| FreeError {
            arg: spec.arg.clone(),
            reason,
        };
        if spec.kind == Kind::Delay {
            return Ok(Self {
                start: 0.0_f64.clamp(spec.lo, spec.hi),
                spec,
                keys: Vec::new(),
                path: None,
            });
        }
        let path = KeyPath::parse(&spec.key).map_err(err)?;
        let keys = path.find(doc).map_err(err)?;
        let start = match spec.kind {
            Kind::Scale => 1.0_f64.clamp(spec.lo, spec.hi),
            _ => {
                let v = keys[0].1;
                if let Some((k, x)) = keys.iter().find(|(_, x)| *x != v) {
                    return Err(err(format!(
                        "the keys differ at the start ({} = {v}, {k} = {x}): a group is fitted \
                         by one value only when it starts at one; fit a scale instead \
                         (KEY=*LO..HI)",
                        keys[0].0
                    )));
                }
                if !(spec.lo..=spec.hi).contains(&v) {
                    return Err(err(format!(
                        "the start value {v} lies outside the bounds {}..{}",
                        spec.lo, spec.hi
                    )));
                }
                v
            }
        };
        Ok(Self {
            spec,
            start,
            keys,
            path: Some(path),
        })
    }

    /// Writes value `x` of this parameter into `doc` (nothing for the delay).
    pub(crate) fn write(&self, doc: &mut DocumentMut, x: f64) {
        let Some(path) = &self.path else { return };
        let mut i = 0;
        path.visit(doc, &mut |_, v| {
            let base = self.keys.get(i).map_or(x, |k| k.1);
            set_number(
                v,
                match self.spec.kind {
                    Kind::Scale => base * x,
                    _ => x,
                },
            );
            i += 1;
        });
    }
}

/// The start document and its free parameters: config text at any point.
#[derive(Debug, Clone)]
pub struct Space {
    doc: DocumentMut,
    /// The free parameters, in argument order.
    pub free: Vec<Free>,
}

impl Space {
    /// Binds every spec to `text` (the start config); a key named twice is an error.
    pub fn new(text: &str, specs: Vec<FreeSpec>) -> Result<Self, FreeError> {
        let mut doc: DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| FreeError {
            arg: specs.first().map(|s| s.arg.clone()).unwrap_or_default(),
            reason: format!("the start config does not parse: {e}"),
        })?;
        let mut free: Vec<Free> = Vec::new();
        for spec in specs {
            let f = Free::bind(spec, &mut doc)?;
            let clash = free.iter().find(|g| {
                (f.spec.kind == Kind::Delay && g.spec.kind == Kind::Delay)
                    || g.keys
                        .iter()
                        .any(|(k, _)| f.keys.iter().any(|(j, _)| j == k))
            });
            if let Some(g) = clash {
                return Err(FreeError {
                    arg: f.spec.arg.clone(),
                    reason: format!("it frees a key that --free {} frees already", g.spec.arg),
                });
            }
            free.push(f);
        }
        Ok(Self { doc, free })
    }

    /// The start values.
    pub fn start(&self) -> Vec<f64> {
        self.free.iter().map(|f| f.start).collect()
    }

    /// The config text with parameter `i` at `x[i]`.
    pub fn text_at(&self, x: &[f64]) -> String {
        let mut doc = self.doc.clone();
        for (f, &v) in self.free.iter().zip(x) {
            f.write(&mut doc, v);
        }
        doc.to_string()
    }

    /// The delay \[s\] at `x` (0 when it is not free).
    pub fn delay_s(&self, x: &[f64]) -> f64 {
        self.free
            .iter()
            .zip(x)
            .find(|(f, _)| f.spec.kind == Kind::Delay)
            .map_or(0.0, |(_, &v)| v * 1e-3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const START: &str = "[spring]\nclamp_length_mm = 180 # seat\n[spring.front]\nleaves = [ \
                         { thickness_mm = 15 }, { thickness_mm = 14 } ]\n[spring.rear]\nleaves = \
                         [ { thickness_mm = 15 } ]\n[friction]\ncoulomb_n = 2500\n";

    #[test]
    fn arguments_parse_or_name_what_is_wrong() {
        let s = FreeSpec::parse("friction.coulomb_n=1000..5000").unwrap();
        assert_eq!((s.lo, s.hi, s.kind), (1000.0, 5000.0, Kind::Value));
        let s = FreeSpec::parse("spring.*.leaves[*].thickness_mm=*0.8..1.2").unwrap();
        assert_eq!((s.lo, s.hi, s.kind), (0.8, 1.2, Kind::Scale));
        assert_eq!(FreeSpec::parse("delay_ms=0..5").unwrap().kind, Kind::Delay);
        for (bad, says) in [
            ("friction.coulomb_n=5000..1000", "reversed"),
            ("friction.coulomb_n=1..1", "reversed or empty"),
            ("friction.coulomb_n", "KEY=LO..HI"),
            ("friction.coulomb_n=1-2", "not a range"),
            ("friction.coulomb_n=a..2", "`a` is not a finite number"),
            ("friction.coulomb_n=NaN..2", "not a finite number"),
            ("spring.x=*-1..2", "positive"),
            ("spring..x=1..2", "is not a key"),
            ("delay_ms=*1..2", "not a scale"),
        ] {
            let e = FreeSpec::parse(bad).unwrap_err();
            assert_eq!(e.arg, bad);
            assert!(e.to_string().contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_scale_moves_every_key_of_its_group_and_a_value_one_key() {
        let specs = vec![
            FreeSpec::parse("spring.*.leaves[*].thickness_mm=*0.5..2").unwrap(),
            FreeSpec::parse("friction.coulomb_n=1000..5000").unwrap(),
            FreeSpec::parse("delay_ms=0..5").unwrap(),
        ];
        let space = Space::new(START, specs).unwrap();
        assert_eq!(space.start(), vec![1.0, 2500.0, 0.0]);
        let text = space.text_at(&[1.1, 3000.5, 2.0]);
        assert!(text.contains("thickness_mm = 16.5"), "{text}");
        assert!(text.contains("thickness_mm = 15.400000000000002"), "{text}");
        assert!(text.contains("coulomb_n = 3000.5"), "{text}");
        assert!(text.contains("clamp_length_mm = 180 # seat"), "{text}");
        assert_eq!(space.delay_s(&[1.1, 3000.5, 2.0]), 2e-3);
    }

    #[test]
    fn the_start_document_refuses_a_missing_key_a_split_group_and_a_double() {
        let e = Space::new(
            START,
            vec![FreeSpec::parse("friction.beta_c_loading_mm=0.1..5").unwrap()],
        )
        .unwrap_err();
        assert!(e.reason.contains("names no key"), "{e}");
        let e = Space::new(
            START,
            vec![FreeSpec::parse("spring.*.leaves[*].thickness_mm=10..20").unwrap()],
        )
        .unwrap_err();
        assert!(e.reason.contains("the keys differ"), "{e}");
        let e = Space::new(
            START,
            vec![FreeSpec::parse("friction.coulomb_n=3000..5000").unwrap()],
        )
        .unwrap_err();
        assert!(e.reason.contains("outside the bounds"), "{e}");
        let e = Space::new(
            START,
            vec![
                FreeSpec::parse("spring.front.leaves[*].thickness_mm=*0.5..2").unwrap(),
                FreeSpec::parse("spring.front.leaves[1].thickness_mm=10..20").unwrap(),
            ],
        )
        .unwrap_err();
        assert!(e.reason.contains("frees already"), "{e}");
    }
}
