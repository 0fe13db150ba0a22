//! `drillsim report DIR` opened in a real headless browser (Debian's chromium): the page loads
//! without console errors, every embedded image decodes, and a screenshot of it is not blank.
//!
//! Chromium is required: without it these tests fail (CI installs it in `.ci/run`).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn drillsim(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(args)
        .output()
        .expect("drillsim starts");
    assert!(
        out.status.success(),
        "drillsim {args:?} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// The chromium binary: `$CHROMIUM`, `/usr/bin/chromium`, or `chromium` on the PATH.
fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("CHROMIUM") {
        let p = PathBuf::from(p);
        assert!(
            p.is_file(),
            "$CHROMIUM = {} is not a file: point it at a chromium binary or unset it",
            p.display()
        );
        return p;
    }
    let candidates = ["/usr/bin/chromium", "/usr/bin/chromium-browser"];
    if let Some(p) = candidates.iter().find(|p| Path::new(p).is_file()) {
        return PathBuf::from(p);
    }
    if let Some(paths) = std::env::var_os("PATH") {
        for dir in std::env::split_paths(&paths) {
            let p = dir.join("chromium");
            if p.is_file() {
                return p;
            }
        }
    }
    panic!(
        "chromium not found (looked at $CHROMIUM, /usr/bin/chromium and the PATH): the report \
         test needs a real browser. Install Debian's chromium with `apt-get install -y chromium` \
         (.ci/run does this in CI)."
    );
}

/// Output of one headless chromium run on `page` with `extra` arguments, in a fresh profile,
/// killed after `limit`.
struct Browser {
    stdout: String,
    stderr: String,
}

fn run_chromium(page: &Path, extra: &[String], limit: Duration) -> Browser {
    let profile = tempfile::tempdir().unwrap();
    let mut cmd = Command::new(chromium());
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--enable-logging=stderr",
        "--v=0",
    ])
    .arg(format!("--user-data-dir={}", profile.path().display()))
    .args(extra)
    .arg(format!("file://{}", page.display()))
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("chromium starts");
    let mut out_pipe = child.stdout.take().unwrap();
    let mut err_pipe = child.stderr.take().unwrap();
    let out_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out_pipe.read_to_string(&mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err_pipe.read_to_string(&mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "chromium did not finish within {limit:?} on {}",
                page.display()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let stdout = out_reader.join().unwrap();
    let stderr = err_reader.join().unwrap();
    assert!(
        status.success(),
        "chromium failed ({status}) on {}:\n{stderr}",
        page.display()
    );
    Browser { stdout, stderr }
}

/// Console messages (errors, uncaught exceptions) chromium logged for the page.
fn console_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.contains(":CONSOLE")).collect()
}

fn check_report(dir: &Path, figures: usize) {
    let page = dir.join("report.html");
    let html = std::fs::read_to_string(&page).expect("report.html written");

    // Self-contained: every image embedded, nothing fetched.
    assert_eq!(
        html.matches("src=\"data:image/png;base64,").count(),
        figures,
        "every figure embedded as a PNG data URI"
    );
    for bad in [
        "src=\"http",
        "href=\"http",
        "<link",
        "url(http",
        "src=\"plots/",
    ] {
        assert!(
            !html.contains(bad),
            "report.html refers outside itself: {bad}"
        );
    }
    for part in [
        "id=\"verdict\"",
        "SSI",
        "Static state",
        "Window metrics",
        "Case",
    ] {
        assert!(html.contains(part), "report.html lacks {part}");
    }

    // Every image in the page decoded, and no console errors.
    let dom = run_chromium(
        &page,
        &[
            "--virtual-time-budget=10000".to_string(),
            "--dump-dom".to_string(),
        ],
        Duration::from_secs(120),
    );
    let marker = "data-images-loaded=\"";
    let at = dom.stdout.find(marker).unwrap_or_else(|| {
        panic!(
            "no <body data-images-loaded> in the DOM:\n{}",
            &dom.stdout[..dom.stdout.len().min(2000)]
        )
    });
    let value: String = dom.stdout[at + marker.len()..]
        .chars()
        .take_while(|&c| c != '"')
        .collect();
    let (ok, all) = value
        .split_once('/')
        .unwrap_or_else(|| panic!("the load script did not run: data-images-loaded=\"{value}\""));
    assert_eq!(all, figures.to_string(), "images in the page");
    assert_eq!(ok, all, "images that loaded: {value}");
    let console = console_lines(&dom.stderr);
    assert!(
        console.is_empty(),
        "the page logged to the console:\n{}",
        console.join("\n")
    );

    // A screenshot that is not blank.
    let shot = dir.join("screenshot.png");
    let run = run_chromium(
        &page,
        &[
            format!("--screenshot={}", shot.display()),
            "--window-size=1280,4000".to_string(),
        ],
        Duration::from_secs(120),
    );
    let console = console_lines(&run.stderr);
    assert!(
        console.is_empty(),
        "the page logged to the console:\n{}",
        console.join("\n")
    );
    let img = image::open(&shot)
        .unwrap_or_else(|e| panic!("screenshot {} unreadable: {e}", shot.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), (1280, 4000), "screenshot size");
    let n = (img.width() * img.height()) as f64;
    let (mut sum, mut sum2, mut coloured) = (0.0, 0.0, 0usize);
    for p in img.pixels() {
        let [r, g, b] = p.0;
        let y = 0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64;
        sum += y;
        sum2 += y * y;
        if r.max(g).max(b) - r.min(g).min(b) > 60 {
            coloured += 1;
        }
    }
    let variance = sum2 / n - (sum / n).powi(2);
    assert!(
        variance > 200.0,
        "screenshot looks blank (variance {variance:.1})"
    );
    assert!(
        coloured as f64 / n > 0.005,
        "screenshot shows no figures ({coloured} coloured pixels)"
    );
}

#[test]
fn run_report_renders_in_chromium() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    drillsim(&["run", "--duration", "4", "--out", &s(&dir)]);
    let out = drillsim(&["report", &s(&dir)]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("report.html"));
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(
        html.contains("qiu-yang-2013/stick-slip-15"),
        "names the case"
    );
    assert!(html.contains("drill collar"), "shows the case's sections");
    check_report(&dir, 3);
}

#[test]
fn mc_report_renders_in_chromium() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("mc");
    drillsim(&[
        "mc",
        "--samples",
        "4",
        "--duration",
        "2",
        "--keep-paths",
        "2",
        "--threads",
        "2",
        "--out",
        &s(&dir),
    ]);
    drillsim(&["report", &s(&dir)]);
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("Monte Carlo"), "says what kind of run");
    assert!(html.contains("kept sample paths"), "judges the kept paths");
    check_report(&dir, 5);
}
