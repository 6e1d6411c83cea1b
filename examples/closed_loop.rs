//! A spring inside a closed loop through a rig, before a rig is at hand: a mass on the
//! emulated spring, driven near its resonance, the spring's force applied a delay later by a
//! servo of finite bandwidth. Prints, per loop delay, the energy the loop adds per cycle as a
//! share of the spring's own hysteresis energy, and whether the motion stayed bounded —
//! without compensation, with each polynomial extrapolation order over the known delay, and
//! with the adaptive quadratic that estimates the delay from the load cell as it runs.
//!
//! `cargo run --release --example closed_loop [--svg LOOPS.svg] [SPRING.toml] [MASS_KG] [HZ]`
//! (default: the shipped rig spring on 100 kg driven at 12 Hz). With `--svg`, also draws the
//! hysteresis loop the rig records against the spring's own over the last cycle, at 1 ms
//! uncompensated and at 3 ms with the quadratic (`docs/closed_loop_hysteresis.svg`).

use std::path::PathBuf;

use leafhil::config;
use leafhil::model::Model;
use leafhil::model::closed_loop::Plant;
use leafhil::model::compensate::{AdaptDef, Compensated, CompensationDef};
use plotters::prelude::*;

/// A column of the table: the spring alone, an extrapolation order told the loop's delay, or
/// the adaptive quadratic that knows nothing of it (a 0 ms fallback) and estimates it from the
/// load cell (which reads the cycle just ended: 1 ms of its own).
#[derive(Clone, Copy)]
enum Column {
    None,
    Order(usize),
    Adaptive,
}

const COLUMNS: [Column; 5] = [
    Column::None,
    Column::Order(1),
    Column::Order(2),
    Column::Order(3),
    Column::Adaptive,
];

impl Column {
    fn label(self) -> String {
        match self {
            Column::None => "none".into(),
            Column::Order(n) => format!("order {n}"),
            Column::Adaptive => "adaptive 2".into(),
        }
    }

    /// This column's compensator for a loop of `delay_ms` (`None`: the spring alone).
    fn def(self, delay_ms: f64) -> Option<CompensationDef> {
        let def = |order, delay_s, max_lead, adapt| CompensationDef {
            ports: vec!["z.z_mm".into()],
            order,
            delay_s,
            max_lead,
            adapt,
        };
        match self {
            Column::None => None,
            Column::Order(n) => Some(def(n, delay_ms * 1e-3, 5.0, None)),
            Column::Adaptive => Some(def(
                2,
                0.0,
                50.0,
                Some(AdaptDef {
                    measured: "z.fz_n".into(),
                    window_s: 0.1,
                    cell_lag_s: 1e-3,
                    min_fit: 0.9,
                    max_delay_s: 0.02,
                    min_std: 100.0,
                    hold_s: 1.0,
                }),
            )),
        }
    }
}

/// The last cycle's loops: (z mm, the load cell's force above the design load kN, the
/// spring's own kN).
type Loop = Vec<(f64, f64, f64)>;

/// Runs `plant` on `model` and returns its last cycle's loops.
fn last_cycle(
    plant: &Plant,
    model: &mut dyn Model,
    reference: &mut dyn Model,
) -> Result<Loop, Box<dyn std::error::Error>> {
    let mut pts = Loop::new();
    plant.run_with(model, reference, |st, f_ref| {
        let (period, _) = st.cycle_steps();
        if st.step_index() + period > st.steps() {
            let f0 = st.design_load_n();
            pts.push((
                st.stepped_z_mm(),
                (st.cell_n() - f0) * 1e-3,
                (f_ref - f0) * 1e-3,
            ));
        }
    })?;
    Ok(pts)
}

/// Two panels of loops side by side, as SVG at `path`.
fn draw(
    path: &std::path::Path,
    panels: [(&str, &Loop); 2],
) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (1000, 460)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((1, 2));
    for (area, (title, pts)) in areas.iter().zip(panels) {
        let span = |f: fn(&(f64, f64, f64)) -> f64| {
            let m = pts.iter().map(|p| f(p).abs()).fold(1e-9, f64::max) * 1.1;
            -m..m
        };
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(span(|p| p.0), span(|p| p.1.abs().max(p.2.abs())))?;
        chart
            .configure_mesh()
            .x_desc("deflection z [mm]")
            .y_desc("force above the design load [kN]")
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.2)),
                BLACK.stroke_width(2),
            ))?
            .label("the spring's own")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                RED.stroke_width(1),
            ))?
            .label("what the rig's load cell records")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1).peekable();
    let svg = if args.peek().is_some_and(|a| a == "--svg") {
        args.next();
        Some(PathBuf::from(args.next().ok_or("--svg needs a path")?))
    } else {
        None
    };
    let path = args
        .next()
        .map_or_else(|| PathBuf::from("config/rig_spring.toml"), PathBuf::from);
    let mut num = |default: f64| -> Result<f64, std::num::ParseFloatError> {
        args.next()
            .map_or(Ok(default), |a| a.to_string_lossy().parse())
    };
    let mass_kg = num(100.0)?;
    let frequency_hz = num(12.0)?;
    let build = || config::load(&path).map(config::Built::into_model);
    let plant = |delay_ms: f64| Plant {
        mass_kg,
        delay_s: delay_ms * 1e-3,
        servo_hz: 0.0,
        noise_n: 0.0,
        amplitude_n: 3000.0,
        frequency_hz,
        duration_s: 6.0,
        seed: 1,
    };
    println!(
        "{} on {mass_kg} kg, driven at {frequency_hz} Hz:",
        path.display()
    );
    println!("delay ms  compensation   added/own   peak mm first→last   stable");
    for delay_ms in [0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0] {
        for column in COLUMNS {
            let mut model = build()?;
            if let Some(def) = column.def(delay_ms) {
                model = Box::new(Compensated::new(model, &def)?);
            }
            let mut reference = build()?;
            let e = plant(delay_ms).run(model.as_mut(), reference.as_mut())?;
            let how = column.label();
            match e.diverged_at_s {
                Some(t) => println!("{delay_ms:8.1}  {how:<12}   diverged at {t:.2} s"),
                None => println!(
                    "{delay_ms:8.1}  {how:<12} {:>10.3}   {:>7.2} → {:<7.2}   {}   (own {:.1} J/cycle)",
                    e.added_share(),
                    e.peak_mm.0,
                    e.peak_mm.1,
                    if e.stable() { "yes" } else { "no" },
                    e.spring_j
                ),
            }
        }
    }
    if let Some(path) = svg {
        let uncompensated = last_cycle(&plant(1.0), build()?.as_mut(), build()?.as_mut())?;
        let def = Column::Order(2).def(3.0).ok_or("a compensator")?;
        let mut comp = Compensated::new(build()?, &def)?;
        let compensated = last_cycle(&plant(3.0), &mut comp, build()?.as_mut())?;
        draw(
            &path,
            [
                ("1 ms loop delay, uncompensated", &uncompensated),
                ("3 ms loop delay, quadratic prediction", &compensated),
            ],
        )?;
        println!("the last cycle's hysteresis loops: {}", path.display());
    }
    Ok(())
}
