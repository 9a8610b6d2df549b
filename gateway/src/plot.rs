//! SVG plots of run recordings: one small panel per signal, grouped as measured outputs,
//! applied (and commanded) inputs, true faults and controller signals (estimates), so a
//! reader can see a run at a glance. SVG needs no font files, so plots render on any
//! machine.

use plants::record::Recording;
use plotters::prelude::*;
use std::path::Path;

/// A panel: title and the columns drawn in it.
struct Panel {
    title: String,
    series: Vec<(String, usize)>,
}

/// Which panels a recording gets.
fn panels(rec: &Recording, max_panels: usize) -> Vec<Panel> {
    let cols = rec.columns();
    let nonzero = |j: usize| (0..rec.rows()).any(|i| rec.row(i)[j] != 0.0);
    let mut out = Vec::new();
    for (j, c) in cols.iter().enumerate() {
        if let Some(name) = c.strip_prefix("y:") {
            let mut series = vec![(format!("measured {name}"), j)];
            if let Some(k) = cols.iter().position(|x| x == &format!("x:{name}")) {
                series.push((format!("true {name}"), k));
            }
            if let Some(k) = cols
                .iter()
                .position(|x| x == &format!("ctrl:estimate:{name}"))
            {
                series.push((format!("estimate {name}"), k));
            }
            out.push(Panel {
                title: name.to_string(),
                series,
            });
        }
    }
    for (j, c) in cols.iter().enumerate() {
        if let Some(name) = c.strip_prefix("u:") {
            let mut series = vec![(format!("applied {name}"), j)];
            if let Some(k) = cols.iter().position(|x| x == &format!("cmd:{name}")) {
                series.push((format!("commanded {name}"), k));
            }

            out.push(Panel {
                title: name.to_string(),
                series,
            });
        }
    }
    for (j, c) in cols.iter().enumerate() {
        if let Some(name) = c.strip_prefix("fault:") {
            if nonzero(j) {
                let mut series = vec![(format!("true {name}"), j)];
                if let Some(k) = cols
                    .iter()
                    .position(|x| x == &format!("ctrl:estimate:fault:{name}"))
                {
                    series.push((format!("estimate {name}"), k));
                }
                out.push(Panel {
                    title: format!("fault {name}"),
                    series,
                });
            }
        }
    }
    // A loop that reshapes a baseline command towards a healthy reference (the pitch FTC):
    // the baseline's command beside the healthy response the loop makes the plant follow.
    for (j, c) in cols.iter().enumerate() {
        if let Some(name) = c.strip_prefix("ctrl:reference:") {
            let mut series = vec![(format!("healthy response {name}"), j)];
            let stem = name.strip_suffix("_rad").unwrap_or(name);
            if let Some(k) = cols
                .iter()
                .position(|x| x == &format!("ctrl:baseline:{stem}_ref_rad"))
            {
                series.push((format!("baseline command {stem}"), k));
            }
            out.push(Panel {
                title: format!("reference {name}"),
                series,
            });
        }
    }
    for (j, c) in cols.iter().enumerate() {
        if let Some(name) = c.strip_prefix("param:") {
            let mut series = vec![(format!("true {name}"), j)];
            if let Some(k) = cols
                .iter()
                .position(|x| x == &format!("ctrl:estimate:param:{name}"))
            {
                series.push((format!("estimate {name}"), k));
            }
            out.push(Panel {
                title: format!("parameter {name}"),
                series,
            });
        }
    }
    out.truncate(max_panels);
    out
}

/// Write an SVG with one panel per main signal of `rec`.
pub fn write_svg(rec: &Recording, title: &str, path: &Path) -> Result<(), String> {
    let t = rec.column("t_s").ok_or("recording has no t_s column")?;
    if t.is_empty() {
        return Err("recording is empty".into());
    }
    let panels = panels(rec, 24);
    let ncols = 2usize;
    let nrows = panels.len().div_ceil(ncols).max(1);
    let (w, h) = (1400u32, 60 + 230 * nrows as u32);
    let root = SVGBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (head, body) = root.split_vertically(50);
    head.draw(&Text::new(
        title.to_string(),
        (20, 15),
        ("sans-serif", 22).into_font(),
    ))
    .map_err(|e| e.to_string())?;
    let areas = body.split_evenly((nrows, ncols));
    let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    let (t0, t1) = (t[0], *t.last().unwrap());
    let t1 = if t1 > t0 { t1 } else { t0 + 1.0 };
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let data: Vec<Vec<f64>> = panel
            .series
            .iter()
            .map(|(_, j)| (0..rec.rows()).map(|i| rec.row(i)[*j]).collect())
            .collect();
        let finite = data.iter().flatten().filter(|v| v.is_finite());
        let (mut lo, mut hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
        if !lo.is_finite() {
            (lo, hi) = (-1.0, 1.0);
        }
        if hi - lo < 1e-12 * (1.0 + hi.abs()) {
            lo -= 0.5 * (1.0 + lo.abs()) * 1e-3 + 1e-9;
            hi += 0.5 * (1.0 + hi.abs()) * 1e-3 + 1e-9;
        }
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .x_labels(6)
            .y_labels(5)
            .draw()
            .map_err(|e| e.to_string())?;
        // Decimate to at most ~2000 points per series for file size.
        let stride = (t.len() / 2000).max(1);
        for (k, ((name, _), d)) in panel.series.iter().zip(&data).enumerate() {
            let color = palette[k % palette.len()];
            chart
                .draw_series(LineSeries::new(
                    t.iter()
                        .zip(d)
                        .step_by(stride)
                        .filter(|(_, v)| v.is_finite())
                        .map(|(a, b)| (*a, *b)),
                    color.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 11))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}
