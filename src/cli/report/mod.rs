//! Reports of recorded runs: per case, force against deflection, commands and responses over
//! time, and for K1–K3 the vertical force over the brake-cylinder displacement in the manner of
//! seed 001 Fig. 6; the jitter histogram of a real-time run; an HTML page and a Markdown table
//! that a person reads first.
//!
//! Rooms by idea: a record's columns are the library's ([`leafhil::replay::columns`]),
//! [`draw`] (plots as SVG with plotters, rasterised to PNG with resvg — pure Rust; text uses
//! the system's fonts where it finds them), and here the assembling of one case and of the
//! whole report. It lives in the binary so that the library does not pull in a plotting stack.

pub(crate) mod draw;

pub use leafhil::replay::columns::LoopData;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use std::f64::consts::PI;

use plotters::style::colors::{BLACK, BLUE, CYAN, GREEN, MAGENTA, RED};
use thiserror::Error;

use draw::{histogram, plot, plot2, save, series};
use leafhil::replay::session::{CaseStats, Tracker};

/// Why a report could not be made.
#[derive(Debug, Error)]
pub enum ReportError {
    /// A record or an output is not what a report needs.
    #[error("{file}: {reason}")]
    Bad {
        /// The file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{file}: {cause}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The operating system's error.
        cause: std::io::Error,
    },
    /// A record's `loop.csv` could not be read.
    #[error(transparent)]
    Columns(#[from] leafhil::replay::columns::ColumnsError),
}

fn io(file: &Path) -> impl Fn(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        file: file.to_path_buf(),
        cause: source,
    }
}

pub fn case(
    dir: &Path,
    out: &Path,
    fonts: &resvg::usvg::fontdb::Database,
) -> Result<(CaseStats, Vec<String>, Option<String>), ReportError> {
    let name = dir
        .file_name()
        .map_or("case".into(), |n| n.to_string_lossy().to_string());
    let lp = dir.join("loop.csv");
    let verified = leafhil::replay::record::verify(dir).ok();
    // A killed run's record: its whole rows, the torn last one left out, and said so.
    let killed = verified.as_ref().and_then(|v| v.killed.clone());
    let torn = killed
        .as_ref()
        .and_then(|k| k.torn.as_ref().map(|t| t.line));
    let d = LoopData::load_before(&lp, torn)?;
    // The deadline of each row: cycles an overrun skipped show as the gaps they were.
    let t: Vec<f64> = d
        .col("t_ns")
        .map(|v| v.iter().map(|ns| ns * 1e-9).collect())
        .unwrap_or_else(|| (0..d.rows.len()).map(|k| k as f64 * 1e-3).collect());
    let mut figs = Figures {
        out,
        fonts,
        name: &name,
        images: Vec::new(),
    };
    // A spring's plots for a spring, or for an assembly's first spring (its ports under a
    // prefix); a bogie's or a truck's equalizer and axle loads wherever it has them.
    if let Some(p) = spring_prefix(&d.header) {
        spring_plots(&d, &lp, &t, &p, &mut figs)?;
    }
    equalizer_plots(&d, &t, &mut figs)?;
    let images = figs.images;
    let outs: Vec<String> = d
        .header
        .iter()
        .filter_map(|h| h.strip_prefix("out:").map(String::from))
        .collect();
    let refs: Vec<&str> = outs.iter().map(String::as_str).collect();
    let first_out = d
        .header
        .iter()
        .position(|h| h.starts_with("out:"))
        .unwrap_or(d.header.len());
    let mut tr = Tracker::new(&name, &refs);
    for r in &d.rows {
        tr.update(&r[first_out..]);
    }
    let mut s = tr.finish();
    s.verified = verified.as_ref().map(|v| v.first_mismatch.is_none());
    let cut = killed.map(|k| {
        let at = k
            .last_cycle
            .map_or("before its first row".into(), |c| format!("at cycle {c}"));
        format!(
            "cut short: the run was killed {at} and never finalised; {} whole rows here{}",
            d.rows.len(),
            torn.map_or(String::new(), |l| format!(
                ", loop.csv line {l} (torn) left out"
            ))
        )
    });
    Ok((s, images, cut))
}

/// Where a case's figures go, and which it made.
struct Figures<'a> {
    out: &'a Path,
    fonts: &'a resvg::usvg::fontdb::Database,
    /// The case's name, each figure's prefix.
    name: &'a str,
    /// The figures' stems, in order.
    images: Vec<String>,
}

impl Figures<'_> {
    /// Saves plot `svg` (or the plotter's refusal) as `<name>_<what>`.
    fn add(&mut self, what: &str, svg: Result<String, String>) -> Result<(), ReportError> {
        let stem = format!("{}_{what}", self.name);
        let svg = svg.map_err(|reason| ReportError::Bad {
            file: self.out.to_path_buf(),
            reason,
        })?;
        save(self.out, &stem, &svg, self.fonts)?;
        self.images.push(stem);
        Ok(())
    }
}

/// A spring's figures (its ports under prefix `p`) from `loop.csv` (`lp`) at times `t`
/// \[s\]: force against deflection, commands and responses over time, and for K1–K3 the
/// comparison with seed 001's Fig. 6.
fn spring_plots(
    d: &LoopData,
    lp: &Path,
    t: &[f64],
    p: &str,
    figs: &mut Figures,
) -> Result<(), ReportError> {
    let name = figs.name;
    let need = |c: &str| {
        d.col(c).ok_or_else(|| ReportError::Bad {
            file: lp.to_path_buf(),
            reason: format!("no column {c}"),
        })
    };
    let what = if p.is_empty() {
        String::new()
    } else {
        format!("{} ", p.trim_end_matches('.'))
    };
    let (z, fz) = (
        need(&format!("out:{p}z.z_mm"))?,
        need(&format!("out:{p}z.fz_n"))?,
    );
    figs.add(
        "force_deflection",
        plot(
            &format!("{name}: {what}vertical force against deflection"),
            "z [mm]",
            "Fz [N]",
            &[series("Fz", &z, &fz, RED)],
        ),
    )?;
    let mut top = vec![series("z [mm]", t, &need(&format!("in:{p}z.z_mm"))?, BLUE)];
    let mut bottom = vec![series(
        "Fz [kN]",
        t,
        &fz.iter().map(|v| v / 1e3).collect::<Vec<_>>(),
        RED,
    )];
    for (col, label, c) in [
        (format!("in:{p}brake.fx_n"), "brake force [kN]", GREEN),
        (format!("in:{p}y.fy_n"), "lateral force [kN]", MAGENTA),
    ] {
        if let Some(v) = d.col(&col)
            && v.iter().any(|x| *x != 0.0)
        {
            bottom.push(series(
                label,
                t,
                &v.iter().map(|x| x / 1e3).collect::<Vec<_>>(),
                c,
            ));
        }
    }
    if let Some(y) = d.col(&format!("out:{p}y.y_mm"))
        && y.iter().any(|v| v.abs() > 1e-6)
    {
        top.push(series("y [mm]", t, &y, MAGENTA));
    }
    figs.add(
        "timeseries",
        plot2(
            [
                &format!("{name}: {what}commands"),
                &format!("{name}: {what}responses"),
            ],
            "t [s]",
            ["mm", "kN"],
            &top,
            &bottom,
        ),
    )?;
    if matches!(name, "K1" | "K2" | "K3") {
        let bx = need(&format!("out:{p}brake.x_mm"))?;
        figs.add(
            "fig6",
            plot2(
                [
                    &format!("{name}: vertical force (cf. seed 001 Fig. 6, above)"),
                    &format!("{name}: displacement of the brake cylinder (below)"),
                ],
                "t [s]",
                ["Fz [N]", "brake cylinder x [mm]"],
                &[series("Fz", t, &fz, RED)],
                &[series("brake x", t, &bx, BLUE)],
            ),
        )?;
    }
    Ok(())
}

/// The prefix of the first spring's ports in a record's header: `Some("")` for a spring,
/// `Some("front.left.")` for an assembly's, `None` without one.
fn spring_prefix(header: &[String]) -> Option<String> {
    header.iter().find_map(|h| {
        let p = h.strip_prefix("out:")?.strip_suffix("z.fz_n")?;
        (p.is_empty() || p.ends_with('.')).then(|| p.to_string())
    })
}

/// For a model with equalizers (a bogie, a truck): the equalizer bending angles in degrees
/// (seed 000 §3.1 reports ±5° on a broken dirt road) with their moments, and every axle
/// end's vertical force over its commanded deflection.
fn equalizer_plots(d: &LoopData, t: &[f64], figs: &mut Figures) -> Result<(), ReportError> {
    let name = figs.name;
    let outs = |f: &dyn Fn(&str) -> bool| -> Vec<String> {
        d.header
            .iter()
            .filter_map(|h| h.strip_prefix("out:"))
            .filter(|h| f(h))
            .map(String::from)
            .collect()
    };
    let angles = outs(&|h| h.ends_with("equalizer_angle_mrad"));
    if angles.is_empty() {
        return Ok(());
    }
    let colors = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];
    let col = |c: &str| d.col(&format!("out:{c}")).unwrap_or_default();
    let label = |c: &str, tail: &str| {
        c.strip_suffix(tail)
            .unwrap_or(c)
            .trim_end_matches('.')
            .to_string()
    };
    let deg: Vec<_> = angles
        .iter()
        .zip(colors)
        .map(|(c, k)| {
            let v: Vec<f64> = col(c).iter().map(|m| m * 1e-3 * 180.0 / PI).collect();
            series(&label(c, "equalizer_angle_mrad"), t, &v, k)
        })
        .collect();
    let moments: Vec<_> = outs(&|h| h.ends_with("equalizer_moment_nm"))
        .iter()
        .zip(colors)
        .map(|(c, k)| {
            let v: Vec<f64> = col(c).iter().map(|m| m * 1e-3).collect();
            series(&label(c, "equalizer_moment_nm"), t, &v, k)
        })
        .collect();
    figs.add(
        "equalizer",
        plot2(
            [
                &format!("{name}: equalizer bending angle Δφ (seed 000 eq. 8)"),
                &format!("{name}: equalizer bending moment C_M·Δφ"),
            ],
            "t [s]",
            ["Δφ [deg]", "M [kN·m]"],
            &deg,
            &moments,
        ),
    )?;
    // Axle ends: a spring seat's `z.fz_n`, a bogie's `axleN.left|right.fz_n`.
    let ends = outs(&|h| {
        h.ends_with("z.fz_n")
            || (h.contains("axle") && (h.ends_with("left.fz_n") || h.ends_with("right.fz_n")))
    });
    let mut cmd = Vec::new();
    let mut force = Vec::new();
    for (c, k) in ends.iter().zip(colors) {
        let z = c.replace("z.fz_n", "z.z_mm").replace(".fz_n", ".z_mm");
        let l = c
            .strip_suffix(".z.fz_n")
            .or_else(|| c.strip_suffix(".fz_n"))
            .unwrap_or(c)
            .to_string();
        if let Some(v) = d.col(&format!("in:{z}")) {
            cmd.push(series(&l, t, &v, k));
        }
        let f: Vec<f64> = col(c).iter().map(|v| v / 1e3).collect();
        force.push(series(&l, t, &f, k));
    }
    figs.add(
        "axle_loads",
        plot2(
            [
                &format!("{name}: axle-end deflections (commands)"),
                &format!("{name}: axle-end vertical forces"),
            ],
            "t [s]",
            ["z [mm]", "Fz [kN]"],
            &cmd,
            &force,
        ),
    )?;
    Ok(())
}

/// The whole report: every case folder under `record` (or `record` itself), the jitter
/// histogram if the record has timing, `index.html` and `summary.md`.
pub fn write(record: &Path, out: &Path) -> Result<Vec<CaseStats>, ReportError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let fonts = fonts();
    let mut dirs: Vec<PathBuf> = if record.join("loop.csv").exists() {
        vec![record.to_path_buf()]
    } else {
        std::fs::read_dir(record)
            .map_err(io(record))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("loop.csv").exists())
            .collect()
    };
    dirs.sort();
    if dirs.is_empty() {
        return Err(ReportError::Bad {
            file: record.into(),
            reason: "no loop record (loop.csv) here".into(),
        });
    }
    let mut stats = Vec::new();
    let mut html = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>leafhil report</title><style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #999;padding:3px 8px;text-align:right}img{max-width:900px;display:block;margin:1em 0}</style></head><body><h1>leafhil report</h1>\n",
    );
    let mut md = String::from(
        "# leafhil report\n\n| case | s | Fz min N | Fz max N | max abs Fx N | wind-up range mrad | lateral range mm | rate N/mm | hysteresis J | S-bump max N | equalizer range mrad | verified |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut sections = String::new();
    let mut cut_short = Vec::new();
    for d in &dirs {
        let (s, imgs, cut) = case(d, out, &fonts)?;
        let _ = writeln!(
            md,
            "| {} | {} | {} |",
            s.name,
            s.cells().join(" | "),
            match s.verified {
                Some(true) => "yes",
                Some(false) => "NO",
                None => "-",
            }
        );
        let _ = writeln!(sections, "<h2>{}</h2>", s.name);
        if let Some(c) = cut {
            let _ = writeln!(sections, "<p><strong>{c}</strong></p>");
            cut_short.push(format!("{}: {c}", s.name));
        }
        for i in imgs {
            let _ = writeln!(sections, "<img src=\"{i}.png\" alt=\"{i}\">");
        }
        stats.push(s);
    }
    mark_cut_short(&mut html, &mut md, &cut_short);
    let timing = record.join("timing.json");
    if let Ok(t) = std::fs::read_to_string(&timing) {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&t) {
            let buckets: Vec<(u32, u32)> = v["histograms_us"]["wake_latency"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|p| {
                            let at = |i: usize| u32::try_from(p[i].as_u64()?).ok();
                            Some((at(0)?, at(1)?))
                        })
                        .collect()
                })
                .unwrap_or_default();
            if !buckets.is_empty() {
                let svg = histogram("wake latency", &buckets).map_err(|e| ReportError::Bad {
                    file: timing.clone(),
                    reason: e,
                })?;
                save(out, "jitter", &svg, &fonts)?;
                let l = &v["summary"]["wake_latency"];
                let _ = write!(
                    md,
                    "\n## Timing\n\n| | min | p50 | p90 | p99 | p99.9 | max |\n|---|---|---|---|---|---|---|\n| wake latency µs | {} | {} | {} | {} | {} | {} |\n\noverruns: {}\n",
                    l["min_us"],
                    l["p50_us"],
                    l["p90_us"],
                    l["p99_us"],
                    l["p999_us"],
                    l["max_us"],
                    v["summary"]["counters"]["overruns"]
                );
                sections.push_str("<h2>Timing</h2><img src=\"jitter.png\" alt=\"jitter\">\n");
            }
        }
    } else {
        md.push_str("\nTiming: this record has no timing.json (an in-process replay runs on the mock clock; record a real-time `leafhil run --record DIR` for timing).\n");
    }
    html.push_str(&markdown_table_to_html(&md));
    html.push_str(&sections);
    html.push_str("</body></html>\n");
    let hp = out.join("index.html");
    std::fs::write(&hp, html).map_err(io(&hp))?;
    let mp = out.join("summary.md");
    std::fs::write(&mp, md).map_err(io(&mp))?;
    Ok(stats)
}

/// A report of killed runs' records says so first, in both titles: these rows are not a
/// whole run's.
fn mark_cut_short(html: &mut String, md: &mut String, cut_short: &[String]) {
    if cut_short.is_empty() {
        return;
    }
    let list = cut_short.join("; ");
    *html = html.replacen(
        "leafhil report</title>",
        "leafhil report — CUT SHORT</title>",
        1,
    );
    *html = html.replacen(
        "<h1>leafhil report</h1>",
        &format!("<h1>leafhil report — CUT SHORT</h1><p><strong>{list}</strong></p>"),
        1,
    );
    *md = md.replacen(
        "# leafhil report\n",
        &format!("# leafhil report — CUT SHORT\n\n{list}\n"),
        1,
    );
}

/// The system's fonts, with "sans-serif" (what the plots ask for) mapped to a face this
/// machine has.
pub(crate) fn fonts() -> resvg::usvg::fontdb::Database {
    let mut fonts = resvg::usvg::fontdb::Database::new();
    fonts.load_system_fonts();
    let families: Vec<String> = fonts
        .faces()
        .flat_map(|f| f.families.iter().map(|(n, _)| n.clone()))
        .collect();
    if let Some(f) = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"]
        .iter()
        .find(|f| families.iter().any(|g| g == *f))
    {
        fonts.set_sans_serif_family(*f);
    } else if let Some(f) = families.first() {
        fonts.set_sans_serif_family(f.clone());
    }
    fonts
}

/// The Markdown summary's tables as HTML (only what `write` produces).
fn markdown_table_to_html(md: &str) -> String {
    let mut h = String::new();
    let mut in_table = false;
    for line in md.lines() {
        if line.starts_with('|') {
            if line.contains("---") {
                continue;
            }
            if !in_table {
                h.push_str("<table>");
                in_table = true;
            }
            let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
            h.push_str("<tr>");
            for c in cells {
                let _ = write!(h, "<td>{c}</td>");
            }
            h.push_str("</tr>\n");
        } else {
            if in_table {
                h.push_str("</table>\n");
                in_table = false;
            }
            if let Some(t) = line.strip_prefix("## ") {
                let _ = writeln!(h, "<h2>{t}</h2>");
            } else if !line.starts_with("# ") && !line.is_empty() {
                let _ = writeln!(h, "<p>{line}</p>");
            }
        }
    }
    if in_table {
        h.push_str("</table>\n");
    }
    h
}
