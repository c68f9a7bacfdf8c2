//! PNG plots of a study (plotters, bitmap backend, DejaVu Sans loaded at run time):
//! - `QOI-vs-KNOB.png`: each QoI against each swept knob (log axis for refinement knobs), one
//!   line per group of the other knobs, with the Richardson value as a dashed line;
//! - `QOI-error-vs-KNOB.png`: the error against the knob's size (log–log) for refinement knobs;
//! - `QOI-error-vs-wall.png`: error against wall time, with the Pareto front.
//!
//! Log axes are drawn as linear axes of log10 of the value, labelled with the value itself.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;

use super::analysis::{Analysis, ReferenceKind};
use super::runner::CaseResult;
use super::spec::{as_f64, format_value, Case, Study};
use super::StudyError;

/// Where the plotting font is looked for (`MELTPOINT_FONT` first).
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/local/share/fonts/DejaVuSans.ttf",
];
const SIZE: (u32, u32) = (960, 640);
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Register DejaVu Sans as plotters' `sans-serif` once; the error says where it looked.
fn ensure_font() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let mut tried: Vec<String> = Vec::new();
        let candidates =
            std::env::var("MELTPOINT_FONT").ok().into_iter().chain(FONT_PATHS.iter().map(|s| s.to_string()));
        for p in candidates {
            if let Ok(bytes) = std::fs::read(&p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
            tried.push(p);
        }
        Err(format!(
            "no usable TrueType font (tried {}; install fonts-dejavu-core or set MELTPOINT_FONT)",
            tried.join(", ")
        ))
    })
    .clone()
}

/// Unit of a key from its suffix (`_K`, `_s`, `_m`, `_J`, `_W`, `_m3`, `_W_m2K`, …) and the
/// key without it; `None` for dimensionless keys.
pub fn unit_of(key: &str) -> (String, Option<&'static str>) {
    const UNITS: [(&str, &str); 21] = [
        ("W_m2K", "W/(m²·K)"),
        ("W_mK", "W/(m·K)"),
        ("J_kgK", "J/(kg·K)"),
        ("J_kg", "J/kg"),
        ("kg_m3", "kg/m³"),
        ("W_m2", "W/m²"),
        ("m_s", "m/s"),
        ("m3", "m³"),
        ("m2", "m²"),
        ("um", "µm"),
        ("K", "K"),
        ("s", "s"),
        ("m", "m"),
        ("J", "J"),
        ("W", "W"),
        ("kg", "kg"),
        ("Pa", "Pa"),
        ("N", "N"),
        ("Hz", "Hz"),
        ("bytes", "B"),
        ("rad", "rad"),
    ];
    for (suffix, unit) in UNITS {
        if let Some(stem) = key.strip_suffix(suffix).and_then(|s| s.strip_suffix('_')) {
            if !stem.is_empty() && !stem.ends_with('.') {
                return (stem.to_owned(), Some(unit));
            }
        }
    }
    (key.to_owned(), None)
}

/// `name [unit]`, or `name [-]` when dimensionless.
pub fn axis_label(key: &str) -> String {
    let (stem, unit) = unit_of(key);
    format!("{stem} [{}]", unit.unwrap_or("-"))
}

/// A file-name-safe version of a key.
fn slug(key: &str) -> String {
    key.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '-' }).collect()
}

/// A value as a tick label: 3 significant digits, exponent when small or large.
fn tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_owned()
    } else {
        let s = format!("{v:.2e}");
        let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
        let m = m.trim_end_matches('0').trim_end_matches('.');
        format!("{m}e{e}")
    }
}

/// One series of markers joined by a line.
struct Series {
    label: String,
    points: Vec<(f64, f64)>,
    /// Text drawn beside each point (case numbers), if any.
    notes: Vec<String>,
    line: bool,
}

/// A horizontal reference line.
struct HLine {
    label: String,
    y: f64,
    color: usize,
}

/// Everything one chart needs.
struct Chart<'a> {
    title: String,
    x_label: String,
    y_label: String,
    log_x: bool,
    log_y: bool,
    /// Category names when x is categorical (x = 0, 1, …).
    categories: Option<&'a [String]>,
    series: Vec<Series>,
    hlines: Vec<HLine>,
    /// A line drawn on top (the Pareto front), black.
    front: Option<(String, Vec<(f64, f64)>)>,
}

fn range(vals: impl Iterator<Item = f64>, log: bool) -> Option<(f64, f64)> {
    let v: Vec<f64> = vals.filter(|x| x.is_finite()).collect();
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() {
        return None;
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.06 * span
    } else if log {
        0.5
    } else if lo != 0.0 {
        0.01 * lo.abs()
    } else {
        1.0
    };
    Some((lo - pad, hi + pad))
}

fn draw(path: &Path, c: &Chart) -> Result<(), StudyError> {
    let err = |e: String| StudyError::Plot { path: path.to_path_buf(), reason: e };
    let tx = |x: f64| if c.log_x { x.log10() } else { x };
    let ty = |y: f64| if c.log_y { y.log10() } else { y };
    let keep =
        |(x, y): (f64, f64)| (!c.log_x || x > 0.0) && (!c.log_y || y > 0.0) && x.is_finite() && y.is_finite();
    let mut all: Vec<(f64, f64)> =
        c.series.iter().flat_map(|s| s.points.iter().copied()).filter(|p| keep(*p)).collect();
    all.extend(c.hlines.iter().filter(|h| !c.log_y || h.y > 0.0).map(|h| (f64::NAN, h.y)));
    let (x0, x1) =
        range(all.iter().map(|p| tx(p.0)), c.log_x).ok_or_else(|| err("no finite points to plot".into()))?;
    let (y0, y1) =
        range(all.iter().map(|p| ty(p.1)), c.log_y).ok_or_else(|| err("no finite points to plot".into()))?;
    let (x0, x1) = match c.categories {
        Some(cats) => (-0.5, cats.len() as f64 - 0.5),
        None => (x0, x1),
    };
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(&c.title, ("sans-serif", 22))
        .margin(18)
        .x_label_area_size(56)
        .y_label_area_size(96)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(e.to_string()))?;
    let fx = |v: &f64| match c.categories {
        Some(cats) => {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < cats.len() {
                cats[i as usize].clone()
            } else {
                String::new()
            }
        }
        None => tick(if c.log_x { 10f64.powf(*v) } else { *v }),
    };
    let fy = |v: &f64| tick(if c.log_y { 10f64.powf(*v) } else { *v });
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(c.x_label.as_str())
        .y_desc(c.y_label.as_str())
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(RGBColor(235, 235, 235));
    if let Some(cats) = c.categories {
        mesh.x_labels(cats.len() * 2 + 1);
    }
    mesh.draw().map_err(|e| err(e.to_string()))?;
    for (si, s) in c.series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        let pts: Vec<(f64, f64)> =
            s.points.iter().copied().filter(|p| keep(*p)).map(|(x, y)| (tx(x), ty(y))).collect();
        if s.line {
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?;
        }
        let anno = chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 5, color.filled())))
            .map_err(|e| err(e.to_string()))?;
        if !s.label.is_empty() {
            anno.label(s.label.as_str()).legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
        }
        let notes = s.points.iter().zip(&s.notes).filter(|(p, _)| keep(**p));
        chart
            .draw_series(notes.map(|(&(x, y), n)| {
                Text::new(
                    n.clone(),
                    (tx(x), ty(y)),
                    ("sans-serif", 13).into_font().color(&RGBColor(90, 90, 90)),
                )
            }))
            .map_err(|e| err(e.to_string()))?;
    }
    for h in &c.hlines {
        if c.log_y && h.y <= 0.0 {
            continue;
        }
        let color = PALETTE[h.color % PALETTE.len()];
        let y = ty(h.y);
        chart
            .draw_series(DashedLineSeries::new(vec![(x0, y), (x1, y)], 10, 6, color.stroke_width(1)))
            .map_err(|e| err(e.to_string()))?
            .label(h.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    if let Some((label, pts)) = &c.front {
        let pts: Vec<(f64, f64)> =
            pts.iter().copied().filter(|p| keep(*p)).map(|(x, y)| (tx(x), ty(y))).collect();
        chart
            .draw_series(LineSeries::new(pts, BLACK.stroke_width(1)))
            .map_err(|e| err(e.to_string()))?
            .label(label.as_str())
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    let labelled = c.series.iter().any(|s| !s.label.is_empty()) || !c.hlines.is_empty() || c.front.is_some();
    if labelled {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Groups of case indices by the values of every knob except `k` (all cases in zip mode).
fn groups(study: &Study, cases: &[Case], k: usize) -> Vec<(String, Vec<usize>)> {
    let mut out: Vec<(String, Vec<usize>)> = Vec::new();
    for (ci, c) in cases.iter().enumerate() {
        let g = if study.mode == super::Mode::Zip {
            String::new()
        } else {
            study
                .knobs
                .iter()
                .zip(&c.values)
                .enumerate()
                .filter(|(i, _)| *i != k)
                .map(|(_, (kn, v))| format!("{}={}", kn.key, format_value(v)))
                .collect::<Vec<_>>()
                .join(" ")
        };
        match out.iter_mut().find(|(key, _)| *key == g) {
            Some((_, v)) => v.push(ci),
            None => out.push((g, vec![ci])),
        }
    }
    out
}

/// Non-dominated points (no other point is both cheaper and more accurate), by cost.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> =
        points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut front: Vec<(f64, f64)> = Vec::new();
    for q in p {
        if front.last().is_none_or(|l| q.1 < l.1) {
            front.push(q);
        }
    }
    front
}

/// Draw every plot of a study into `dir`; returns the files written.
pub fn write_all(
    dir: &Path,
    study: &Study,
    cases: &[Case],
    results: &[CaseResult],
    an: &Analysis,
) -> Result<Vec<PathBuf>, StudyError> {
    ensure_font().map_err(|reason| StudyError::Plot { path: dir.to_path_buf(), reason })?;
    std::fs::create_dir_all(dir).map_err(|e| StudyError::io(dir, e))?;
    let mut written = Vec::new();
    let ok: Vec<bool> = results.iter().map(CaseResult::is_ok).collect();
    for (qi, q) in study.qoi.iter().enumerate() {
        for (k, knob) in study.knobs.iter().enumerate() {
            let numeric = knob.numeric().is_some();
            let cats: Vec<String> = knob.values.iter().map(format_value).collect();
            let xpos = |c: &Case| -> f64 {
                if numeric {
                    as_f64(&c.values[k]).unwrap_or(f64::NAN)
                } else {
                    knob.values.iter().position(|v| *v == c.values[k]).map(|i| i as f64).unwrap_or(f64::NAN)
                }
            };
            let mut series = Vec::new();
            let mut hlines = Vec::new();
            for (gi, (g, members)) in groups(study, cases, k).iter().enumerate() {
                let mut pts: Vec<(f64, f64)> = members
                    .iter()
                    .filter(|&&ci| ok[ci])
                    .filter_map(|&ci| Some((xpos(&cases[ci]), an.values[ci][qi]?)))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let n = pts.len();
                series.push(Series {
                    label: g.clone(),
                    points: pts,
                    notes: vec![String::new(); n],
                    line: true,
                });
                if knob.refinement {
                    let row = an
                        .richardson
                        .iter()
                        .find(|r| r.qoi == *q && r.knob == knob.key && r.group.join(" ") == *g);
                    if let Some(row) = row {
                        if let Some(qs) = row.extrapolated() {
                            let p = row.order().map(|p| format!(", p = {p:.2}")).unwrap_or_default();
                            let grp = if g.is_empty() { String::new() } else { format!(" ({g})") };
                            hlines.push(HLine {
                                label: format!("Richardson {}{p}{grp}", tick(qs)),
                                y: qs,
                                color: gi,
                            });
                        }
                    }
                }
            }
            let chart = Chart {
                title: format!("{}: {q} vs {}", study.title, knob.key),
                x_label: axis_label(&knob.key),
                y_label: axis_label(q),
                log_x: knob.refinement,
                log_y: false,
                categories: (!numeric).then_some(cats.as_slice()),
                series,
                hlines,
                front: None,
            };
            let path = dir.join(format!("{}-vs-{}.png", slug(q), slug(&knob.key)));
            if draw(&path, &chart).is_ok() {
                written.push(path);
            }

            // Convergence: error against the knob's size, log–log.
            if knob.refinement {
                let mut series = Vec::new();
                for (g, members) in groups(study, cases, k) {
                    let pts: Vec<(f64, f64)> = members
                        .iter()
                        .filter_map(|&ci| {
                            Some((knob.size.size(as_f64(&cases[ci].values[k])?), an.error[ci][qi]?))
                        })
                        .filter(|p| p.1 > 0.0)
                        .collect();
                    let mut pts = pts;
                    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                    let row = an
                        .richardson
                        .iter()
                        .find(|r| r.qoi == *q && r.knob == knob.key && r.group.join(" ") == g);
                    let p = row
                        .and_then(|r| r.order())
                        .map(|p| format!("observed p = {p:.2}"))
                        .unwrap_or_default();
                    let label = [g, p].into_iter().filter(|s| !s.is_empty()).collect::<Vec<_>>().join(", ");
                    let n = pts.len();
                    series.push(Series { label, points: pts, notes: vec![String::new(); n], line: true });
                }
                let size_label = match knob.size {
                    super::SizeMap::InverseCount => format!("1/{} [-]", unit_of(&knob.key).0),
                    _ => axis_label(&knob.key),
                };
                let chart = Chart {
                    title: format!("{}: error of {q} vs {}", study.title, knob.key),
                    x_label: size_label,
                    y_label: format!("error {}", error_label(q, an, qi)),
                    log_x: true,
                    log_y: true,
                    categories: None,
                    series,
                    hlines: Vec::new(),
                    front: None,
                };
                let path = dir.join(format!("{}-error-vs-{}.png", slug(q), slug(&knob.key)));
                if draw(&path, &chart).is_ok() {
                    written.push(path);
                }
            }
        }

        // Error against cost, with the Pareto front.
        let errors: Vec<Option<f64>> = an.error.iter().map(|e| e[qi]).collect();
        let path = dir.join(format!("{}-error-vs-wall.png", slug(q)));
        let title = format!("{}: error of {q} vs wall time", study.title);
        if error_vs_wall(
            &path,
            title,
            format!("error {}", error_label(q, an, qi)),
            cases,
            results,
            &errors,
            Vec::new(),
        )? {
            written.push(path);
        }
    }
    // The pooled accuracy figure against cost, with the Pareto front and the targets.
    if let Some(acc) = &study.accuracy {
        let targets = acc
            .targets
            .iter()
            .enumerate()
            .map(|(i, &t)| HLine { label: format!("target {t}"), y: t, color: i + 1 })
            .collect();
        let path = dir.join("accuracy-vs-wall.png");
        let title = format!("{}: pooled error vs wall time", study.title);
        let y_label = format!("rms error / {:e} [-]", acc.scale);
        if error_vs_wall(&path, title, y_label, cases, results, &an.accuracy, targets)? {
            written.push(path);
        }
    }
    Ok(written)
}

/// An error (`error[case]`) against the wall time of the successful cases, log–log, with the
/// Pareto front and `hlines`; `false` (nothing drawn) when no case has both.
fn error_vs_wall(
    path: &Path,
    title: String,
    y_label: String,
    cases: &[Case],
    results: &[CaseResult],
    error: &[Option<f64>],
    hlines: Vec<HLine>,
) -> Result<bool, StudyError> {
    let pts: Vec<(f64, f64, usize)> = cases
        .iter()
        .enumerate()
        .filter(|(ci, _)| results[*ci].is_ok())
        .filter_map(|(ci, c)| {
            let wall = results[ci].summary.as_ref().and_then(|s| s.get("wall_s")).and_then(|w| w.as_f64())?;
            Some((wall, error[ci]?, c.index))
        })
        .filter(|p| p.1 > 0.0 && p.0 > 0.0)
        .collect();
    if pts.is_empty() {
        return Ok(false);
    }
    let xy: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
    let front = pareto_front(&xy);
    let chart = Chart {
        title,
        x_label: "wall time [s]".into(),
        y_label,
        log_x: true,
        log_y: true,
        categories: None,
        series: vec![Series {
            label: "cases (number beside)".into(),
            points: xy,
            notes: pts.iter().map(|p| format!("  {}", p.2)).collect(),
            line: false,
        }],
        hlines,
        front: Some(("Pareto front".into(), front)),
    };
    draw(path, &chart)?;
    Ok(true)
}

/// `|q − q*| [unit]` or `|q − q(finest)| [unit]`, by the reference the errors use.
fn error_label(q: &str, an: &Analysis, qi: usize) -> String {
    let kinds: Vec<ReferenceKind> = an.reference.iter().filter_map(|r| r[qi].map(|x| x.1)).collect();
    let (stem, unit) = unit_of(q);
    let reference = if kinds.iter().all(|k| *k == ReferenceKind::Exact) {
        "exact"
    } else if kinds.iter().all(|k| *k == ReferenceKind::Richardson) {
        "q* (Richardson)"
    } else if kinds.iter().all(|k| *k == ReferenceKind::FinestCase) {
        "finest case"
    } else {
        "q* or finest case"
    };
    format!("|{stem} − {reference}| [{}]", unit.unwrap_or("-"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_from_suffixes() {
        assert_eq!(unit_of("max_temperature_K"), ("max_temperature".into(), Some("K")));
        assert_eq!(unit_of("geometry.edge_length_m"), ("geometry.edge_length".into(), Some("m")));
        assert_eq!(unit_of("molten_volume_m3"), ("molten_volume".into(), Some("m³")));
        assert_eq!(unit_of("boundary.robin.0.alpha_W_m2K").1, Some("W/(m²·K)"));
        assert_eq!(unit_of("energy.relative_error"), ("energy.relative_error".into(), None));
        assert_eq!(unit_of("gap_indicator").1, None);
        assert_eq!(axis_label("time.dt_s"), "time.dt [s]");
        assert_eq!(axis_label("wall_s"), "wall [s]");
    }

    #[test]
    fn pareto_keeps_non_dominated() {
        let f = pareto_front(&[(1.0, 10.0), (2.0, 5.0), (3.0, 7.0), (4.0, 1.0), (0.5, 20.0)]);
        assert_eq!(f, vec![(0.5, 20.0), (1.0, 10.0), (2.0, 5.0), (4.0, 1.0)]);
    }

    #[test]
    fn ticks() {
        assert_eq!(tick(1e-5), "1e-5");
        assert_eq!(tick(7.5e-6), "7.5e-6");
        assert_eq!(tick(3300.0), "3300");
        assert_eq!(tick(0.25), "0.25");
    }
}
