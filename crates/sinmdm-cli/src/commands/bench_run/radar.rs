//! The radar plot of the benchmark (like the paper's Fig. 11): one axis per metric, one polygon
//! per method, scores normalized to `[0, 1]` with 1 the best method on that axis (see
//! [`normalize`]). PNG through plotters' bitmap backend.
//!
//! Text needs a TrueType font: `$SINMDM_FONT`, else DejaVu Sans / Liberation Sans / Arial at
//! their usual system paths. Without one the plot is drawn without labels and a warning is
//! returned (the tables carry the same numbers).

use anyhow::{Result, anyhow};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// How an axis turns values into scores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxisKind {
    /// Larger is better; score = v / max over methods (or / `known_max`).
    Higher(Option<f64>),
    /// Smaller is better; score = min over methods / v.
    Lower,
    /// 1 is ideal (a ratio); score = min(v, 1/v).
    Ratio,
}

/// One axis: label, kind, one raw value per method (`None` = not measured).
#[derive(Debug, Clone)]
pub struct Axis {
    /// The label.
    pub label: String,
    /// How to normalize.
    pub kind: AxisKind,
    /// Raw values, one per method.
    pub values: Vec<Option<f64>>,
}

/// Scores in `[0, 1]` per method for one axis (0 where not measured).
pub fn normalize(axis: &Axis) -> Vec<f64> {
    let finite = || {
        axis.values
            .iter()
            .flatten()
            .copied()
            .filter(|v| v.is_finite())
    };
    let best = match axis.kind {
        AxisKind::Higher(Some(m)) => m,
        AxisKind::Higher(None) => finite().fold(f64::NEG_INFINITY, f64::max),
        AxisKind::Lower => finite().map(f64::abs).fold(f64::INFINITY, f64::min),
        AxisKind::Ratio => 1.0,
    };
    axis.values
        .iter()
        .map(|v| {
            let Some(v) = v.filter(|v| v.is_finite()) else {
                return 0.0;
            };
            let s = match axis.kind {
                AxisKind::Higher(_) if best > 0.0 => v / best,
                AxisKind::Higher(_) => 0.0,
                AxisKind::Lower if v.abs() <= best => 1.0,
                AxisKind::Lower => best / v.abs(),
                AxisKind::Ratio if v > 0.0 => v.min(1.0 / v),
                AxisKind::Ratio => 0.0,
            };
            s.clamp(0.0, 1.0)
        })
        .collect()
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Registers a system TrueType font once; whether text can be drawn.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let mut candidates: Vec<PathBuf> = std::env::var_os("SINMDM_FONT")
            .map(PathBuf::from)
            .into_iter()
            .collect();
        candidates.extend(
            [
                "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/TTF/DejaVuSans.ttf",
                "/usr/share/fonts/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
                "/Library/Fonts/Arial.ttf",
                "/System/Library/Fonts/Supplemental/Arial.ttf",
                "C:\\Windows\\Fonts\\arial.ttf",
            ]
            .map(PathBuf::from),
        );
        candidates.iter().any(|p| {
            std::fs::read(p).is_ok_and(|bytes| {
                // Registered once per process and kept for its lifetime, as plotters requires.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
            })
        })
    })
}

/// Draws the radar of `methods` (names) over `axes` into `path` (PNG). Returns a warning when
/// no font was found and the labels were left out.
pub fn draw(path: &Path, title: &str, methods: &[String], axes: &[Axis]) -> Result<Option<String>> {
    if axes.len() < 3 {
        return Err(anyhow!(
            "a radar plot needs at least 3 axes, got {}",
            axes.len()
        ));
    }
    let text = font_ready();
    let (w, h) = (1000u32, 900u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    let err = |e: DrawingAreaErrorKind<_>| anyhow!("drawing {}: {e:?}", path.display());
    root.fill(&WHITE).map_err(err)?;
    let (cx, cy, r) = (430.0f64, 470.0f64, 310.0f64);
    let n = axes.len();
    let at = |i: usize, s: f64| -> (i32, i32) {
        // Axis 0 points up; clockwise.
        let a = std::f64::consts::TAU * i as f64 / n as f64 - std::f64::consts::FRAC_PI_2;
        (
            (cx + s * r * a.cos()).round() as i32,
            (cy + s * r * a.sin()).round() as i32,
        )
    };
    let grey = RGBColor(200, 200, 200);
    for ring in 1..=4 {
        let s = ring as f64 / 4.0;
        let mut pts: Vec<(i32, i32)> = (0..n).map(|i| at(i, s)).collect();
        pts.push(pts[0]);
        root.draw(&PathElement::new(pts, grey.stroke_width(1)))
            .map_err(err)?;
    }
    for i in 0..n {
        root.draw(&PathElement::new(
            vec![at(i, 0.0), at(i, 1.0)],
            grey.stroke_width(1),
        ))
        .map_err(err)?;
    }
    let scores: Vec<Vec<f64>> = axes.iter().map(normalize).collect();
    for (m, _) in methods.iter().enumerate() {
        let color = COLORS[m % COLORS.len()];
        // A floor keeps vertices apart at the centre (coincident vertices upset the fill).
        let mut pts: Vec<(i32, i32)> = (0..n).map(|i| at(i, scores[i][m].max(0.02))).collect();
        root.draw(&Polygon::new(pts.clone(), color.mix(0.15).filled()))
            .map_err(err)?;
        pts.push(pts[0]);
        root.draw(&PathElement::new(pts.clone(), color.stroke_width(3)))
            .map_err(err)?;
        for p in &pts[..n] {
            root.draw(&Circle::new(*p, 4, color.filled()))
                .map_err(err)?;
        }
    }
    if text {
        let centered = Pos::new(HPos::Center, VPos::Center);
        let label_font = ("sans-serif", 17).into_font().color(&BLACK).pos(centered);
        for (i, axis) in axes.iter().enumerate() {
            root.draw(&Text::new(
                axis.label.clone(),
                at(i, 1.17),
                label_font.clone(),
            ))
            .map_err(err)?;
        }
        let small = ("sans-serif", 12)
            .into_font()
            .color(&RGBColor(120, 120, 120));
        for ring in [2, 4] {
            let s = ring as f64 / 4.0;
            let (x, y) = at(0, s);
            root.draw(&Text::new(
                format!("{s:.1}"),
                (x + 4, y - 14),
                small.clone(),
            ))
            .map_err(err)?;
        }
        let title_font = ("sans-serif", 24).into_font().color(&BLACK);
        root.draw(&Text::new(title.to_string(), (24, 18), title_font))
            .map_err(err)?;
        let legend_font = ("sans-serif", 18).into_font().color(&BLACK);
        for (m, name) in methods.iter().enumerate() {
            let y = 70 + 30 * m as i32;
            let color = COLORS[m % COLORS.len()];
            root.draw(&Rectangle::new([(790, y), (812, y + 18)], color.filled()))
                .map_err(err)?;
            root.draw(&Text::new(name.clone(), (822, y), legend_font.clone()))
                .map_err(err)?;
        }
        let note = ("sans-serif", 13).into_font().color(&RGBColor(90, 90, 90));
        root.draw(&Text::new(
            "1 = best method on the axis (coverage: 100 %; ratios: 1 is ideal)".to_string(),
            (24, h as i32 - 30),
            note,
        ))
        .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok((!text)
        .then(|| "no TrueType font found (set SINMDM_FONT): radar drawn without labels".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalization_puts_the_best_method_at_one() {
        let ax = |kind, values: Vec<Option<f64>>| Axis {
            label: "x".into(),
            kind,
            values,
        };
        assert_eq!(
            normalize(&ax(
                AxisKind::Higher(None),
                vec![Some(0.5), Some(1.0), None]
            )),
            vec![0.5, 1.0, 0.0]
        );
        assert_eq!(
            normalize(&ax(AxisKind::Higher(Some(100.0)), vec![Some(80.0)])),
            vec![0.8]
        );
        assert_eq!(
            normalize(&ax(AxisKind::Lower, vec![Some(0.2), Some(0.1)])),
            vec![0.5, 1.0]
        );
        assert_eq!(
            normalize(&ax(AxisKind::Ratio, vec![Some(0.5), Some(2.0), Some(1.0)])),
            vec![0.5, 0.5, 1.0]
        );
    }

    #[test]
    fn draws_a_png() {
        let path = std::env::temp_dir().join(format!("sinmdm_radar_{}.png", std::process::id()));
        let axes: Vec<Axis> = (0..5)
            .map(|i| Axis {
                label: format!("m{i}"),
                kind: AxisKind::Higher(None),
                values: vec![Some(1.0 + i as f64), Some(2.0)],
            })
            .collect();
        let warn = draw(&path, "test", &["a".into(), "b".into()], &axes).unwrap();
        println!("font warning: {warn:?}");
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_file(&path).unwrap();
    }
}
