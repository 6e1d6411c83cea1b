//! Config errors and where they are: [`ConfigError`] names file, line, key and value; the
//! line comes from the TOML parser's own spans ([`Spans`]), never from searching the text, so
//! an array element's error points at that element and a type error names its key.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::ModelError;
use crate::table::Table;

/// A config error with the place it was found.
#[derive(Debug, Error)]
pub struct ConfigError {
    /// The file (or, for an inline text, the outer file and its key).
    pub file: PathBuf,
    /// 1-based line, where it could be located.
    pub line: Option<usize>,
    /// Dotted key, for example `spring.front.leaves[1].thickness_mm`.
    pub key: Option<String>,
    /// The offending value as written.
    pub value: Option<String>,
    /// What is wrong and, where it helps, how to fix it.
    pub reason: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(k) = &self.key {
            write!(f, ": key `{k}`")?;
        }
        if let Some(v) = &self.value {
            write!(f, " = {v}")?;
        }
        write!(f, ": {}", self.reason)
    }
}

/// Where the config files a config names (an assembly's parts, a bogie's equalizer leaf)
/// come from. This crate does no I/O itself: the `leafhil` library reads them from disk
/// (regular files only, size-bounded); an FMU or a record hands them in, or gives them inline.
pub trait Files {
    /// The whole text of `path`.
    fn read(&self, path: &Path) -> std::io::Result<String>;
}

/// No files at all: every nested config must be given inline as `text` (as a record stores
/// it). Reading one is an error that says so.
pub struct NoFiles;

impl Files for NoFiles {
    fn read(&self, _path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "no file access here: give the nested config inline as `text`",
        ))
    }
}

/// Config text with its origin, for locating keys in messages, and where the files it names
/// are read from.
pub struct Source<'a> {
    /// The file the text came from (or the outer file and key of an inline text).
    pub path: &'a Path,
    /// The config text.
    pub text: &'a str,
    /// Where nested config files are read from.
    pub files: &'a dyn Files,
    /// What the keys the text leaves out mean.
    pub defaults: Defaults,
}

/// What a config's absent keys mean where that has changed over leafhil's life: today's
/// ([`Defaults::TODAY`]), or an older record's, so that it is rebuilt as it was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Defaults {
    /// The stack of a spring that does not say (`spring.stack`).
    pub stack: super::schema::StackKind,
    /// Whether a spring has per-leaf stress outputs (`spring.leaf_stress_outputs`).
    pub leaf_stress_outputs: bool,
}

impl Default for Defaults {
    fn default() -> Self {
        Self::TODAY
    }
}

impl Defaults {
    /// Today's defaults.
    pub const TODAY: Defaults = Defaults {
        stack: super::schema::StackKind::Tied,
        leaf_stress_outputs: true,
    };
    /// The defaults of records of format 3 ("leafhil loop record 3"), made before the tied
    /// stack: a spring's stack was summed and had no per-leaf outputs.
    pub const RECORD_3: Defaults = Defaults {
        stack: super::schema::StackKind::Summed,
        leaf_stress_outputs: false,
    };
}

impl Source<'_> {
    /// The line of `key` (or of its nearest parent the file writes), from the parser's spans.
    pub fn line_of(&self, key: &str) -> Option<usize> {
        locate(self.text, key)
    }

    /// An error at `key` with the value as written and the reason; the line from the parser's spans.
    pub fn err(
        &self,
        key: &str,
        value: impl fmt::Display,
        reason: impl Into<String>,
    ) -> ConfigError {
        ConfigError {
            file: self.path.to_path_buf(),
            line: self.line_of(key),
            key: Some(key.to_string()),
            value: Some(value.to_string()),
            reason: reason.into(),
        }
    }

    /// `v` if finite and > 0, else an error at `key`.
    pub fn positive(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, v, "must be a finite number > 0"))
        }
    }

    /// `v` if finite and ≥ 0, else an error at `key`.
    pub fn nonneg(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, v, "must be a finite number ≥ 0"))
        }
    }

    /// A value inside `[lo, hi]`: for material data, where a number far outside what any
    /// steel has is a typo (a missing unit prefix), not a spring.
    pub fn within(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(self.err(key, v, format!("must be within {lo}…{hi}")))
        }
    }

    /// `v` if finite, else an error at `key`.
    pub fn finite(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(key, v, "must be a finite number"))
        }
    }

    /// A table from `xs` and `ys` (scaled to SI), or an error at `key` naming why not.
    pub fn table(
        &self,
        key: &str,
        x: &[f64],
        xs: f64,
        y: &[f64],
        ys: f64,
    ) -> Result<Table, ConfigError> {
        Table::new(
            key,
            x.iter().map(|v| v * xs).collect(),
            y.iter().map(|v| v * ys).collect(),
        )
        .map_err(|e| self.err(key, format!("{x:?} / {y:?}"), e.to_string()))
    }

    /// A model's construction error, placed at `key`.
    pub fn model(&self, key: &str, e: ModelError) -> ConfigError {
        let value = match &e {
            ModelError::Parameter { value, .. } => value.to_string(),
            _ => "(as configured)".to_string(),
        };
        self.err(key, value, e.to_string())
    }
}

/// The line and value span of every key, array element and table of a TOML text, with dotted
/// keys as errors write them (`spring.front.leaves[1].thickness_mm`, `rx[0].bind.SIG`).
pub struct Spans {
    text_len: usize,
    /// (key, line of the key (1-based), span of the value).
    entries: Vec<(String, usize, Range<usize>)>,
    newlines: Vec<usize>,
}

impl Spans {
    /// Best effort: a text that does not parse has no spans (its error carries the line).
    pub fn parse(text: &str) -> Self {
        let newlines = text
            .char_indices()
            .filter(|(_, c)| *c == '\n')
            .map(|(i, _)| i)
            .collect();
        let mut s = Self {
            text_len: text.len(),
            entries: Vec::new(),
            newlines,
        };
        if let Ok(root) = toml::de::DeTable::parse(text) {
            s.walk_table("", root.get_ref());
        }
        s
    }

    /// 1-based line of byte `offset`.
    pub fn line_at(&self, offset: usize) -> usize {
        self.newlines
            .partition_point(|&n| n < offset.min(self.text_len))
            + 1
    }

    fn walk_table(&mut self, prefix: &str, t: &toml::de::DeTable<'_>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.get_ref().to_string()
            } else {
                format!("{prefix}.{}", k.get_ref())
            };
            let line = self.line_at(k.span().start);
            self.entries.push((key.clone(), line, v.span()));
            self.walk_value(&key, v);
        }
    }

    fn walk_value(&mut self, key: &str, v: &toml::Spanned<toml::de::DeValue<'_>>) {
        match v.get_ref() {
            toml::de::DeValue::Table(t) => self.walk_table(key, t),
            toml::de::DeValue::Array(a) => {
                for (i, e) in a.iter().enumerate() {
                    let k = format!("{key}[{i}]");
                    let line = self.line_at(e.span().start);
                    self.entries.push((k.clone(), line, e.span()));
                    self.walk_value(&k, e);
                }
            }
            _ => {}
        }
    }

    /// The line of `key`; a key the file does not write (a default) falls back to the nearest
    /// parent that it does write.
    pub fn line_of(&self, key: &str) -> Option<usize> {
        let mut k = key;
        loop {
            if let Some(e) = self.entries.iter().find(|e| e.0 == k) {
                return Some(e.1);
            }
            let cut = k.rfind(['.', '['])?;
            k = &k[..cut];
        }
    }

    /// The innermost key whose value covers byte `offset`.
    pub fn key_at(&self, offset: usize) -> Option<&str> {
        self.entries
            .iter()
            .filter(|e| e.2.start <= offset && offset < e.2.end.max(e.2.start + 1))
            .min_by_key(|e| e.2.end - e.2.start)
            .map(|e| e.0.as_str())
    }
}

/// The line of a dotted key in TOML `text` (see [`Spans::line_of`]).
pub fn locate(text: &str, key: &str) -> Option<usize> {
    Spans::parse(text).line_of(key)
}

/// Reads a config-like file through `files`, naming it if it cannot be read.
pub fn read_text(files: &dyn Files, path: &Path) -> Result<String, ConfigError> {
    files.read(path).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        value: None,
        reason: format!("cannot read: {e}"),
    })
}

/// Deserializes TOML text (unknown keys are errors), naming the file and line of a failure.
pub fn from_toml<T: serde::de::DeserializeOwned>(
    path: &Path,
    text: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let spans = Spans::parse(text);
        let span = e.span();
        let key = span.as_ref().and_then(|s| spans.key_at(s.start));
        let value = span.as_ref().and_then(|s| text.get(s.clone())).map(|v| {
            let v = v.trim();
            match v.char_indices().nth(60) {
                Some((i, _)) => format!("{}…", &v[..i]),
                None => v.to_string(),
            }
        });
        ConfigError {
            file: path.to_path_buf(),
            line: span.map(|s| spans.line_at(s.start)),
            key: key.map(str::to_string),
            // A value the parser points into; a missing key points at its table, not a value.
            value: value.filter(|v| key.is_some() && !v.starts_with('[') && !v.contains('\n')),
            reason: e.message().trim().to_string(),
        }
    })
}
