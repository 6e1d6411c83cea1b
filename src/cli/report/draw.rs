//! Drawing: line plots and histograms as SVG (plotters), saved beside a PNG (resvg). Knows
//! plots, not records.

use std::path::Path;

use plotters::prelude::*;

use super::{ReportError, io};

/// A named polyline and its colour.
pub type Series = (String, Vec<(f64, f64)>, RGBColor);

fn bounds(series: &[Series]) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (_, pts, _) in series {
        // Non-finite points (a NaN rate, an inf from a faulted step) do not set the axes.
        for &(x, y) in pts.iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
            b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
        }
    }
    let pad = |lo: f64, hi: f64| {
        if !(lo.is_finite() && hi.is_finite()) {
            // Nothing to draw: a unit box, never ±inf (plotters would not finish).
            (-1.0, 1.0)
        } else if hi - lo < 1e-9 {
            (lo - 1.0, hi + 1.0)
        } else {
            (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        }
    };
    let (x0, x1) = pad(b.0, b.1);
    let (y0, y1) = pad(b.2, b.3);
    (x0, x1, y0, y1)
}

fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    xl: &str,
    yl: &str,
    series: &[Series],
) -> Result<(), String> {
    let (x0, x1, y0, y1) = bounds(series);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(xl)
        .y_desc(yl)
        .draw()
        .map_err(|e| e.to_string())?;
    for (name, pts, color) in series {
        let c = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    if series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// One plot as SVG text.
pub(crate) fn plot(title: &str, xl: &str, yl: &str, series: &[Series]) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        draw(&root, title, xl, yl, series)?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

/// Two plots stacked, sharing the x axis (seed 001 Fig. 6 layout).
pub fn plot2(
    title: [&str; 2],
    xl: &str,
    yl: [&str; 2],
    top: &[Series],
    bottom: &[Series],
) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (a, b) = root.split_vertically(380);
        draw(&a, title[0], xl, yl[0], top)?;
        draw(&b, title[1], xl, yl[1], bottom)?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

/// A histogram of (upper edge µs, count) buckets as SVG.
pub fn histogram(title: &str, buckets: &[(u32, u32)]) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let xmax = buckets.iter().map(|b| b.0).max().unwrap_or(1).max(1);
        let ymax = buckets.iter().map(|b| b.1).max().unwrap_or(1).max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(0u32..xmax + 1, (1u32..ymax + 1).log_scale())
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("wake latency [µs]")
            .y_desc("cycles")
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(
                buckets
                    .iter()
                    .map(|&(x, c)| Rectangle::new([(x - 1, 1), (x, c.max(1))], BLUE.filled())),
            )
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

/// Writes `stem.svg` and `stem.png`.
pub fn save(
    dir: &Path,
    stem: &str,
    svg: &str,
    fonts: &resvg::usvg::fontdb::Database,
) -> Result<(), ReportError> {
    let sp = dir.join(format!("{stem}.svg"));
    std::fs::write(&sp, svg).map_err(io(&sp))?;
    let pp = dir.join(format!("{stem}.png"));
    let mut opt = resvg::usvg::Options::default();
    *opt.fontdb_mut() = fonts.clone();
    let tree = resvg::usvg::Tree::from_str(svg, &opt).map_err(|e| ReportError::Bad {
        file: sp.clone(),
        reason: e.to_string(),
    })?;
    let size = tree.size().to_int_size();
    let mut pix = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).ok_or_else(|| {
        ReportError::Bad {
            file: pp.clone(),
            reason: "empty image".into(),
        }
    })?;
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pix.as_mut(),
    );
    pix.save_png(&pp).map_err(|e| ReportError::Bad {
        file: pp.clone(),
        reason: e.to_string(),
    })
}

pub(crate) fn series(name: &str, x: &[f64], y: &[f64], c: RGBColor) -> Series {
    (
        name.to_string(),
        x.iter().copied().zip(y.iter().copied()).collect(),
        c,
    )
}
