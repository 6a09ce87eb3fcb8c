//! Parity of the motion metrics with the reference vectors in `<shared>/vectors/metrics/`
//! (GANimator's coverage / global / local diversity and SinMDM's inter / intra diversity, see
//! the vectors README, section `metrics/`), plus the fidelity verdicts on the real walk clip.
//!
//! The vectors folder is `$SINMDM_VECTORS`, else `$SINMDM_SHARED/vectors`, else
//! `<workspace root>/../shared/vectors`; if it is missing the tests print a message and pass.
//! Every expected number is read from the files.

use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};
use serde_json::Value;
use sinmdm_motion::metrics::{
    CostMatrix, EvalOptions, Features, FidelityThresholds, FidelityVerdict, IntraOffsets, coverage,
    evaluate, global_diversity, inter_diversity, intra_diversity, local_diversity, metric_names,
};

fn workspace_root() -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        let manifest = dir.join("Cargo.toml");
        if std::fs::read_to_string(&manifest).is_ok_and(|s| s.contains("[workspace]")) {
            return dir;
        }
        if !dir.pop() {
            return PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        }
    }
}

fn vectors_dir() -> Option<PathBuf> {
    let dir = if let Ok(v) = std::env::var("SINMDM_VECTORS") {
        PathBuf::from(v)
    } else if let Ok(s) = std::env::var("SINMDM_SHARED") {
        PathBuf::from(s).join("vectors")
    } else {
        workspace_root().join("../shared/vectors")
    };
    let dir = dir.join("metrics");
    if dir.join("metrics.json").is_file() {
        Some(dir)
    } else {
        println!(
            "skipping: ../shared not found ({} has no metrics.json)",
            dir.display()
        );
        None
    }
}

/// One case's tensors, decoded.
struct CaseInputs {
    bytes: Vec<u8>,
}

impl CaseInputs {
    fn load(dir: &Path, case: &str) -> Self {
        let path = dir.join(format!("{case}_inputs.safetensors"));
        Self {
            bytes: std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
        }
    }

    fn tensors(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("valid safetensors")
    }

    fn f32s(&self, name: &str) -> (Vec<f32>, Vec<usize>) {
        let st = self.tensors();
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t.dtype(), Dtype::F32, "{name}");
        let v = t
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        (v, t.shape().to_vec())
    }

    fn f64s(&self, name: &str) -> Vec<f64> {
        let st = self.tensors();
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t.dtype(), Dtype::F64, "{name}");
        t.data()
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }

    fn i64s(&self, name: &str) -> Vec<i64> {
        let st = self.tensors();
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(t.dtype(), Dtype::I64, "{name}");
        t.data()
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }

    fn gt(&self) -> Features {
        let (v, shape) = self.f32s("gt");
        Features::new(v, shape[0], shape[1]).unwrap()
    }

    fn samples(&self) -> Vec<Features> {
        let (v, shape) = self.f32s("samples");
        let (s, l, d) = (shape[0], shape[1], shape[2]);
        (0..s)
            .map(|i| Features::new(v[i * l * d..(i + 1) * l * d].to_vec(), l, d).unwrap())
            .collect()
    }

    fn offsets(&self, name: &str) -> Vec<[usize; 2]> {
        self.i64s(name)
            .chunks_exact(2)
            .map(|p| [p[0] as usize, p[1] as usize])
            .collect()
    }
}

fn load_json(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json");
    serde_json::from_str(&text).expect("valid json")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn rel_err(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// Max relative error of two equally long vectors.
fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| rel_err(*x, *y))
        .fold(0.0, f64::max)
}

fn check_case(case: &str) {
    let Some(dir) = vectors_dir() else { return };
    let json = load_json(&dir);
    let meta = &json["cases"][case];
    let inputs = CaseInputs::load(&dir, case);
    let gt = inputs.gt();
    let samples = inputs.samples();
    assert_eq!(gt.frames() as u64, meta["M"].as_u64().unwrap());
    assert_eq!(samples[0].frames() as u64, meta["L"].as_u64().unwrap());
    assert_eq!(gt.dim() as u64, meta["D"].as_u64().unwrap());
    let per = &meta["per_sample"];
    let (exp_gd, exp_ld, exp_cov) = (
        floats(&per["global_diversity"]),
        floats(&per["local_diversity"]),
        floats(&per["coverage"]),
    );

    let mut err = [0.0f64; 6]; // gd, gd total, ld, ld windows, coverage windows, labels disagree
    for (i, s) in samples.iter().enumerate() {
        let gd = global_diversity(s, &gt).unwrap();
        err[0] = err[0].max(rel_err(gd.value, exp_gd[i]));
        let total = inputs.f64s(&format!("patched_nn_total_cost_{i}"))[0];
        err[1] = err[1].max(rel_err(gd.total_cost, total));
        let labels = inputs.i64s(&format!("patched_nn_label_{i}"));
        let disagree = gd
            .labels
            .iter()
            .zip(&labels)
            .filter(|(a, b)| **a as i64 != **b)
            .count();
        err[5] = err[5].max(disagree as f64 / labels.len() as f64);

        let ld = local_diversity(s, &gt).unwrap();
        err[2] = err[2].max(rel_err(ld.value, exp_ld[i]));
        let windows = inputs.f64s(&format!("local_window_costs_{i}"));
        err[3] = err[3].max(max_rel(&ld.window_costs, &windows));

        let cov = coverage(&gt, s).unwrap();
        assert_eq!(
            cov.fraction, exp_cov[i],
            "{case} sample {i}: coverage must be exact"
        );
        let windows = inputs.f64s(&format!("coverage_window_costs_{i}"));
        err[4] = err[4].max(max_rel(&cov.window_costs, &windows));
        // Every window is on the same side of the threshold as in the reference.
        for (a, b) in cov.window_costs.iter().zip(&windows) {
            assert_eq!(
                *a < 2.0,
                *b < 2.0,
                "{case} sample {i}: window cost {a} vs {b}"
            );
        }
    }
    println!(
        "{case}: max rel err GD {:.2e}, G[L] {:.2e}, LD {:.2e}, LD windows {:.2e}, coverage windows {:.2e}; label disagreement ≤ {:.1}%",
        err[0],
        err[1],
        err[2],
        err[3],
        err[4],
        100.0 * err[5]
    );
    for (name, e) in [
        ("GD", err[0]),
        ("G[L]", err[1]),
        ("LD", err[2]),
        ("LD windows", err[3]),
    ] {
        assert!(e < 1e-6, "{case}: {name} rel err {e:.3e} ≥ 1e-6");
    }
    assert!(
        err[4] < 1e-6,
        "{case}: coverage window rel err {:.3e}",
        err[4]
    );

    // Inter / intra diversity with the reference's offsets.
    let offsets = IntraOffsets {
        sample: inputs.offsets("offsets"),
        gt: inputs.offsets("gt_offsets"),
    };
    let inter = inter_diversity(&samples).unwrap();
    let intra = intra_diversity(&gt, &samples, &offsets).unwrap();
    let checks = [
        (
            "inter",
            inter.as_slice(),
            floats(&per["inter_diversity_dist"]),
        ),
        (
            "intra",
            intra.intra.as_slice(),
            floats(&per["intra_diversity_dist"]),
        ),
        (
            "gt_intra",
            intra.gt_intra.as_slice(),
            floats(&per["gt_intra_diversity_dist"]),
        ),
        (
            "diff",
            intra.diff.as_slice(),
            floats(&per["intra_div_gt_diff"]),
        ),
    ];
    let mut line = format!("{case}: max rel err");
    for (name, got, expect) in &checks {
        let e = max_rel(got, expect);
        line.push_str(&format!(" {name} {e:.2e}"));
        assert!(e < 1e-5, "{case}: {name} rel err {e:.3e} ≥ 1e-5");
    }
    println!("{line}");

    // The aggregates through `evaluate`, as the reference's evaluation returns them.
    let opts = EvalOptions {
        intra_offsets: Some(offsets),
        ..EvalOptions::default()
    };
    let report = evaluate(&gt, &samples, &opts).unwrap();
    let agg = &meta["aggregate_as_mixamo_evaluate"];
    let pairs = [
        ("coverage", metric_names::COVERAGE, 1e-12),
        ("global_diversity", metric_names::GLOBAL_DIVERSITY, 1e-6),
        ("local_diversity", metric_names::LOCAL_DIVERSITY, 1e-6),
        ("inter_diversity_dist", metric_names::INTER_DIVERSITY, 1e-5),
        ("intra_diversity_dist", metric_names::INTRA_DIVERSITY, 1e-5),
        (
            "gt_intra_diversity_dist",
            metric_names::GT_INTRA_DIVERSITY,
            1e-5,
        ),
        (
            "intra_div_gt_diff",
            metric_names::INTRA_DIVERSITY_DIFF,
            1e-5,
        ),
    ];
    let mut worst = 0.0f64;
    for (ref_key, key, tol) in pairs {
        let got = report
            .get(key)
            .unwrap_or_else(|| panic!("report lacks {key}"));
        let (mean, std) = (
            agg[ref_key]["mean"].as_f64().unwrap(),
            agg[ref_key]["std"].as_f64().unwrap(),
        );
        let (em, es) = (
            rel_err(got.mean, mean),
            (got.std - std).abs() / mean.abs().max(1e-12),
        );
        worst = worst.max(em).max(es);
        assert!(
            em < tol && es < 10.0 * tol,
            "{case} {key}: mean {} vs {mean}, std {} vs {std}",
            got.mean,
            got.std
        );
    }
    println!("{case}: aggregates via evaluate, worst rel err {worst:.2e}");
}

#[test]
fn parity_metrics_small() {
    check_case("small");
}

#[test]
fn parity_metrics_medium() {
    check_case("medium");
}

#[test]
fn parity_metrics_realistic() {
    check_case("realistic");
}

/// The reference vectors' per-window costs come from the same f32 cost as ours: the direct
/// and the prefix-sum window minima agree to rounding on real data.
#[test]
fn parity_metrics_prefix_sums_on_real_data() {
    let Some(dir) = vectors_dir() else { return };
    let inputs = CaseInputs::load(&dir, "realistic");
    let (gt, samples) = (inputs.gt(), inputs.samples());
    let costs = CostMatrix::new(&samples[0], &gt).unwrap();
    let a = costs.prefix_sums();
    let mut worst = 0.0f64;
    for i in 0..samples[0].frames() - 15 {
        worst = worst.max(rel_err(a.window_min(i, 15), costs.window_min_direct(i, 15)));
    }
    println!("realistic: direct vs prefix window minima, max rel err {worst:.2e}");
    assert!(worst < 1e-12);
}

/// §14 acceptance on the real walk (the realistic case's GT): the GT and re-cuts pass the
/// fidelity verdict; a static mean pose, a heavily blurred GT and white noise fail it.
#[test]
fn parity_metrics_fidelity_on_real_walk() {
    let Some(dir) = vectors_dir() else { return };
    let gt = CaseInputs::load(&dir, "realistic").gt();
    let (m, d) = (gt.frames(), gt.dim());
    let l = 2 * m;
    let twice = Features::concat(&[&gt, &gt]).unwrap();
    // Deterministic re-cuts: segments of 30..=90 frames at pseudo-random starts.
    let recut = |seed: u64| {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = |n: usize| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as usize) % n
        };
        let mut parts = Vec::new();
        let mut total = 0;
        while total < l {
            let remaining = l - total;
            let len = if remaining <= 90 {
                remaining.max(30)
            } else {
                30 + next(61.min(remaining - 59))
            };
            let start = next(m - len + 1);
            parts.push(gt.frame_range(start..start + len).unwrap());
            total += len;
        }
        let refs: Vec<&Features> = parts.iter().collect();
        Features::concat(&refs).unwrap().frame_range(0..l).unwrap()
    };
    let mean = gt.mean_frame();
    let still = Features::from_fn(l, d, |_, c| mean[c] as f32).unwrap();
    let blur = {
        let sigma = 8.0f64;
        let r = 24isize;
        let w: Vec<f64> = (-r..=r)
            .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp())
            .collect();
        let norm: f64 = w.iter().sum();
        Features::from_fn(l, d, |t, c| {
            let s: f64 = (-r..=r)
                .zip(&w)
                .map(|(k, w)| {
                    w * f64::from(twice.get((t as isize + k).clamp(0, l as isize - 1) as usize, c))
                })
                .sum();
            (s / norm) as f32
        })
        .unwrap()
    };
    let noise = {
        let std: Vec<f64> = (0..d)
            .map(|c| {
                let x = gt.channel(c);
                (x.iter().map(|v| (v - mean[c]).powi(2)).sum::<f64>() / m as f64).sqrt()
            })
            .collect();
        let mut state = 12345u64;
        Features::from_fn(l, d, |_, c| {
            // Irwin–Hall(12) − 6 ≈ N(0, 1); deterministic LCG.
            let mut z = -6.0;
            for _ in 0..12 {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                z += (state >> 11) as f64 / (1u64 << 53) as f64;
            }
            (mean[c] + std[c] * z) as f32
        })
        .unwrap()
    };
    let sets: [(&str, Vec<Features>, bool); 5] = [
        ("GT itself", vec![twice.clone(), twice.clone()], true),
        ("re-cut GT", (1..=4).map(recut).collect(), true),
        ("static mean pose", vec![still.clone(), still], false),
        ("blurred GT", vec![blur.clone(), blur], false),
        ("white noise", vec![noise.clone(), noise], false),
    ];
    let thresholds = FidelityThresholds::default();
    for (name, samples, should_pass) in sets {
        let report = evaluate(&gt, &samples, &EvalOptions::default()).unwrap();
        let verdict = FidelityVerdict::from_report(&report, &thresholds);
        let g = |k: &str| report.get(k).map_or(f64::NAN, |s| s.mean);
        println!(
            "--- {name}: coverage {:.1} GD {:.3} LD {:.3} NF {:.3} cov0.5 {:.1}\n{verdict}",
            g(metric_names::COVERAGE),
            g(metric_names::GLOBAL_DIVERSITY),
            g(metric_names::LOCAL_DIVERSITY),
            g(metric_names::NEAREST_FRAME),
            g(metric_names::COVERAGE_FIXED),
        );
        assert_eq!(verdict.passed(), should_pass, "{name}\n{verdict}");
    }
}
