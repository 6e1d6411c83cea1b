//! Reading a loop record's columns for a report. Owns nothing but the parse of `loop.csv`.

use std::path::Path;

use super::{ReportError, io};

/// The columns of a loop record.
pub struct LoopData {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl LoopData {
    pub fn load(path: &Path) -> Result<Self, ReportError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(String::from)
            .collect();
        let mut rows = Vec::new();
        for (i, l) in lines.enumerate() {
            let r: Result<Vec<f64>, _> = l.split(',').map(str::parse::<f64>).collect();
            let r = r.map_err(|_| ReportError::Bad {
                file: path.into(),
                reason: format!("line {}: not numbers", i + 2),
            })?;
            if r.len() != header.len() {
                return Err(ReportError::Bad {
                    file: path.into(),
                    reason: format!("line {}: truncated", i + 2),
                });
            }
            rows.push(r);
        }
        if rows.is_empty() {
            return Err(ReportError::Bad {
                file: path.into(),
                reason: "the record holds no cycles: nothing to report".into(),
            });
        }
        Ok(Self { header, rows })
    }

    pub fn col(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.header.iter().position(|h| h == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}
