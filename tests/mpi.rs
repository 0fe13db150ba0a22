//! drillsim over MPI (cargo feature `mpi`, docs/cluster.md).
//!
//! Without the feature: the binary links no MPI library and ignores an MPI launcher's variables.
//! With it (`cargo test --release --features mpi --test mpi`, needs Open MPI's `mpirun`):
//! `mpirun -n 1, 2, 3 drillsim mc` write the `stats.csv` of a single run byte for byte, and one
//! failing rank (impossible sample range, killed, stopped) ends the job with a non-zero status
//! within a bounded time and no `summary.json`. The single run is that of `DRILLSIM_NOMPI_BIN`
//! (a build without the feature, as `.ci/run` provides) when set, else of this binary started
//! without a launcher, which never touches MPI.

use std::process::Command;

fn drillsim() -> &'static str {
    env!("CARGO_BIN_EXE_drillsim")
}

/// A small ensemble: 40 samples (3 blocks of 16, the last one short) × 2 s of the default case.
const SMALL: [&str; 11] = [
    "mc",
    "--samples",
    "40",
    "--duration",
    "2",
    "--integrator",
    "central",
    "--dt",
    "auto",
    "--threads",
    "1",
];

#[cfg(not(feature = "mpi"))]
#[test]
fn the_default_build_links_no_mpi() {
    // The dynamic libraries the loader would map.
    let ldd = Command::new("ldd").arg(drillsim()).output().expect("ldd");
    assert!(
        ldd.status.success(),
        "{}",
        String::from_utf8_lossy(&ldd.stderr)
    );
    let libs = String::from_utf8_lossy(&ldd.stdout);
    assert!(libs.contains("libc.so"), "ldd lists no libc: {libs}");
    for lib in ["libmpi", "libopen-rte", "libopen-pal", "libpmix"] {
        assert!(
            !libs.contains(lib),
            "the default binary links {lib}:\n{libs}"
        );
    }
    // And no MPI symbol linked in statically either.
    let bytes = std::fs::read(drillsim()).unwrap();
    for sym in [&b"MPI_Init_thread"[..], b"MPI_Allgather", b"ompi_mpi_"] {
        assert!(
            !bytes.windows(sym.len()).any(|w| w == sym),
            "the default binary contains {}",
            String::from_utf8_lossy(sym)
        );
    }
}

#[cfg(not(feature = "mpi"))]
#[test]
fn the_default_build_ignores_an_mpi_launcher() {
    // As if started by `mpirun -n 2`: the default build runs the whole ensemble by itself.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = Command::new(drillsim())
        .args(SMALL)
        .arg("--out")
        .arg(&out)
        .env("OMPI_COMM_WORLD_SIZE", "2")
        .env("OMPI_COMM_WORLD_RANK", "1")
        .env("PMIX_RANK", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["samples_completed"], 40);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("MPI"));
}

#[cfg(feature = "mpi")]
mod with_mpi {
    use super::*;
    use std::path::Path;
    use std::process::{Child, ExitStatus, Output, Stdio};
    use std::time::{Duration, Instant};

    /// `mpirun` as root, more ranks than cores allowed, with `ranks` then the program and its
    /// arguments (`:` separates the programs of an MPMD launch).
    fn mpirun(args: &[&str]) -> Command {
        let mut c = Command::new("mpirun");
        c.args(["--allow-run-as-root", "--oversubscribe"])
            .args(args);
        c
    }

    /// Waits for `child` at most `limit`; kills it and fails the test past that.
    fn wait_bounded(mut child: Child, limit: Duration) -> (Output, Duration) {
        let start = Instant::now();
        loop {
            if child.try_wait().unwrap().is_some() {
                return (child.wait_with_output().unwrap(), start.elapsed());
            }
            if start.elapsed() > limit {
                let _ = child.kill();
                let o = child.wait_with_output().unwrap();
                panic!(
                    "still running after {limit:?}: a hang\n{}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn run_bounded(mut c: Command, limit: Duration) -> (Output, Duration) {
        let child = c
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cannot start mpirun (install openmpi-bin)");
        wait_bounded(child, limit)
    }

    /// stderr with the report's line wrapping and frame undone.
    fn text(o: &Output) -> String {
        String::from_utf8_lossy(&o.stderr)
            .replace('│', " ")
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ")
    }

    fn ok(status: ExitStatus, o: &Output) {
        assert!(status.success(), "failed ({status}):\n{}", text(o));
    }

    fn summary(dir: &Path) -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
    }

    #[test]
    fn one_two_and_three_ranks_write_the_single_run_stats_byte_for_byte() {
        let tmp = tempfile::tempdir().unwrap();
        let single = tmp.path().join("single");
        let reference = std::env::var("DRILLSIM_NOMPI_BIN").unwrap_or(drillsim().to_string());
        let o = Command::new(&reference)
            .args(SMALL)
            .arg("--out")
            .arg(&single)
            .env_remove("OMPI_COMM_WORLD_SIZE")
            .env_remove("PMIX_RANK")
            .env_remove("PMI_RANK")
            .env_remove("PMI_SIZE")
            .output()
            .unwrap();
        ok(o.status, &o);
        let expected = std::fs::read(single.join("stats.csv")).unwrap();
        // A header and 201 rows (t = 0 … 2 s every 0.01 s, the case's output interval).
        assert_eq!(expected.iter().filter(|&&b| b == b'\n').count(), 202);
        let s1 = summary(&single);
        for ranks in ["1", "2", "3"] {
            let out = tmp.path().join(format!("mpi{ranks}"));
            let mut c = mpirun(&["-n", ranks, drillsim()]);
            c.args(SMALL).arg("--out").arg(&out);
            let (o, _) = run_bounded(c, Duration::from_secs(120));
            ok(o.status, &o);
            let got = std::fs::read(out.join("stats.csv")).unwrap();
            assert!(
                got == expected,
                "{ranks} ranks: stats.csv differs from the single run"
            );
            let s = summary(&out);
            assert_eq!(s["status"], "ok");
            assert_eq!(s["samples_completed"], 40);
            assert_eq!(s["windows"], s1["windows"], "{ranks} ranks: window figures");
            assert_eq!(s["static"], s1["static"]);
            // One thread per rank.
            assert_eq!(s["threads"].as_u64(), Some(ranks.parse().unwrap()));
            let stdout = String::from_utf8_lossy(&o.stdout);
            assert!(
                stdout.contains(&format!("on {ranks} MPI ranks")),
                "rank 0 reports the job: {stdout}"
            );
            assert_eq!(
                stdout.matches("samples × ").count(),
                1,
                "only rank 0 reports: {stdout}"
            );
        }
    }

    #[test]
    fn a_rank_with_an_impossible_sample_range_ends_the_job_without_output() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let o = out.to_str().unwrap();
        // Rank 1 is given 16 samples: one block, none left for the second of two ranks.
        let mut args = vec!["-n", "1", drillsim()];
        args.extend(SMALL);
        args.extend(["--out", o, ":", "-n", "1", drillsim()]);
        let mut bad = SMALL.to_vec();
        bad[2] = "16";
        args.extend(bad);
        args.extend(["--out", o]);
        let (res, took) = run_bounded(mpirun(&args), Duration::from_secs(60));
        assert_eq!(res.status.code(), Some(2), "{}", text(&res));
        let err = text(&res);
        assert!(err.contains("MPI rank 1 of 2"), "{err}");
        assert!(
            err.contains("16 samples make 1 blocks of 16, fewer than the 2 MPI ranks"),
            "{err}"
        );
        assert!(!out.exists(), "--out was created");
        assert!(took < Duration::from_secs(60));

        // Every rank without samples: 3 ranks, 2 blocks; said once.
        let mut c = mpirun(&["-n", "3", drillsim()]);
        c.args([
            "mc",
            "--samples",
            "32",
            "--duration",
            "1",
            "--threads",
            "1",
            "--out",
            o,
        ]);
        let (res, _) = run_bounded(c, Duration::from_secs(60));
        assert_eq!(res.status.code(), Some(2), "{}", text(&res));
        assert_eq!(text(&res).matches("fewer than the 3 MPI ranks").count(), 1);
        assert!(!out.exists());

        // Ranks given different settings are refused before any work.
        let mut args = vec!["-n", "1", drillsim()];
        args.extend(SMALL);
        args.extend(["--out", o, ":", "-n", "1", drillsim()]);
        args.extend(SMALL);
        args.extend(["--seed", "7", "--out", o]);
        let (res, _) = run_bounded(mpirun(&args), Duration::from_secs(60));
        assert_eq!(res.status.code(), Some(2), "{}", text(&res));
        assert!(text(&res).contains("MPI rank(s) 1 given other settings than rank 0"));
        assert!(!out.exists());
    }

    #[test]
    fn a_diverging_rank_ends_the_job_without_output() {
        // An absurd intensity: every sample diverges within a few steps, in a single run too.
        let tmp = tempfile::tempdir().unwrap();
        let mut args = SMALL.to_vec();
        args[2] = "32";
        args[4] = "1";
        args.extend(["--s0", "1e40"]);
        let single = tmp.path().join("single");
        let o = Command::new(drillsim())
            .args(&args)
            .arg("--out")
            .arg(&single)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1));
        assert_eq!(summary(&single)["status"], "diverged");
        let out = tmp.path().join("out");
        let mut c = mpirun(&["-n", "2", drillsim()]);
        c.args(&args).arg("--out").arg(&out);
        let (o, took) = run_bounded(c, Duration::from_secs(60));
        assert_eq!(o.status.code(), Some(1), "{}", text(&o));
        assert!(text(&o).contains("diverged"), "{}", text(&o));
        assert!(text(&o).contains("nothing was written to --out"));
        assert!(!out.exists(), "--out was created");
        assert!(took < Duration::from_secs(60));
    }

    #[test]
    fn other_commands_are_refused_on_several_ranks_and_run_on_one() {
        let mut c = mpirun(&["-n", "2", drillsim()]);
        c.arg("static");
        let (o, _) = run_bounded(c, Duration::from_secs(60));
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let said = "drillsim static: only `drillsim mc`, `uq` and `map` run over MPI ranks (2 were started)";
        assert_eq!(text(&o).matches(said).count(), 1, "{}", text(&o));
        assert!(o.stdout.is_empty());
        let mut c = mpirun(&["-n", "1", drillsim()]);
        c.arg("static");
        let (o, _) = run_bounded(c, Duration::from_secs(60));
        assert!(o.status.success(), "{}", text(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("hook load F_h"));
    }

    /// The pid of MPI rank `rank` among the children of `mpirun` (Open MPI sets
    /// `OMPI_COMM_WORLD_RANK` in each rank's environment), waiting for it at most 30 s.
    fn rank_pid(mpirun: u32, rank: u32) -> u32 {
        let start = Instant::now();
        let want = format!("OMPI_COMM_WORLD_RANK={rank}");
        while start.elapsed() < Duration::from_secs(30) {
            let tasks = std::fs::read_dir(format!("/proc/{mpirun}/task")).unwrap();
            for t in tasks.flatten() {
                let children =
                    std::fs::read_to_string(t.path().join("children")).unwrap_or_default();
                for pid in children.split_whitespace() {
                    let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap_or_default();
                    if env.split(|&b| b == 0).any(|v| v == want.as_bytes()) {
                        return pid.parse().unwrap();
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("no MPI rank {rank} under mpirun {mpirun}");
    }

    /// A run long enough to be caught mid-way into `out`: 64 samples × 2000 s, about a minute per
    /// rank here, so a job that ends within the tests' 60-s bound was ended by the failure.
    fn long_run(out: &Path, env: &[(&str, &str)]) -> Child {
        let mut args = SMALL.to_vec();
        args[2] = "64";
        args[4] = "2000";
        let mut c = mpirun(&["-n", "2", drillsim()]);
        c.args(args).arg("--out").arg(out);
        for (k, v) in env {
            c.env(k, v);
        }
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    }

    /// The run had started (rank 0 announced it), and wrote neither summary.json nor anything
    /// else into `out`.
    fn nothing_written(o: &Output, out: &Path) {
        assert!(
            text(o).contains("64 samples (4 blocks of 16) over 2 MPI ranks"),
            "the run did not start:\n{}",
            text(o)
        );
        assert!(!out.join("summary.json").exists(), "summary.json written");
        assert!(!out.exists(), "--out was created");
    }

    #[test]
    fn a_killed_rank_ends_the_job_without_output() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let child = long_run(&out, &[]);
        let pid = rank_pid(child.id(), 1);
        std::thread::sleep(Duration::from_millis(1500));
        assert!(
            Command::new("kill")
                .args(["-9", &pid.to_string()])
                .status()
                .unwrap()
                .success()
        );
        let (o, took) = wait_bounded(child, Duration::from_secs(60));
        assert!(
            !o.status.success(),
            "a killed rank gave status 0:\n{}",
            text(&o)
        );
        assert!(took < Duration::from_secs(60));
        nothing_written(&o, &out);
    }

    #[test]
    fn a_stopped_rank_ends_the_job_after_the_silence_limit() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let child = long_run(&out, &[("DRILLSIM_MPI_SILENCE_S", "2")]);
        let pid = rank_pid(child.id(), 1).to_string();
        std::thread::sleep(Duration::from_millis(1000));
        // Stopped, not dead: the launcher sees nothing wrong; rank 0's bounded wait must.
        assert!(
            Command::new("kill")
                .args(["-STOP", &pid])
                .status()
                .unwrap()
                .success()
        );
        let (o, took) = wait_bounded(child, Duration::from_secs(60));
        let _ = Command::new("kill").args(["-9", &pid]).status();
        assert_eq!(o.status.code(), Some(1), "{}", text(&o));
        assert!(
            text(&o).contains("MPI rank 1 has sent nothing for 2 s"),
            "{}",
            text(&o)
        );
        assert!(took < Duration::from_secs(30), "took {took:?}");
        nothing_written(&o, &out);
        let staging = tmp.path().join(".out.drillsim-new");
        assert!(!staging.exists(), "staging folder left behind");
    }

    /// A single run without a launcher, by the default build when `DRILLSIM_NOMPI_BIN` is set.
    fn single_run(args: &[&str], out: &Path) -> Output {
        let reference = std::env::var("DRILLSIM_NOMPI_BIN").unwrap_or(drillsim().to_string());
        let o = Command::new(&reference)
            .args(args)
            .arg("--out")
            .arg(out)
            .env_remove("OMPI_COMM_WORLD_SIZE")
            .env_remove("PMIX_RANK")
            .env_remove("PMI_RANK")
            .env_remove("PMI_SIZE")
            .output()
            .unwrap();
        ok(o.status, &o);
        o
    }

    /// 7 samples (rows) × 1.5 s of the built-in uncertain case: uneven shares over 2 and 3 ranks.
    const UQ: [&str; 11] = [
        "uq",
        "--samples",
        "7",
        "--duration",
        "1.5",
        "--integrator",
        "central",
        "--dt",
        "auto",
        "--threads",
        "1",
    ];

    #[test]
    fn uq_on_one_two_and_three_ranks_writes_the_single_run_files_byte_for_byte() {
        let tmp = tempfile::tempdir().unwrap();
        for sobol in [false, true] {
            let mut args = UQ.to_vec();
            if sobol {
                // 4 Saltelli rows of d + 2 = 4 runs each: a rank's share is whole rows.
                args[2] = "4";
                args.push("--sobol");
            }
            let single = tmp.path().join(format!("single-{sobol}"));
            single_run(&args, &single);
            let csv = std::fs::read(single.join("samples.csv")).unwrap();
            let json = std::fs::read(single.join("summary.json")).unwrap();
            let runs = if sobol { 16 } else { 7 };
            assert_eq!(csv.iter().filter(|&&b| b == b'\n').count(), runs + 1);
            for ranks in ["1", "2", "3"] {
                let out = tmp.path().join(format!("mpi{ranks}-{sobol}"));
                let mut c = mpirun(&["-n", ranks, drillsim()]);
                c.args(&args).arg("--out").arg(&out);
                let (o, _) = run_bounded(c, Duration::from_secs(120));
                ok(o.status, &o);
                let what = format!("{ranks} ranks, sobol {sobol}");
                assert!(
                    std::fs::read(out.join("samples.csv")).unwrap() == csv,
                    "{what}: samples.csv differs from the single run"
                );
                assert!(
                    std::fs::read(out.join("summary.json")).unwrap() == json,
                    "{what}: summary.json differs from the single run"
                );
                let stdout = String::from_utf8_lossy(&o.stdout);
                assert!(
                    stdout.contains(&format!("{runs} runs in"))
                        && stdout.contains(&format!("on {ranks} MPI ranks ({ranks} threads")),
                    "{what}: rank 0 reports the job: {stdout}"
                );
                assert_eq!(stdout.matches("P(stick-slip)").count(), 1, "{stdout}");
            }
        }
    }

    #[test]
    fn uq_refuses_more_ranks_than_rows_and_part_before_any_work() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let mut args = UQ.to_vec();
        args[2] = "2";
        let mut c = mpirun(&["-n", "3", drillsim()]);
        c.args(&args).arg("--out").arg(&out);
        let (o, _) = run_bounded(c, Duration::from_secs(60));
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let said = "2 rows (--samples) are fewer than the 3 MPI ranks (every rank needs a row";
        assert_eq!(text(&o).matches(said).count(), 1, "{}", text(&o));
        assert!(!out.exists(), "--out was created");
        let mut c = mpirun(&["-n", "2", drillsim()]);
        c.args(UQ).args(["--part", "1/2", "--out"]).arg(&out);
        let (o, _) = run_bounded(c, Duration::from_secs(60));
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains("--part: under MPI the ranks split the rows themselves"));
        assert!(!out.exists(), "--out was created");
    }

    #[test]
    fn uq_with_a_killed_rank_ends_the_job_without_output() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        // 16 samples × 2000 s: about 45 s per rank here (4.5 s at 200 s let a fast run finish
        // before the kill).
        let mut args = UQ.to_vec();
        args[2] = "16";
        args[4] = "2000";
        let mut c = mpirun(&["-n", "2", drillsim()]);
        c.args(&args).arg("--out").arg(&out);
        let child = c
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = rank_pid(child.id(), 1);
        std::thread::sleep(Duration::from_millis(1500));
        assert!(
            Command::new("kill")
                .args(["-9", &pid.to_string()])
                .status()
                .unwrap()
                .success()
        );
        let (o, took) = wait_bounded(child, Duration::from_secs(60));
        assert!(!o.status.success(), "status 0:\n{}", text(&o));
        assert!(took < Duration::from_secs(60));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("over 2 MPI ranks"),
            "the run did not start:\n{}",
            text(&o)
        );
        assert!(
            !String::from_utf8_lossy(&o.stdout).contains("runs in"),
            "the run finished before the kill: make it longer"
        );
        assert!(!out.exists(), "--out was created");
    }

    /// 3 × 2 points × 2 s of the built-in case.
    const MAP: [&str; 11] = [
        "map",
        "--integrator",
        "central",
        "--speeds",
        "15:30:3",
        "--hook-load-ratios",
        "0.6:0.8:2",
        "--duration",
        "2",
        "--threads",
        "1",
    ];

    /// A map's summary.json without what depends on the job (threads, wall time).
    fn map_summary(dir: &Path) -> (serde_json::Value, serde_json::Value) {
        let mut s = summary(dir);
        let threads = s["threads"].clone();
        let o = s.as_object_mut().unwrap();
        assert!(o.remove("wall_time_s").is_some() && o.remove("threads").is_some());
        (s, threads)
    }

    #[test]
    fn map_on_one_two_and_four_ranks_writes_the_single_run_map_byte_for_byte() {
        let tmp = tempfile::tempdir().unwrap();
        let single = tmp.path().join("single");
        single_run(&MAP, &single);
        let csv = std::fs::read(single.join("map.csv")).unwrap();
        assert_eq!(csv.iter().filter(|&&b| b == b'\n').count(), 7);
        let (s1, _) = map_summary(&single);
        for ranks in ["1", "2", "4"] {
            let out = tmp.path().join(format!("mpi{ranks}"));
            let mut c = mpirun(&["-n", ranks, drillsim()]);
            c.args(MAP).arg("--out").arg(&out);
            let (o, _) = run_bounded(c, Duration::from_secs(120));
            ok(o.status, &o);
            assert!(
                std::fs::read(out.join("map.csv")).unwrap() == csv,
                "{ranks} ranks: map.csv differs from the single run"
            );
            let (s, threads) = map_summary(&out);
            assert_eq!(s, s1, "{ranks} ranks: summary.json");
            assert_eq!(threads.as_u64(), Some(ranks.parse().unwrap()));
            assert_eq!(
                String::from_utf8_lossy(&o.stdout)
                    .matches("6 points in")
                    .count(),
                1
            );
        }
        // More ranks than points: refused before any work, said once.
        let out = tmp.path().join("seven");
        let mut c = mpirun(&["-n", "7", drillsim()]);
        c.args(MAP).arg("--out").arg(&out);
        let (o, _) = run_bounded(c, Duration::from_secs(60));
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let said = "the map has 6 points, fewer than the 7 MPI ranks";
        assert_eq!(text(&o).matches(said).count(), 1, "{}", text(&o));
        assert!(!out.exists());
    }

    #[test]
    fn map_with_a_killed_rank_ends_the_job_without_output() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        // 8 points × 2000 s: about 15 s per rank here (at 200 s the map ended before the kill).
        let mut args = MAP.to_vec();
        args[4] = "15:30:4";
        args[8] = "2000";
        let mut c = mpirun(&["-n", "2", drillsim()]);
        c.args(&args).arg("--out").arg(&out);
        let child = c
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = rank_pid(child.id(), 1);
        std::thread::sleep(Duration::from_millis(1500));
        assert!(
            Command::new("kill")
                .args(["-9", &pid.to_string()])
                .status()
                .unwrap()
                .success()
        );
        let (o, took) = wait_bounded(child, Duration::from_secs(60));
        assert!(!o.status.success(), "status 0:\n{}", text(&o));
        assert!(took < Duration::from_secs(60));
        assert!(
            text(&o).contains("8 points, 2000 s each"),
            "the run did not start:\n{}",
            text(&o)
        );
        assert!(
            !String::from_utf8_lossy(&o.stdout).contains("points in"),
            "the map finished before the kill: make it longer"
        );
        assert!(!out.exists(), "--out was created");
    }
}

#[test]
fn ci_installs_open_mpi_and_runs_these_tests_with_the_feature() {
    let ci = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/.ci/run")).unwrap();
    let at = |needle: &str| {
        ci.find(needle)
            .unwrap_or_else(|| panic!(".ci/run lacks `{needle}`"))
    };
    let suite = at("cargo test --release --no-fail-fast\n");
    let install = at("libopenmpi-dev openmpi-bin libclang-dev");
    let mpi = at("cargo test --release --features mpi --no-fail-fast --test mpi");
    assert!(suite < install && install < mpi);
    // The reference single run is the default build's binary, copied before the feature build.
    assert!(at("cp target/release/drillsim") < mpi && at("DRILLSIM_NOMPI_BIN=") < mpi);
}

/// The README's cluster commands, as written, with `target/release/drillsim` this binary and
/// `examples/` the repository's (run in a scratch folder; as root, Open MPI's variables allow it).
#[cfg(feature = "mpi")]
#[test]
fn the_readme_cluster_commands_run_as_written() {
    let root = env!("CARGO_MANIFEST_DIR");
    let readme = std::fs::read_to_string(format!("{root}/README.md")).unwrap();
    let section = &readme[readme
        .find("\n## Cluster")
        .expect("README has a Cluster section")..];
    let start = section.find("```sh\n").unwrap() + 6;
    let block = &section[start..start + section[start..].find("```").unwrap()];
    let lines: Vec<&str> = block
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#') && !l.starts_with("cargo "))
        .collect();
    assert!(
        lines.iter().any(|l| l.starts_with("mpirun -n 2 ")),
        "{block}"
    );
    let tmp = tempfile::tempdir().unwrap();
    for line in lines {
        let cmd = line
            .replace("target/release/drillsim", drillsim())
            .replace("examples/", &format!("{root}/examples/"));
        let o = Command::new("bash")
            .args(["-c", &cmd])
            .current_dir(tmp.path())
            .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
            .env("OMPI_MCA_rmaps_base_oversubscribe", "1")
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "`{line}` failed:\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
