//! A Monte Carlo ensemble split into parts (`drillsim mc --part K/P`) and merged
//! (`drillsim mc-merge`) reproduces a single run bit for bit; bad sets of parts are refused.

use std::path::Path;
use std::process::{Command, Output};

fn drillsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(args)
        .output()
        .expect("cannot start drillsim")
}

/// A small, fast ensemble: 40 samples (3 blocks of 16) × 2 s of the default case.
const BASE: [&str; 9] = [
    "mc",
    "--samples",
    "40",
    "--duration",
    "2",
    "--integrator",
    "central",
    "--dt",
    "auto",
];

fn mc(out: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<&str> = BASE.to_vec();
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", out.to_str().unwrap()]);
    drillsim(&args)
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "drillsim failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn merge(parts: &[&Path], out: &Path) -> Output {
    let mut args = vec!["mc-merge".to_string()];
    args.extend(parts.iter().map(|p| p.to_str().unwrap().to_string()));
    args.extend(["--out".to_string(), out.to_str().unwrap().to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    drillsim(&args)
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn parts_merge_to_the_single_run_bit_for_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let whole = d.join("whole");
    ok(&mc(&whole, &["--threads", "2"]));

    // Three parts (one block each; the last holds 8 samples), merged in shuffled order.
    let parts: Vec<_> = (1..=3).map(|k| d.join(format!("p{k}"))).collect();
    for (k, p) in parts.iter().enumerate() {
        let part = format!("{}/3", k + 1);
        ok(&mc(p, &["--threads", "1", "--part", &part]));
        assert!(p.join("partial.json").exists());
        assert!(!p.join("stats.csv").exists());
        assert_eq!(summary(p)["status"], "partial");
    }
    let merged = d.join("merged");
    ok(&merge(&[&parts[2], &parts[0], &parts[1]], &merged));
    let a = std::fs::read(whole.join("stats.csv")).unwrap();
    let b = std::fs::read(merged.join("stats.csv")).unwrap();
    assert!(a == b, "merged stats.csv differs from the single run");
    let (sa, sb) = (summary(&whole), summary(&merged));
    for key in [
        "windows",
        "samples",
        "samples_completed",
        "seed",
        "s0",
        "dt",
        "static",
    ] {
        assert_eq!(sa[key], sb[key], "summary.json `{key}` differs");
    }
    assert_eq!(sb["status"], "ok");

    // Two uneven parts (1 block and 2 blocks) give the same bytes too.
    let (q1, q2) = (d.join("q1"), d.join("q2"));
    ok(&mc(&q1, &["--part", "1/2"]));
    ok(&mc(&q2, &["--part", "2/2"]));
    let merged2 = d.join("merged2");
    ok(&merge(&[&q1, &q2], &merged2));
    assert!(a == std::fs::read(merged2.join("stats.csv")).unwrap());

    // Missing, overlapping and foreign parts are refused with status 2.
    let refused = |o: Output, what: &str| {
        assert_eq!(
            o.status.code(),
            Some(2),
            "{what}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    let x = d.join("x");
    refused(merge(&[&parts[0], &parts[1]], &x), "missing part");
    refused(
        merge(&[&parts[0], &parts[1], &parts[1], &parts[2]], &x),
        "duplicate",
    );
    refused(merge(&[&q1, &parts[1], &parts[2], &q2], &x), "overlap");
    let other = d.join("other");
    ok(&mc(&other, &["--part", "3/3", "--seed", "7"]));
    refused(merge(&[&parts[0], &parts[1], &other], &x), "other seed");
    refused(merge(&[&parts[0], &whole], &x), "not a part");
    assert!(!x.join("stats.csv").exists());
}

#[test]
fn bad_parts_are_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("o");
    for extra in [
        &["--part", "4/4"][..],
        &["--part", "0/3"],
        &["--part", "3/2"],
        &["--part", "x"],
        &["--part", "1/2", "--keep-paths", "2"],
    ] {
        let o = mc(&out, extra);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
    }
    assert!(!out.join("summary.json").exists());
}
