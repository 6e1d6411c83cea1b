//! Reading the files a user names (configs, DBCs, traces): regular files only, up to a size
//! limit, so that `/dev/zero`, a FIFO or a runaway file is an error at once instead of a hang
//! or an exhausted memory. Owns nothing else.

use std::io::Read;
use std::path::Path;

/// Largest model or HIL config, DBC \[bytes\].
pub(crate) const MAX_CONFIG_BYTES: u64 = 64 << 20;
/// Largest trace (candump, ASC or BLF log, CSV, RPC-III file) \[bytes\].
pub(crate) const MAX_TRACE_BYTES: u64 = 4 << 30;

/// `path` opened for reading, if it is a regular file of at most `limit` bytes (read it
/// streaming: a file that grows past the limit is the reader's to stop).
pub(crate) fn open_bounded(path: &Path, limit: u64) -> std::io::Result<std::fs::File> {
    let f = std::fs::File::open(path)?;
    let meta = f.metadata()?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    if meta.len() > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "{} bytes, more than the {} MiB leafhil reads",
                meta.len(),
                limit >> 20
            ),
        ));
    }
    Ok(f)
}

/// The whole of `path`, if it is a regular file of at most `limit` bytes.
pub(crate) fn read_bounded(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    let f = open_bounded(path, limit)?;
    let meta = f.metadata()?;
    let mut bytes = Vec::with_capacity(usize::try_from(meta.len().min(limit)).unwrap_or(0));
    // `take`: a file that grows while it is read still stops at the limit.
    f.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("grew past the {} MiB leafhil reads", limit >> 20),
        ));
    }
    Ok(bytes)
}

/// As [`read_bounded`], as UTF-8 text.
pub(crate) fn read_text_bounded(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_bounded(path, limit)?)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.utf8_error()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_and_directories_are_refused_at_once() {
        for p in ["/dev/zero", "/dev/null", "/"] {
            let e = read_bounded(Path::new(p), MAX_CONFIG_BYTES).unwrap_err();
            assert!(e.to_string().contains("not a regular file"), "{p}: {e}");
        }
        let e = read_bounded(Path::new("Cargo.toml"), 10).unwrap_err();
        assert!(e.to_string().contains("more than"), "{e}");
        assert!(read_text_bounded(Path::new("Cargo.toml"), MAX_CONFIG_BYTES).is_ok());
    }
}
