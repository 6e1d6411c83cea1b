//! Config files as leafhil reads them from disk: the model's (their schema and validation are
//! [`leafhil_model::config`]'s, re-exported here) and the HIL set-up that binds a model to CAN
//! ([`hil`]) with its fault scenarios ([`faults`]).
//!
//! Owns reading config files (regular files only, size-bounded: [`DiskFiles`]) and the HIL
//! schema. Every error names the file, the key, the value and the line; nothing here panics on
//! input.

pub mod faults;
pub mod hil;

use std::path::Path;

pub use leafhil_model::config::*;

/// Reads the config files a config names from disk: regular files only, at most
/// 64 MiB each, so `/dev/zero` or a FIFO is an error at once.
pub struct DiskFiles;

impl Files for DiskFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        crate::files::read_text_bounded(path, crate::files::MAX_CONFIG_BYTES)
    }
}

/// Reads a config-like file from disk, naming it if it cannot be read.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    leafhil_model::config::read_text(&DiskFiles, path)
}

/// Reads, parses and validates a model config file.
pub fn load(path: &Path) -> Result<Built, ConfigError> {
    leafhil_model::config::load(&DiskFiles, path)
}

/// [`load`] with the meaning of absent keys given: a record's of an older format.
pub fn load_with(path: &Path, defaults: Defaults) -> Result<Built, ConfigError> {
    leafhil_model::config::load_with(&DiskFiles, path, defaults)
}

/// Parses model config text; `path` is used in messages, and the files it names are read
/// from disk relative to it.
pub fn parse(path: &Path, text: &str) -> Result<Built, ConfigError> {
    leafhil_model::config::parse(&DiskFiles, path, text)
}

/// An assembly's parts, each built on its own (for `leafhil bench`), named by prefix; for a
/// spring or bogie file, that one model under the name "".
pub fn load_parts(path: &Path) -> Result<Vec<(String, Built)>, ConfigError> {
    leafhil_model::config::load_parts(&DiskFiles, path)
}

/// [`load_parts`] of a config's text; the files it names are read from disk relative to `path`.
pub fn parse_parts(path: &Path, text: &str) -> Result<Vec<(String, Built)>, ConfigError> {
    leafhil_model::config::parse_parts(&DiskFiles, path, text)
}

/// The model config text a record stores: the file with every file it names inlined.
pub fn record_text(path: &Path) -> Result<String, ConfigError> {
    leafhil_model::config::record_text(&DiskFiles, path)
}

/// The config text with its origin, files read from disk.
pub(crate) fn source<'a>(path: &'a Path, text: &'a str) -> Source<'a> {
    Source {
        path,
        text,
        files: &DiskFiles,
        defaults: Default::default(),
    }
}
