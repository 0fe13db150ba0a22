//! Output quantities (docs/model.md §13): time-series channels, window metrics and the files of a run.

pub mod background;
pub mod channels;
pub mod files;
pub mod format;
pub mod metrics;
pub mod profile;
pub mod staging;

pub use background::BackgroundCsvSink;
pub use channels::{CsvSink, Recorder, RowSink, TimeSeries, TimeSeriesRecorder};
pub use metrics::{Window, WindowAccumulator, WindowMetrics};
