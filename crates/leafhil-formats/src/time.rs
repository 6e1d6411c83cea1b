//! Civil (UTC) dates from and to days since 1970-01-01, for the headers that carry a
//! Windows `SYSTEMTIME` (BLF), an ISO 8601 date (RPC-III) or a Vector ASC date. H. Hinnant's algorithms, exact
//! over the whole proleptic Gregorian calendar.

/// (year, month 1–12, day 1–31) of `days` since 1970-01-01.
pub fn civil_of_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    // Both are in 1..=31 and 1..=12 by construction.
    (
        y,
        u32::try_from(m).unwrap_or(1),
        u32::try_from(d).unwrap_or(1),
    )
}

/// Days since 1970-01-01 of a civil date (month 1–12, day 1–31; not checked here).
pub fn days_of_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = i64::from(m);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// `YYYY-MM-DDTHH:MM:SS` (UTC) of Unix time `secs`.
pub fn iso8601(secs: u64) -> String {
    let days = i64::try_from(secs / 86_400).unwrap_or(0);
    let sod = secs % 86_400;
    let (y, m, d) = civil_of_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}",
        sod / 3600,
        (sod / 60) % 60,
        sod % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_round_trip_and_match_the_calendar() {
        assert_eq!(civil_of_days(0), (1970, 1, 1));
        // 2026-12-14 is day 20 801 (a Monday).
        assert_eq!(days_of_civil(2026, 12, 14), 20_801);
        assert_eq!(civil_of_days(20_801), (2026, 12, 14));
        assert_eq!(days_of_civil(2000, 2, 29), 11_016);
        for d in (-800_000..800_000).step_by(997) {
            let (y, m, dd) = civil_of_days(d);
            assert_eq!(days_of_civil(y, m, dd), d);
        }
        assert_eq!(iso8601(1_797_285_806), "2026-12-14T22:03:26");
    }
}
