//! Exporting one side of a rig record as a log another tool plays: the frames the rig (or
//! the emulator) sent, from `bus.log` and `rig.json`, as a candump log `canplayer -I` plays
//! as it is (on the interface named), or as a Vector ASC log. Pure text in, text out.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::record::{RIG_FORMAT, Side};
use super::trace::{TraceError, parse_candump};

/// Why a rig record could not be exported.
#[derive(Debug, Error)]
pub enum ExportError {
    /// A file of the record could not be read.
    #[error("{}: cannot read: {cause}", file.display())]
    Read {
        /// The file.
        file: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
    /// `rig.json` is missing what the export needs, or is not a rig record's.
    #[error("{}: {reason}", file.display())]
    Meta {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// `bus.log` does not read as a candump log.
    #[error(transparent)]
    Log(#[from] TraceError),
    /// A frame the target format cannot carry.
    #[error("{}:{line}: {reason}", file.display())]
    Unsupported {
        /// The log.
        file: PathBuf,
        /// 1-based line of the frame.
        line: usize,
        /// Why the format cannot carry it.
        reason: String,
    },
}

/// The log formats a rig record exports to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// candump `-L` (`(sec.usec) iface id#data`).
    Log,
    /// Vector ASC, `timestamps absolute` from the record's start.
    Asc,
}

/// One side of the record in `dir` as log text; `iface` renames the interface (default: the
/// one the record names). Returns the text and the number of frames.
pub fn export(
    dir: &Path,
    side: Side,
    iface: Option<&str>,
    format: Format,
) -> Result<(String, usize), ExportError> {
    let mp = dir.join("rig.json");
    let meta_text = std::fs::read_to_string(&mp).map_err(|cause| ExportError::Read {
        file: mp.clone(),
        cause,
    })?;
    let bad = |reason: String| ExportError::Meta {
        file: mp.clone(),
        reason,
    };
    let meta: serde_json::Value =
        serde_json::from_str(&meta_text).map_err(|e| bad(format!("not JSON: {e}")))?;
    if meta["format"] != RIG_FORMAT {
        return Err(bad(format!(
            "format {}: expected \"{RIG_FORMAT}\"",
            meta["format"]
        )));
    }
    let key = match side {
        Side::Rig => "rig_tx_ids",
        Side::Emulator => "emulator_tx_ids",
    };
    let ids: Vec<(u32, bool)> = meta[key]
        .as_array()
        .ok_or_else(|| bad(format!("no `{key}` list")))?
        .iter()
        .map(|v| {
            let s = v.as_str().unwrap_or("");
            u32::from_str_radix(s, 16)
                .ok()
                .filter(|_| s.len() == 3 || s.len() == 8)
                .map(|id| (id, s.len() == 8))
                .ok_or_else(|| bad(format!("`{key}`: `{v}` is not a candump ID")))
        })
        .collect::<Result<_, _>>()?;
    let epoch_ns = meta["epoch_ns"]
        .as_u64()
        .ok_or_else(|| bad("no `epoch_ns`".into()))?;
    let rec_iface = meta["iface"]
        .as_str()
        .ok_or_else(|| bad("no `iface`".into()))?;
    let iface = iface.unwrap_or(rec_iface);
    let lp = dir.join("bus.log");
    let log = std::fs::read_to_string(&lp).map_err(|cause| ExportError::Read {
        file: lp.clone(),
        cause,
    })?;
    let (lines, _) = parse_candump(&lp, &log, |_, _| true)?;
    let mut out = String::new();
    // Whole microseconds, as candump stamps them and the recorder wrote them.
    let t0_us = epoch_ns / 1000;
    if format == Format::Asc {
        let date = asc_date(epoch_ns);
        let _ = writeln!(out, "date {date}");
        out.push_str("base hex  timestamps absolute\ninternal events logged\n");
        out.push_str("// version 9.0.0\n");
        let _ = writeln!(out, "Begin Triggerblock {date}");
        out.push_str("   0.000000 Start of measurement\n");
    }
    let mut n = 0;
    for (i, l) in lines.iter().enumerate() {
        let f = &l.frame;
        if !ids.contains(&(f.raw_id(), f.is_extended())) {
            continue;
        }
        n += 1;
        match format {
            Format::Log => {
                let us = (l.t_s * 1e6).round() as u64;
                let _ = writeln!(
                    out,
                    "({}.{:06}) {iface} {}",
                    us / 1_000_000,
                    us % 1_000_000,
                    crate::can::frame::candump_text(f)
                );
            }
            Format::Asc => {
                if f.is_fd() {
                    return Err(ExportError::Unsupported {
                        file: lp.clone(),
                        line: i + 1,
                        reason: "CAN FD frames are not exported to ASC: use --format log".into(),
                    });
                }
                let id = if f.is_extended() {
                    format!("{:X}x", f.raw_id())
                } else {
                    format!("{:X}", f.raw_id())
                };
                let rel = ((l.t_s * 1e6).round() as u64).saturating_sub(t0_us);
                let _ = write!(
                    out,
                    "{:>4}.{:06} 1  {id:<15} Tx   d {}",
                    rel / 1_000_000,
                    rel % 1_000_000,
                    f.data().len()
                );
                for b in f.data() {
                    let _ = write!(out, " {b:02X}");
                }
                out.push('\n');
            }
        }
    }
    if format == Format::Asc {
        out.push_str("End TriggerBlock\n");
    }
    Ok((out, n))
}

/// `Mon Dec 14 10:00:00.000 pm 2026` (UTC), the ASC header's date.
fn asc_date(epoch_ns: u64) -> String {
    let secs = epoch_ns / 1_000_000_000;
    let ms = (epoch_ns / 1_000_000) % 1000;
    let days = (secs / 86_400) as i64;
    let sod = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    const WD: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    const MON: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    let (h, mi, s) = (sod / 3600, (sod / 60) % 60, sod % 60);
    let (h12, ampm) = match h {
        0 => (12, "am"),
        1..=11 => (h, "am"),
        12 => (12, "pm"),
        _ => (h - 12, "pm"),
    };
    format!(
        "{} {} {d:02} {h12:02}:{mi:02}:{s:02}.{ms:03} {ampm} {y}",
        WD[days.rem_euclid(7) as usize],
        MON[(m - 1) as usize]
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn asc_date_is_the_calendar_date() {
        // 2026-12-14 22:03:26.5 UTC, a Monday.
        let ns = 1_797_285_806_500_000_000u64;
        assert_eq!(super::asc_date(ns), "Mon Dec 14 10:03:26.500 pm 2026");
        assert_eq!(super::asc_date(0), "Thu Jan 01 12:00:00.000 am 1970");
    }
}
