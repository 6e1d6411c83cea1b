//! Reading a loop record's columns (`loop.csv`) into numbers, for reports and checks. Owns
//! nothing but that parse.

use std::path::{Path, PathBuf};

use thiserror::Error;

/// Why a record's columns could not be read.
#[derive(Debug, Error)]
pub enum ColumnsError {
    /// The file is there but is not a loop record's table.
    #[error("{file}: {reason}")]
    Bad {
        /// The file.
        file: PathBuf,
        /// What is wrong, with the line.
        reason: String,
    },
    /// The file could not be read.
    #[error("{file}: {cause}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
}

fn io(file: &Path) -> impl Fn(std::io::Error) -> ColumnsError + '_ {
    move |cause| ColumnsError::Io {
        file: file.to_path_buf(),
        cause,
    }
}

/// The columns of a loop record.
pub struct LoopData {
    /// The column names, as `loop.csv`'s header writes them (`t_ns`, `in:z.z_mm`, …).
    pub header: Vec<String>,
    /// One row per recorded cycle, as many numbers as the header has names.
    pub rows: Vec<Vec<f64>>,
}

impl LoopData {
    /// Reads `path` (a `loop.csv`): every row complete and numeric, at least one row.
    pub fn load(path: &Path) -> Result<Self, ColumnsError> {
        Self::load_before(path, None)
    }

    /// [`Self::load`] of the lines before `end_line` (1-based; the header is line 1): a
    /// killed run's record without its torn last row, which `verify` names.
    pub fn load_before(path: &Path, end_line: Option<usize>) -> Result<Self, ColumnsError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let mut lines = text.lines().take(end_line.map_or(usize::MAX, |l| l - 1));
        let header: Vec<String> = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(String::from)
            .collect();
        let mut rows = Vec::new();
        for (i, l) in lines.enumerate() {
            let r: Result<Vec<f64>, _> = l.split(',').map(str::parse::<f64>).collect();
            let r = r.map_err(|_| ColumnsError::Bad {
                file: path.into(),
                reason: format!("line {}: not numbers", i + 2),
            })?;
            if r.len() != header.len() {
                return Err(ColumnsError::Bad {
                    file: path.into(),
                    reason: format!("line {}: truncated", i + 2),
                });
            }
            rows.push(r);
        }
        if rows.is_empty() {
            return Err(ColumnsError::Bad {
                file: path.into(),
                reason: "the record holds no cycles: nothing to report".into(),
            });
        }
        Ok(Self { header, rows })
    }

    /// The column `name`, if the record has it.
    pub fn col(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.header.iter().position(|h| h == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}
