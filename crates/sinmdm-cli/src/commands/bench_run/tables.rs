//! The benchmark's result rows and their tables: per clip × method rows, averages over clips,
//! the harmonic mean of the paper's metrics, written as Markdown and CSV.
//!
//! Conventions: a per-clip cell is `mean ± std` over that clip's samples; an averaged cell is the
//! mean over clips of the per-clip means `± std across clips` (ddof 0), as METRICS.md §10's
//! benchmark aggregate. The CSV carries every metric of the reports; the Markdown a readable
//! subset. Smoothness is printed ×1e5 as in the paper.

use sinmdm::motion::metrics::{
    Direction, EvalReport, FidelityThresholds, FidelityVerdict, HarmonicMeanColumn, harmonic_means,
    metric_names as k,
};
use std::fmt::Write as _;

/// One clip × method result.
#[derive(Debug, Clone)]
pub struct Row {
    /// Clip name.
    pub clip: String,
    /// Method, e.g. `sinmdm-tiny` or `genmm`.
    pub method: String,
    /// The evaluation.
    pub report: EvalReport,
    /// Training wall time (s), when this run trained (or the cached run's time).
    pub train_s: Option<f64>,
    /// Optimizer steps of the model.
    pub steps: Option<usize>,
    /// Network parameters.
    pub params: Option<usize>,
    /// Whether the model came from the cache.
    pub cached: bool,
    /// Sampling wall time per second of generated motion.
    pub sample_s_per_motion_s: Option<f64>,
    /// Peak resident memory of this run, MiB.
    pub peak_rss_mib: Option<f64>,
}

impl Row {
    /// The fidelity verdict of this row's report.
    pub fn verdict(&self) -> FidelityVerdict {
        FidelityVerdict::from_report(&self.report, &FidelityThresholds::default())
    }
}

/// A method averaged over clips.
#[derive(Debug, Clone)]
pub struct Average {
    /// The method.
    pub method: String,
    /// Number of clips.
    pub clips: usize,
    /// `(metric, mean over clips, std across clips)` in metric order.
    pub metrics: Vec<(String, f64, f64)>,
    /// Fidelity: clips passing / clips.
    pub fidelity_passed: usize,
    /// Mean training time, steps, sampling time, peak memory over the clips that have them.
    pub train_s: Option<f64>,
    /// Mean steps.
    pub steps: Option<f64>,
    /// Mean sampling time per second of motion.
    pub sample_s_per_motion_s: Option<f64>,
    /// Largest peak memory, MiB.
    pub peak_rss_mib: Option<f64>,
}

impl Average {
    /// The mean of `metric`.
    pub fn mean(&self, metric: &str) -> Option<f64> {
        self.metrics.iter().find(|m| m.0 == metric).map(|m| m.1)
    }
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (
        mean,
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

fn mean_of(v: impl Iterator<Item = f64>) -> Option<f64> {
    let v: Vec<f64> = v.collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Every metric name of the rows, in first-seen order.
pub fn metric_union(rows: &[Row]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        for (n, _) in r.report.metrics() {
            if !names.iter().any(|x| x == n) {
                names.push(n.to_string());
            }
        }
    }
    names
}

/// The methods in first-seen order, each averaged over its clips.
pub fn averages(rows: &[Row]) -> Vec<Average> {
    let mut methods: Vec<&str> = Vec::new();
    for r in rows {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    let names = metric_union(rows);
    methods
        .into_iter()
        .map(|m| {
            let mine: Vec<&Row> = rows.iter().filter(|r| r.method == m).collect();
            let metrics = names
                .iter()
                .filter_map(|n| {
                    let v: Vec<f64> = mine
                        .iter()
                        .filter_map(|r| r.report.get(n))
                        .map(|s| s.mean)
                        .collect();
                    (!v.is_empty()).then(|| {
                        let (a, b) = mean_std(&v);
                        (n.clone(), a, b)
                    })
                })
                .collect();
            Average {
                method: m.to_string(),
                clips: mine.len(),
                metrics,
                fidelity_passed: mine.iter().filter(|r| r.verdict().passed()).count(),
                train_s: mean_of(mine.iter().filter_map(|r| r.train_s)),
                steps: mean_of(mine.iter().filter_map(|r| r.steps.map(|s| s as f64))),
                sample_s_per_motion_s: mean_of(mine.iter().filter_map(|r| r.sample_s_per_motion_s)),
                peak_rss_mib: mine.iter().filter_map(|r| r.peak_rss_mib).reduce(f64::max),
            }
        })
        .collect()
}

/// The Markdown columns: (header, metric, scale).
const SHOWN: [(&str, &str, f64); 12] = [
    ("Cov. % ↑", k::COVERAGE, 1.0),
    ("GD ↑", k::GLOBAL_DIVERSITY, 1.0),
    ("LD ↑", k::LOCAL_DIVERSITY, 1.0),
    ("Inter ↑", k::INTER_DIVERSITY, 1.0),
    ("Intra diff ↓", k::INTRA_DIVERSITY_DIFF, 1.0),
    ("Smooth ×1e-5 ↓", k::SMOOTHNESS_DIFF, 1e5),
    ("Skate m/s ↓", k::FOOT_SKATE, 1.0),
    ("NF ↓", k::NEAREST_FRAME, 1.0),
    ("Scaled cov. % ↑", k::SCALED_COVERAGE, 1.0),
    ("Period. ↑", k::PERIODICITY, 1.0),
    ("Range ≈1", k::RANGE_RATIO, 1.0),
    ("Jitter ≈1", k::JITTER_RATIO, 1.0),
];

/// `mean ± std` with 3 decimals, or 3 significant digits for small nonzero values.
fn pm(mean: f64, std: f64) -> String {
    let small = |v: f64| v != 0.0 && v.abs() < 0.01;
    if small(mean) || (mean == 0.0 && small(std)) {
        format!("{mean:.2e} ± {std:.1e}")
    } else {
        format!("{mean:.3} ± {std:.3}")
    }
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |v| format!("{v:.digits$}"))
}

fn header(out: &mut String, first: &[&str]) {
    let mut cols: Vec<&str> = first.to_vec();
    cols.extend(SHOWN.iter().map(|c| c.0));
    cols.extend([
        "Fidelity",
        "Train s",
        "Steps",
        "Sample s / motion s",
        "Peak MiB",
    ]);
    let _ = writeln!(out, "| {} |", cols.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(cols.len()));
}

/// The per-clip table.
pub fn per_clip_markdown(rows: &[Row]) -> String {
    let mut out = String::new();
    header(&mut out, &["Clip", "Method"]);
    for r in rows {
        let mut cells = vec![r.clip.clone(), r.method.clone()];
        for (_, name, scale) in SHOWN {
            cells.push(
                r.report
                    .get(name)
                    .map_or("–".into(), |s| pm(s.mean * scale, s.std * scale)),
            );
        }
        let v = r.verdict();
        let failed: Vec<&str> = v.failures().iter().map(|c| c.metric).collect();
        cells.push(if v.passed() {
            "pass".into()
        } else {
            format!("FAIL ({})", failed.join(", "))
        });
        let cached = if r.cached { " (cached)" } else { "" };
        cells.push(format!("{}{cached}", fmt_opt(r.train_s, 1)));
        cells.push(r.steps.map_or("–".into(), |s| s.to_string()));
        cells.push(fmt_opt(r.sample_s_per_motion_s, 3));
        cells.push(fmt_opt(r.peak_rss_mib, 0));
        let _ = writeln!(out, "| {} |", cells.join(" | "));
    }
    out
}

/// The averaged table.
pub fn averaged_markdown(avgs: &[Average]) -> String {
    let mut out = String::new();
    header(&mut out, &["Method", "Clips"]);
    for a in avgs {
        let mut cells = vec![a.method.clone(), a.clips.to_string()];
        for (_, name, scale) in SHOWN {
            cells.push(
                a.metrics
                    .iter()
                    .find(|m| m.0 == name)
                    .map_or("–".into(), |m| pm(m.1 * scale, m.2 * scale)),
            );
        }
        cells.push(format!("{}/{} pass", a.fidelity_passed, a.clips));
        cells.push(fmt_opt(a.train_s, 1));
        cells.push(fmt_opt(a.steps, 0));
        cells.push(fmt_opt(a.sample_s_per_motion_s, 3));
        cells.push(fmt_opt(a.peak_rss_mib, 0));
        let _ = writeln!(out, "| {} |", cells.join(" | "));
    }
    out
}

/// The harmonic mean over the averaged methods of the paper's five quality metrics, with the
/// normalizers used; `None` with fewer than two methods (HM is relative to the table).
pub fn harmonic_markdown(avgs: &[Average]) -> Option<String> {
    if avgs.len() < 2 {
        return None;
    }
    let cols: [(&str, Direction, Option<f64>); 5] = [
        (k::COVERAGE, Direction::HigherIsBetter, Some(100.0)),
        (k::GLOBAL_DIVERSITY, Direction::HigherIsBetter, None),
        (k::LOCAL_DIVERSITY, Direction::HigherIsBetter, None),
        (k::INTER_DIVERSITY, Direction::HigherIsBetter, None),
        (k::INTRA_DIVERSITY_DIFF, Direction::LowerIsBetter, None),
    ];
    let columns: Vec<HarmonicMeanColumn> = cols
        .iter()
        .map(|&(name, direction, known_max)| HarmonicMeanColumn {
            name: name.into(),
            direction,
            known_max,
            scores: avgs
                .iter()
                .map(|a| a.mean(name).unwrap_or(f64::NAN))
                .collect(),
        })
        .collect();
    let mut out = String::new();
    match harmonic_means(&columns) {
        Ok(t) => {
            let _ = writeln!(out, "| Method | HM ↑ |\n|---|---|");
            for (a, hm) in avgs.iter().zip(&t.rows) {
                let _ = writeln!(out, "| {} | {} |", a.method, fmt_opt(*hm, 3));
            }
            let norms: Vec<String> = t
                .normalizers
                .iter()
                .map(|(n, m)| format!("{n} {m:.4}"))
                .collect();
            let _ = writeln!(
                out,
                "\nNormalizers (METRICS.md §9: coverage 100, else the 90th percentile of this \
                 table's rows): {}. HM is relative to this table only.",
                norms.join(", ")
            );
        }
        Err(e) => {
            let _ = writeln!(out, "HM undefined: {e}");
        }
    }
    Some(out)
}

fn csv_cell(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v}"))
}

/// The CSV: one line per clip × method, then one `mean` line per method (std = across clips).
pub fn csv(rows: &[Row], avgs: &[Average]) -> String {
    let names = metric_union(rows);
    let mut out = String::from("clip,method");
    for n in &names {
        let _ = write!(out, ",{n}_mean,{n}_std");
    }
    out.push_str(",fidelity_pass,train_s,steps,params,cached,sample_s_per_motion_s,peak_rss_mib\n");
    for r in rows {
        let _ = write!(out, "{},{}", r.clip, r.method);
        for n in &names {
            let s = r.report.get(n);
            let _ = write!(
                out,
                ",{},{}",
                csv_cell(s.map(|s| s.mean)),
                csv_cell(s.map(|s| s.std))
            );
        }
        let _ = writeln!(
            out,
            ",{},{},{},{},{},{},{}",
            r.verdict().passed(),
            csv_cell(r.train_s),
            r.steps.map_or(String::new(), |s| s.to_string()),
            r.params.map_or(String::new(), |s| s.to_string()),
            r.cached,
            csv_cell(r.sample_s_per_motion_s),
            csv_cell(r.peak_rss_mib)
        );
    }
    for a in avgs {
        let _ = write!(out, "mean,{}", a.method);
        for n in &names {
            let m = a.metrics.iter().find(|m| &m.0 == n);
            let _ = write!(
                out,
                ",{},{}",
                csv_cell(m.map(|m| m.1)),
                csv_cell(m.map(|m| m.2))
            );
        }
        let _ = writeln!(
            out,
            ",{}/{},{},{},,,{},{}",
            a.fidelity_passed,
            a.clips,
            csv_cell(a.train_s),
            csv_cell(a.steps),
            csv_cell(a.sample_s_per_motion_s),
            csv_cell(a.peak_rss_mib)
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use sinmdm::motion::metrics::MetricSummary;

    fn row(clip: &str, method: &str, cov: f64) -> Row {
        let mut report = EvalReport::new();
        report.insert(k::COVERAGE, MetricSummary::from_values(vec![cov, cov]));
        report.insert(
            k::GLOBAL_DIVERSITY,
            MetricSummary::from_values(vec![0.5, 1.5]),
        );
        Row {
            clip: clip.into(),
            method: method.into(),
            report,
            train_s: Some(2.0),
            steps: Some(40),
            params: None,
            cached: false,
            sample_s_per_motion_s: Some(0.1),
            peak_rss_mib: Some(100.0),
        }
    }

    #[test]
    fn averages_and_csv() {
        let rows = vec![
            row("a", "m", 90.0),
            row("b", "m", 70.0),
            row("a", "g", 100.0),
        ];
        let avgs = averages(&rows);
        assert_eq!(avgs.len(), 2);
        assert_eq!((avgs[0].method.as_str(), avgs[0].clips), ("m", 2));
        assert_eq!(avgs[0].metrics[0], (k::COVERAGE.to_string(), 80.0, 10.0));
        assert_eq!(avgs[0].mean(k::GLOBAL_DIVERSITY), Some(1.0));
        let text = csv(&rows, &avgs);
        println!("{text}");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1 + 3 + 2);
        assert!(
            lines[0].starts_with("clip,method,coverage_mean,coverage_std,global_diversity_mean")
        );
        assert!(lines[4].starts_with("mean,m,80,10,1,0,"), "{}", lines[4]);
        let md = per_clip_markdown(&rows);
        assert!(
            md.contains("| a | m | 90.000 ± 0.000 | 1.000 ± 0.500 |"),
            "{md}"
        );
        assert!(averaged_markdown(&avgs).contains("| m | 2 | 80.000 ± 10.000 |"));
    }
}
