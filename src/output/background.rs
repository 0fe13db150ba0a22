//! A [`RowSink`] that formats and writes its CSV on a thread of its own, beside the step loop.
//!
//! Formatting numbers is most of what writing a time series costs (about a tenth of a `central`
//! run's instructions on the paper case). [`BackgroundCsvSink`] only copies each row's values
//! into a batch; full batches go, in order, to one writer thread that formats and writes them
//! through a [`CsvSink`], so the file is byte for byte what a `CsvSink` writes, and the run's own
//! thread does not wait for the formatting while a second core is free. A few batches circulate
//! between the two threads and are reused: writing a row allocates nothing.

use super::channels::{CsvSink, RowSink};
use std::io::{self, Write};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

/// Rows per batch handed to the writer thread.
const BATCH_ROWS: usize = 64;
/// Batches in circulation (one being filled, the others being written or waiting).
const BATCHES: usize = 3;

/// Streams rows as CSV lines, formatted and written on a thread of its own ([`self`]): the same
/// bytes as a [`CsvSink`] on the same writer. An I/O error of the writer thread is returned by
/// the next [`RowSink::row`] or by [`Self::finish`]; dropping the sink waits for the thread.
#[derive(Debug)]
pub struct BackgroundCsvSink<W: Write + Send + 'static> {
    /// The batch being filled: `width` values per row, row after row.
    batch: Vec<f64>,
    width: usize,
    full: Option<SyncSender<Vec<f64>>>,
    free: Receiver<Vec<f64>>,
    writer: Option<JoinHandle<io::Result<CsvSink<W>>>>,
}

impl<W: Write + Send + 'static> BackgroundCsvSink<W> {
    /// A sink writing the header line `columns` to `w` first (on the calling thread, so an error
    /// there is returned at once), then every row on the writer thread.
    pub fn new(w: W, columns: &[String]) -> io::Result<Self> {
        let mut sink = CsvSink::new(w, columns)?;
        let width = columns.len();
        let (full, batches) = sync_channel::<Vec<f64>>(BATCHES);
        let (give_back, free) = sync_channel::<Vec<f64>>(BATCHES);
        for _ in 1..BATCHES {
            give_back
                .send(Vec::with_capacity(BATCH_ROWS * width))
                .expect("the receiver is alive");
        }
        let writer = std::thread::Builder::new()
            .name("drillsim-csv".into())
            .spawn(move || -> io::Result<CsvSink<W>> {
                for mut batch in batches {
                    if width > 0 {
                        for row in batch.chunks_exact(width) {
                            sink.row(row)?;
                        }
                    }
                    batch.clear();
                    // The producer may have finished; then the batch is not needed.
                    let _ = give_back.send(batch);
                }
                Ok(sink)
            })?;
        Ok(Self {
            batch: Vec::with_capacity(BATCH_ROWS * width),
            width,
            full: Some(full),
            free,
            writer: Some(writer),
        })
    }

    /// Hands the batch being filled to the writer thread and takes an empty one.
    fn hand_over(&mut self) -> io::Result<()> {
        let full = self.full.as_ref().expect("open until finished");
        let batch = std::mem::take(&mut self.batch);
        if full.send(batch).is_err() {
            return Err(self.writer_error());
        }
        match self.free.recv() {
            Ok(b) => {
                self.batch = b;
                Ok(())
            }
            Err(_) => Err(self.writer_error()),
        }
    }

    /// The writer thread has stopped early: its error.
    fn writer_error(&mut self) -> io::Error {
        self.full = None;
        match self.writer.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => e,
            Some(Err(_)) => io::Error::other("the CSV writer thread panicked"),
            Some(Ok(Ok(_))) | None => io::Error::other("the CSV writer thread stopped"),
        }
    }

    /// Writes the rows still in hand, waits for the writer thread, flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        if !self.batch.is_empty() {
            self.hand_over()?;
        }
        self.full = None;
        match self.writer.take().map(JoinHandle::join) {
            Some(Ok(result)) => result?.finish(),
            Some(Err(_)) => Err(io::Error::other("the CSV writer thread panicked")),
            None => Err(io::Error::other("the CSV writer thread stopped")),
        }
    }
}

impl<W: Write + Send + 'static> RowSink for BackgroundCsvSink<W> {
    fn row(&mut self, values: &[f64]) -> io::Result<()> {
        debug_assert_eq!(values.len(), self.width, "a row has the sink's columns");
        self.batch.extend_from_slice(values);
        if self.batch.len() >= BATCH_ROWS * self.width.max(1) {
            self.hand_over()?;
        }
        Ok(())
    }
}

impl<W: Write + Send + 'static> Drop for BackgroundCsvSink<W> {
    /// Ends the writer thread (what it was given is written) and waits for it, so nothing
    /// writes to the file once the sink is gone.
    fn drop(&mut self) {
        self.full = None;
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer that fails once `limit` bytes have been written.
    #[derive(Debug)]
    struct Failing {
        written: usize,
        limit: usize,
    }

    impl Write for Failing {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            if self.written + buf.len() > self.limit {
                return Err(io::Error::other("disk full"));
            }
            self.written += buf.len();
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn columns(n: usize) -> Vec<String> {
        (0..n).map(|k| format!("c{k}")).collect()
    }

    #[test]
    fn writes_what_the_csv_sink_writes() {
        // Row counts around the batch size, values of every kind: the same bytes as a CsvSink.
        for rows in [
            0,
            1,
            BATCH_ROWS - 1,
            BATCH_ROWS,
            BATCH_ROWS + 1,
            5 * BATCH_ROWS + 7,
        ] {
            let cols = columns(5);
            let mut direct = CsvSink::new(Vec::new(), &cols).unwrap();
            let mut background = BackgroundCsvSink::new(Vec::new(), &cols).unwrap();
            for r in 0..rows {
                let x = r as f64;
                let row = [x, -x * 1e-7, 1.0 / (x + 0.5), f64::NAN, 3e300 * x];
                direct.row(&row).unwrap();
                background.row(&row).unwrap();
            }
            let a = direct.finish().unwrap();
            let b = background.finish().unwrap();
            assert_eq!(a, b, "{rows} rows");
            assert_eq!(
                String::from_utf8(b).unwrap().lines().count(),
                rows + 1,
                "{rows} rows and the header"
            );
        }
    }

    #[test]
    fn an_error_of_the_writer_reaches_the_producer() {
        // The writer fails after a few hundred bytes: a later row or the finish says so, with the
        // writer's error, and nothing hangs.
        let cols = columns(3);
        let mut sink = BackgroundCsvSink::new(
            Failing {
                written: 0,
                limit: 500,
            },
            &cols,
        )
        .unwrap();
        let mut error = None;
        for r in 0..100 * BATCH_ROWS {
            if let Err(e) = sink.row(&[r as f64, 1.5, -2.25]) {
                error = Some(e);
                break;
            }
        }
        let e = match error {
            Some(e) => e,
            None => sink.finish().expect_err("the writer failed"),
        };
        assert_eq!(e.to_string(), "disk full");
    }

    #[test]
    fn dropping_the_sink_waits_for_the_writer() {
        // A sink dropped unfinished (a run that failed) ends its thread: what it was handed is
        // written and the shared buffer is free again.
        use std::sync::{Arc, Mutex};
        #[derive(Clone)]
        struct Shared(Arc<Mutex<Vec<u8>>>);
        impl Write for Shared {
            fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(buf);
                Ok(buf.len())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let out = Shared(Arc::new(Mutex::new(Vec::new())));
        let mut sink = BackgroundCsvSink::new(out.clone(), &columns(2)).unwrap();
        for r in 0..3 * BATCH_ROWS {
            sink.row(&[r as f64, 0.5]).unwrap();
        }
        drop(sink);
        assert_eq!(Arc::strong_count(&out.0), 1, "the writer thread has ended");
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text.lines().count(), 1 + 3 * BATCH_ROWS);
    }
}
