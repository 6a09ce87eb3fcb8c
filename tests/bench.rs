//! `sinmdm bench run --quick` end to end on the shipped clips (bench/manifest_quick.toml): the
//! tables, CSV, JSON and radar PNG are written and hold numbers; a second run reuses the cache.

use crate::util::{data, root, scratch, sinmdm_ok};
use std::path::Path;

/// `sinmdm bench run MANIFEST --quick --out OUT --cache CACHE`; returns its log.
fn bench_quick(manifest: &Path, out: &Path, cache: &Path) -> String {
    sinmdm_ok([
        "bench".as_ref(),
        "run".as_ref(),
        manifest.as_os_str(),
        "--quick".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
        "--cache".as_ref(),
        cache.as_os_str(),
    ])
}

#[test]
fn quick_bench_writes_tables_and_reuses_the_cache() {
    let dir = scratch("bench_quick");
    let (out, cache) = (dir.join("results"), dir.join("cache"));
    let manifest = root().join("bench/manifest_quick.toml");
    let run = || bench_quick(&manifest, &out, &cache);
    let log = run();
    println!("{log}");
    let md = std::fs::read_to_string(out.join("quick.md")).expect("quick.md written");
    let csv = std::fs::read_to_string(out.join("quick.csv")).expect("quick.csv written");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("quick.json")).expect("quick.json written"))
            .expect("quick.json is JSON");
    let png = std::fs::read(out.join("quick_radar.png")).expect("radar written");
    assert_eq!(&png[1..4], b"PNG");
    assert!(
        png.len() > 10_000,
        "the radar has content ({} bytes)",
        png.len()
    );

    assert!(
        md.contains("sinmdm bench run") && md.contains("--quick"),
        "{md}"
    );
    assert!(md.contains("| cmu_12_01_walk | sinmdm-tiny |"), "{md}");
    assert!(
        md.contains("| quaternius_walk_loop | sinmdm-tiny |"),
        "{md}"
    );
    assert!(md.contains("![radar](quick_radar.png)"));

    let lines: Vec<&str> = csv.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let rows: Vec<Vec<&str>> = lines[1..].iter().map(|l| l.split(',').collect()).collect();
    let tiny: Vec<&Vec<&str>> = rows.iter().filter(|r| r[1] == "sinmdm-tiny").collect();
    // Two clips and the mean line.
    assert_eq!(tiny.len(), 3, "{csv}");
    for r in &tiny {
        assert_eq!(r.len(), header.len());
        let num = |name: &str| -> f64 {
            r[col(name)]
                .parse()
                .unwrap_or_else(|_| panic!("{name} = '{}' is not a number", r[col(name)]))
        };
        let cov = num("coverage_mean");
        assert!((0.0..=100.0).contains(&cov), "{cov}");
        assert!(num("global_diversity_mean") > 0.0);
        assert!(num("smoothness_diff_mean") >= 0.0);
        assert!(num("train_s") > 0.0);
        assert!(num("sample_s_per_motion_s") > 0.0);
        if r[0] != "mean" {
            assert_eq!(num("steps"), 40.0);
            assert!(num("peak_rss_mib") > 10.0);
        }
    }
    let clip_rows = rows.iter().filter(|r| r[0] != "mean").count();
    assert_eq!(json["rows"].as_array().map(Vec::len), Some(clip_rows));
    assert!(json["rows"][0]["report"]["coverage"]["per_sample"].is_array());
    let genmm = rows.iter().any(|r| r[1] == "genmm");
    println!("GenMM anchors scored: {genmm}");
    if !genmm {
        assert!(
            md.contains("GenMM anchors") && md.contains("skipped"),
            "{md}"
        );
    }

    // Second run: both models come from the cache.
    run();
    let md = std::fs::read_to_string(out.join("quick.md")).unwrap();
    assert_eq!(md.matches("(cached)").count(), 2, "{md}");
}

#[test]
fn a_training_time_budget_stops_short_and_is_not_cached() {
    let dir = scratch("bench_budget");
    let manifest = dir.join("budget.toml");
    std::fs::write(
        &manifest,
        format!(
            "name = \"budget\"\npresets = [\"tiny\"]\nsamples = 2\nsampler = \"ddim\"\n\
             sampler_steps = 5\ntrain_minutes = 0.002\n[quick]\nclips = 1\nsamples = 2\n\
             steps = 1000000\n[[clip]]\nname = \"loop\"\npath = \"{}\"\n",
            data("quaternius_human-Walk_Loop.bvh").display()
        ),
    )
    .unwrap();
    let (out, cache) = (dir.join("results"), dir.join("cache"));
    let run = || bench_quick(&manifest, &out, &cache);
    let steps_of = || {
        let csv = std::fs::read_to_string(out.join("budget.csv")).expect("budget.csv written");
        let lines: Vec<&str> = csv.lines().collect();
        let header: Vec<&str> = lines[0].split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "steps")
            .expect("a steps column");
        let row: Vec<&str> = lines[1].split(',').collect();
        row[col].parse::<usize>().expect("steps is a number")
    };
    // 0.12 s of training: some steps, nowhere near a million.
    let log = run();
    assert!(
        log.contains("train_minutes = 0.002: stopped at step"),
        "{log}"
    );
    let steps = steps_of();
    assert!((1..1_000_000).contains(&steps), "{steps}");
    // A run cut short is trained again, not reused.
    let log = run();
    let md = std::fs::read_to_string(out.join("budget.md")).unwrap();
    assert_eq!(md.matches("(cached)").count(), 0, "{md}");
    assert!(log.contains("stopped at step"), "{log}");
}

/// `sinmdm bench step --baseline-cmd`: a fake baseline server that answers 1000 ms to every
/// request (and records the flags it was started with) is alternated with our steps; the JSON
/// holds both programs' medians and the pairs' ratios, ours / 1000. A server that breaks the
/// protocol is a clean error naming what was expected.
#[cfg(unix)]
#[test]
fn bench_step_alternates_with_a_baseline_server() {
    use crate::util::{sinmdm, sinmdm_fails};
    let dir = scratch("bench_pair");
    let flags = dir.join("flags.txt");
    let server = format!(
        "f() {{ echo \"$@\" > '{}'; echo ready fake baseline; while read kind n; do echo \"$kind $n 1000\"; done; }}; f",
        flags.display()
    );
    let tiny = [
        "bench",
        "step",
        "--batch",
        "2",
        "--frames",
        "16",
        "--channels",
        "6",
        "--width",
        "32",
        "--iters",
        "1",
        "--json",
        "--pairs",
        "3",
        "--pause-ms",
        "0",
    ];
    let out = sinmdm(
        tiny.iter()
            .copied()
            .chain(["--baseline-cmd", server.as_str()]),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let paired = &json["paired"];
    assert_eq!(paired["baseline"], "fake baseline");
    assert_eq!(paired["pairs"], 3);
    let written = std::fs::read_to_string(&flags).unwrap();
    let threads = written
        .split("--threads ")
        .nth(1)
        .and_then(|t| t.trim().parse::<usize>().ok());
    assert!(
        written.contains("--batch 2 --frames 16 --channels 6 --width 32 --threads")
            && threads.is_some_and(|t| t >= 1),
        "{written}"
    );
    for kind in ["train", "sample"] {
        let p = &paired[kind];
        assert_eq!(p["baseline_ms"], 1000.0, "{p}");
        let ours = p["ours_ms"].as_f64().unwrap();
        let ratios: Vec<f64> = p["ratios"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(ratios.len(), 3, "{p}");
        assert!(ratios.iter().all(|r| *r > 0.0 && *r < 1.0), "{p}");
        // The median ratio is the median of our turns over the baseline's constant 1000 ms.
        let median = p["ratio"]["median"].as_f64().unwrap();
        assert!((median - ours / 1000.0).abs() < 1e-12, "{p}");
    }
    let err = sinmdm_fails(tiny.iter().copied().chain(["--baseline-cmd", "echo hello"]));
    assert!(
        err.contains("expected its first line to be `ready"),
        "{err}"
    );
}
