//! The fit's report: an HTML page with, per measured run, each target's hysteresis loop
//! (the response over the axis's driving input, measured and fitted) and its residual over
//! time; the parameters with start, fitted value, standard error and bounds; the targets' RMS
//! residuals; the correlation matrix. Plots are the record report's ([`crate::cli::report`]).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;
use plotters::style::colors::{BLUE, RED};

use leafhil::fit::{FitResult, Problem, RunSeries};
use leafhil::model::Model;

use crate::cli::report::{draw, fonts};

/// The start model's ports, for finding each target's driving input.
pub struct Ports {
    model: Box<dyn Model>,
}

impl Ports {
    /// The ports of `model`.
    pub fn of(model: Box<dyn Model>) -> Self {
        Self { model }
    }

    /// The input that drives `target`'s axis in a run whose first input row is `row`.
    fn driver(&self, target: &str, row: &[f64]) -> Option<usize> {
        let axis = target.rsplit_once('.')?.0;
        let drives = leafhil::fit::data::driving(self.model.as_ref(), row);
        let prefix = format!("{axis}.");
        self.model.inputs().iter().enumerate().position(|(i, p)| {
            drives.get(i).copied().unwrap_or(false)
                && p.name.starts_with(&prefix)
                && !p.name.ends_with(".mode")
        })
    }
}

fn run_plots(
    run: &RunSeries,
    ports: &Ports,
    dir: &Path,
    stem: &str,
    fonts: &resvg::usvg::fontdb::Database,
    html: &mut String,
) -> anyhow::Result<()> {
    let _ = writeln!(html, "<h2>{}</h2>", run.name);
    for (t, (port, measured, model)) in run.targets.iter().enumerate() {
        let time = &run.times;
        let residual: Vec<f64> = model.iter().zip(measured).map(|(a, b)| a - b).collect();
        if let Some(i) = run.inputs.first().and_then(|row| ports.driver(port, row)) {
            let x: Vec<f64> = run.inputs.iter().map(|r| r[i]).collect();
            let input = &ports.model.inputs()[i].name;
            let svg = draw::plot(
                &format!("{port} over {input}"),
                input,
                port,
                &[
                    draw::series("measured", &x, measured, BLUE),
                    draw::series("fitted", &x, model, RED),
                ],
            )
            .map_err(anyhow::Error::msg)?;
            let name = format!("{stem}_{t}_loop");
            draw::save(dir, &name, &svg, fonts)?;
            let _ = writeln!(html, "<img src=\"{name}.png\" alt=\"{name}\">");
        }
        let svg = draw::plot(
            &format!("{port}: fitted − measured"),
            "t [s]",
            port,
            &[draw::series("residual", time, &residual, RED)],
        )
        .map_err(anyhow::Error::msg)?;
        let name = format!("{stem}_{t}_residual");
        draw::save(dir, &name, &svg, fonts)?;
        let _ = writeln!(html, "<img src=\"{name}.png\" alt=\"{name}\">");
    }
    Ok(())
}

fn tables(r: &FitResult, html: &mut String) {
    html.push_str(
        "<h2>Parameters</h2><table><tr><th>parameter</th><th>start</th><th>fitted</th>\
         <th>standard error</th><th>bounds</th></tr>\n",
    );
    for p in &r.params {
        let (v, se) = if p.identifiable {
            (
                format!("{:.6}", p.value),
                p.se.map_or_else(|| "-".into(), |s| format!("{s:.3e}")),
            )
        } else {
            (
                "(start)".into(),
                "not identifiable: the data does not determine it".into(),
            )
        };
        let _ = writeln!(
            html,
            "<tr><td style=\"text-align:left\">{}</td><td>{:.6}</td><td>{v}</td><td>{se}</td>\
             <td>{}..{}</td></tr>",
            p.key, p.start, p.lo, p.hi
        );
    }
    html.push_str("</table><h2>Targets</h2><table><tr><th>target</th><th>weight</th><th>scale</th><th>RMS at start</th><th>RMS fitted</th></tr>\n");
    for t in &r.targets {
        let _ = writeln!(
            html,
            "<tr><td style=\"text-align:left\">{}</td><td>{}</td><td>{:.4} {u}</td><td>{:.4} {u}</td><td>{:.4} {u}</td></tr>",
            t.port,
            t.weight,
            t.scale,
            t.rms_start,
            t.rms,
            u = t.unit
        );
    }
    html.push_str("</table><h2>Correlations</h2><table><tr><th></th>");
    for i in 0..r.params.len() {
        let _ = write!(html, "<th>{i}</th>");
    }
    html.push_str("</tr>\n");
    for (i, row) in r.correlation.iter().enumerate() {
        let _ = write!(html, "<tr><th>{i}: {}</th>", r.params[i].key);
        for c in row {
            let _ = write!(html, "<td>{c:.3}</td>");
        }
        html.push_str("</tr>\n");
    }
    let _ = writeln!(
        html,
        "</table><p>cost ½Σr² {:.6e} (start {:.6e}), {} residuals, {} evaluations, {} searches{}.</p>",
        r.cost,
        r.start_cost,
        r.residuals,
        r.evaluations,
        r.searches,
        if r.stopped {
            "; stopped before the end"
        } else {
            ""
        }
    );
}

/// Writes `dir/index.html` and its plots.
pub fn write(
    problem: &Problem<'_>,
    r: &FitResult,
    ports: &Ports,
    dir: &Path,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let fonts = fonts();
    let series = problem
        .series(&r.x)
        .map_err(|e| anyhow::anyhow!("the fitted model: {e}"))?;
    let mut html = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>leafhil fit</title><style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #999;padding:3px 8px;text-align:right}img{max-width:900px;display:block;margin:1em 0}</style></head><body><h1>leafhil fit</h1>\n",
    );
    tables(r, &mut html);
    for (k, run) in series.iter().enumerate() {
        run_plots(run, ports, dir, &format!("run{k}"), &fonts, &mut html)?;
    }
    html.push_str("</body></html>\n");
    let p = dir.join("index.html");
    std::fs::write(&p, html).with_context(|| format!("writing {}", p.display()))?;
    Ok(())
}
