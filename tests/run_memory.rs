//! A run's memory does not grow with its duration when the time series is streamed (issue 8,
//! item 8): the peak of the bytes allocated while simulating, measured by a counting global
//! allocator, is the same for a run 4× longer, while the in-memory recorder's peak grows by the
//! rows it holds (which shows the measure sees them).

use drillsim::case::{BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, parse_case};
use drillsim::model::Model;
use drillsim::output::{CsvSink, Window};
use drillsim::simulation::{RunRequest, simulate_streaming, simulate_with_progress};
use drillsim::solvers::NoNoise;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
/// One measurement at a time (the test harness runs tests on threads).
static SERIAL: Mutex<()> = Mutex::new(());

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Peak bytes allocated above the level at the start of `f`.
fn peak_during(f: impl FnOnce()) -> usize {
    let base = CURRENT.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    f();
    PEAK.load(Ordering::Relaxed) - base
}

fn request(model: &Model, duration: f64) -> RunRequest {
    let mut req = RunRequest::from_model(model);
    req.duration = duration;
    // A row every step, and one fixed window whatever the duration.
    req.output_interval = req.dt;
    req.windows = vec![Window { t0: 0.1, t1: 0.2 }];
    req
}

#[test]
fn streamed_run_memory_does_not_grow_with_duration() {
    let _serial = SERIAL.lock().unwrap();
    let (case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).unwrap();
    let model = Model::new(&case).unwrap();
    let streamed = |duration: f64| {
        peak_during(|| {
            let columns = drillsim::output::channels::series_columns(&model);
            let sink = CsvSink::new(std::io::sink(), &columns).unwrap();
            let (_, sink) = streamed_into(&model, duration, sink).unwrap();
            assert_eq!(sink.rows(), request(&model, duration).n_steps() + 1);
        })
    };
    let in_memory = |duration: f64| {
        peak_during(|| {
            let r =
                simulate_with_progress(&model, &request(&model, duration), &mut NoNoise, |_| {})
                    .unwrap();
            assert!(r.series.rows() > 1000);
        })
    };
    let (short, long) = (0.5, 2.0);
    let req = request(&model, long);
    let extra_rows = (req.n_steps() - request(&model, short).n_steps()) as usize;
    let row_bytes = drillsim::output::channels::series_columns(&model).len() * 8;
    let (s1, s2) = (streamed(short), streamed(long));
    let (m1, m2) = (in_memory(short), in_memory(long));
    assert!(
        m2 - m1 >= extra_rows * row_bytes * 9 / 10,
        "the in-memory peak grows by the rows it holds: {m1} → {m2} bytes"
    );
    assert!(
        s2 <= s1 + 64 * 1024,
        "streaming: peak {s1} bytes for {short} s but {s2} bytes for {long} s"
    );
}

/// A writer that fails like a full disk once `room` bytes are written, counting the calls after.
#[derive(Debug)]
struct FullDisk {
    room: usize,
    calls_after_full: usize,
}

impl std::io::Write for FullDisk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if buf.len() > self.room {
            self.calls_after_full += 1;
            return Err(std::io::Error::from_raw_os_error(libc_enospc()));
        }
        self.room -= buf.len();
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// ENOSPC on Linux and the BSDs.
fn libc_enospc() -> i32 {
    28
}

/// The paper case's model, its time-series columns and a disk with room for 50 kB.
fn paper_model_and_full_disk() -> (Model, Vec<String>, FullDisk) {
    let (case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).unwrap();
    let model = Model::new(&case).unwrap();
    let columns = drillsim::output::channels::series_columns(&model);
    let disk = FullDisk {
        room: 50_000,
        calls_after_full: 0,
    };
    (model, columns, disk)
}

/// `duration` seconds of `model` streamed into `sink` (the [`request`] of that duration).
fn streamed_into<S: drillsim::output::RowSink>(
    model: &Model,
    duration: f64,
    sink: S,
) -> Result<(drillsim::simulation::RunResult, S), drillsim::simulation::RunError> {
    let never = AtomicBool::new(false);
    simulate_streaming(
        model,
        &request(model, duration),
        &mut NoNoise,
        sink,
        |_| {},
        &never,
    )
}

#[test]
fn a_disk_that_fills_stops_the_run_with_an_output_error() {
    let _serial = SERIAL.lock().unwrap();
    let (model, columns, disk) = paper_model_and_full_disk();
    let sink = CsvSink::new(disk, &columns).unwrap();
    match streamed_into(&model, 2.0, sink) {
        Err(drillsim::simulation::RunError::Output(e)) => {
            assert_eq!(e.raw_os_error(), Some(28), "{e}")
        }
        Err(e) => panic!("expected an output error, got {e}"),
        Ok(_) => panic!("a full disk must fail the run"),
    }
}

#[test]
fn a_disk_that_fills_fails_the_run_written_in_the_background() {
    // The same full disk behind `run`'s writer thread: the error comes back with the writer's
    // own cause, either from a later row (the run stops) or from the finish.
    let _serial = SERIAL.lock().unwrap();
    let (model, columns, disk) = paper_model_and_full_disk();
    let sink = drillsim::output::BackgroundCsvSink::new(disk, &columns).unwrap();
    let e = match streamed_into(&model, 2.0, sink) {
        Err(drillsim::simulation::RunError::Output(e)) => e,
        Err(e) => panic!("expected an output error, got {e}"),
        Ok((_, sink)) => sink.finish().expect_err("a full disk must fail the run"),
    };
    assert_eq!(e.raw_os_error(), Some(28), "{e}");
}

#[test]
fn a_disk_that_fills_under_the_profile_fails_the_run() {
    // `run --profile`'s along-string rows go through a writer thread of their own too: the full
    // disk's error comes back with its cause from a later step (the run stops) or the finish.
    let _serial = SERIAL.lock().unwrap();
    let (model, columns, disk) = paper_model_and_full_disk();
    let req = request(&model, 2.0);
    let profile_columns = drillsim::output::profile::ProfileRecorder::<CsvSink<Vec<u8>>>::columns();
    let sink = drillsim::output::BackgroundCsvSink::new(disk, &profile_columns).unwrap();
    let mut profile = drillsim::output::profile::ProfileRecorder::new(
        &model,
        req.output_every(),
        req.dt,
        &req.windows,
        sink,
    );
    let never = AtomicBool::new(false);
    let run = drillsim::simulation::simulate_streaming_with(
        &model,
        &req,
        &mut NoNoise,
        CsvSink::new(std::io::sink(), &columns).unwrap(),
        Some(&mut |v: &drillsim::solvers::StepView<'_>| profile.observe(v)),
        |_| {},
        &never,
    );
    let e = match run {
        Err(drillsim::simulation::RunError::Output(e)) => e,
        Err(e) => panic!("expected an output error, got {e}"),
        Ok(_) => profile
            .into_sink()
            .finish()
            .expect_err("a full disk must fail the run"),
    };
    assert_eq!(e.raw_os_error(), Some(28), "{e}");
}

#[test]
fn streamed_run_in_the_background_writes_the_same_bytes_in_bounded_memory() {
    // `run`'s sink: the file of a CsvSink byte for byte, and a peak that does not grow with
    // the duration.
    let _serial = SERIAL.lock().unwrap();
    let (case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).unwrap();
    let model = Model::new(&case).unwrap();
    let columns = drillsim::output::channels::series_columns(&model);
    let sink = CsvSink::new(Vec::new(), &columns).unwrap();
    let direct = streamed_into(&model, 0.5, sink)
        .unwrap()
        .1
        .finish()
        .unwrap();
    let sink = drillsim::output::BackgroundCsvSink::new(Vec::new(), &columns).unwrap();
    let background = streamed_into(&model, 0.5, sink)
        .unwrap()
        .1
        .finish()
        .unwrap();
    assert!(direct.len() > 100_000);
    assert!(direct == background, "the two files differ");
    let peak = |duration: f64| {
        peak_during(|| {
            let sink = drillsim::output::BackgroundCsvSink::new(std::io::sink(), &columns).unwrap();
            streamed_into(&model, duration, sink)
                .unwrap()
                .1
                .finish()
                .unwrap();
        })
    };
    let (s1, s2) = (peak(0.5), peak(2.0));
    assert!(
        s2 <= s1 + 64 * 1024,
        "streaming in the background: peak {s1} bytes for 0.5 s but {s2} bytes for 2 s"
    );
}

#[test]
fn a_raised_stop_flag_interrupts_the_run() {
    let _serial = SERIAL.lock().unwrap();
    let (case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).unwrap();
    let model = Model::new(&case).unwrap();
    let stop = AtomicBool::new(false);
    let columns = drillsim::output::channels::series_columns(&model);
    let sink = CsvSink::new(std::io::sink(), &columns).unwrap();
    let req = request(&model, 2.0);
    let out = simulate_streaming(
        &model,
        &req,
        &mut NoNoise,
        sink,
        |t| {
            if t >= 0.5 {
                stop.store(true, Ordering::Relaxed);
            }
        },
        &stop,
    );
    match out {
        Err(drillsim::simulation::RunError::Interrupted { time_s }) => {
            assert!((0.5..0.6).contains(&time_s), "stopped at {time_s}")
        }
        other => panic!("expected an interruption, got {:?}", other.map(|_| ())),
    }
}
