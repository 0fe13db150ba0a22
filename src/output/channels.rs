//! Time-series channels of docs/model.md §13, recorded every `k` steps into memory or streamed to a
//! file as the run goes.

use crate::fe::{Dof, Mesh};
use crate::model::Model;
use crate::solvers::StepView;

/// Names of the fixed channels, in column order (element stresses follow).
pub const FIXED_CHANNELS: [&str; 11] = [
    "time_s",
    "bit_speed_rad_s",
    "top_speed_rad_s",
    "bit_axial_displacement_m",
    "bit_axial_velocity_m_s",
    "bit_lateral_v_m",
    "bit_lateral_w_m",
    "wob_n",
    "tob_nm",
    "motor_current_a",
    "motor_torque_nm",
];

/// Recorded rows: `columns` names and row-major `data`.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeSeries {
    /// Column names.
    pub columns: Vec<String>,
    /// Row-major values.
    pub data: Vec<f64>,
}

impl TimeSeries {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        if self.columns.is_empty() {
            0
        } else {
            self.data.len() / self.columns.len()
        }
    }

    /// Row `r`.
    pub fn row(&self, r: usize) -> &[f64] {
        let c = self.columns.len();
        &self.data[r * c..(r + 1) * c]
    }

    /// Index of a column by name.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// A whole column by name.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.column_index(name)?;
        Some((0..self.rows()).map(|r| self.row(r)[j]).collect())
    }
}

/// Element torsional stress map: `τₑ = G r_o (θu,2 − θu,1) / l` (Fig. 5).
#[derive(Debug, Clone)]
struct StressMap {
    /// Per element: (θu DOF above, θu DOF below, `G r_o / l`).
    terms: Vec<(Option<usize>, Option<usize>, f64)>,
}

impl StressMap {
    fn new(mesh: &Mesh) -> Self {
        let terms = mesh
            .elements
            .iter()
            .map(|e| {
                (
                    mesh.dof(e.nodes[0], Dof::ThetaU),
                    mesh.dof(e.nodes[1], Dof::ThetaU),
                    e.props.g * e.props.outer_radius / e.length,
                )
            })
            .collect();
        Self { terms }
    }
}

/// Where recorded rows go: kept in memory ([`TimeSeries`]) or streamed to a file ([`CsvSink`]).
pub trait RowSink {
    /// Takes one row (the recorder's columns, in order). An error stops the run that records.
    fn row(&mut self, values: &[f64]) -> std::io::Result<()>;
}

impl RowSink for TimeSeries {
    #[inline]
    fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        self.data.extend_from_slice(values);
        Ok(())
    }
}

/// Streams rows as CSV lines (numbers in shortest round-trip form, `{:e}`) to a writer, so a
/// run's memory does not grow with its duration. Writing a row allocates nothing.
#[derive(Debug)]
pub struct CsvSink<W: std::io::Write> {
    w: W,
    rows: u64,
    /// The row being written (its capacity kept from row to row).
    line: Vec<u8>,
}

impl<W: std::io::Write> CsvSink<W> {
    /// A sink writing the header line `columns` to `w` first.
    pub fn new(mut w: W, columns: &[String]) -> std::io::Result<Self> {
        w.write_all(columns.join(",").as_bytes())?;
        w.write_all(b"\n")?;
        let line = Vec::with_capacity(columns.len() * (EXP_MAX_LEN + 1) + 1);
        Ok(Self { w, rows: 0, line })
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.w.flush()?;
        Ok(self.w)
    }
}

impl<W: std::io::Write> RowSink for CsvSink<W> {
    fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        self.line.clear();
        push_csv_line(&mut self.line, values.iter().copied());
        self.w.write_all(&self.line)?;
        self.rows += 1;
        Ok(())
    }
}

/// Appends `values` to `line` as one CSV line: each as [`write_exp`] writes it, separated by
/// commas, ended by a newline.
pub fn push_csv_line(line: &mut Vec<u8>, values: impl IntoIterator<Item = f64>) {
    let mut text = [0u8; EXP_MAX_LEN + 1];
    for (k, v) in values.into_iter().enumerate() {
        if k > 0 {
            line.push(b',');
        }
        let len = write_exp(v, &mut text);
        line.extend_from_slice(&text[..len]);
    }
    line.push(b'\n');
}

/// Whether the exact decimal expansion of `v` (finite, nonzero) has at most 18 significant
/// digits — or may have, for the huge values this does not work out. `v = m·2^e`: for `e < 0`
/// its digits are those of `m′·5^k` (`m′` odd, `k` the powers of two left in the denominator),
/// which pass 10¹⁸ once `k > 25`; for an integer, those of `m·2^e` without trailing zeros.
fn short_in_decimal(v: f64) -> bool {
    const LIMIT: u128 = 1_000_000_000_000_000_000;
    let bits = v.to_bits();
    let (field, fraction) = ((bits >> 52) & 0x7ff, bits & ((1 << 52) - 1));
    let (m, e) = if field == 0 {
        (fraction, -1074i64)
    } else {
        (fraction | (1 << 52), field as i64 - 1075)
    };
    let t = m.trailing_zeros() as i64;
    let (m, e) = (m >> t, e + t);
    if e >= 0 {
        if e > 60 {
            return true;
        }
        let mut d = (m as u128) << e;
        while d.is_multiple_of(10) {
            d /= 10;
        }
        d < LIMIT
    } else {
        let k = (-e) as u32;
        k <= 25 && (m as u128) * 5u128.pow(k) < LIMIT
    }
}

/// The longest text [`write_exp`] writes: `-d.` and 16 more digits, `e-324`.
pub const EXP_MAX_LEN: usize = 24;

/// Writes `v` into `out` exactly as `format!("{v:e}")` does — the shortest digits that read back
/// as `v`, laid out `d.ddde±x` (`0e0`, `-1.5e-7`, `NaN`, `inf`) — and returns the length. The
/// digits come from `zmij` (Schubfach; about twice as fast as `ryu` here and many times faster
/// than `core::fmt`), and only their
/// layout is changed here (ties take `core::fmt`'s path, see below); a test checks the two agree
/// on every kind of double.
pub fn write_exp(v: f64, out: &mut [u8; EXP_MAX_LEN + 1]) -> usize {
    if !v.is_finite() {
        let s: &[u8] = if v.is_nan() {
            b"NaN"
        } else if v > 0.0 {
            b"inf"
        } else {
            b"-inf"
        };
        out[..s.len()].copy_from_slice(s);
        return s.len();
    }
    let mut buf = zmij::Buffer::new();
    let text = buf.format_finite(v).as_bytes();
    let mut n = 0;
    let body = match text.split_first() {
        Some((b'-', rest)) => {
            out[0] = b'-';
            n = 1;
            rest
        }
        _ => text,
    };
    // `zmij` writes the shortest digits (so no trailing zeros among them) either as
    // `d.ddde±x` / `de±x` — `{:e}`'s own layout but for the `+` of a positive exponent — or, for
    // moderate exponents, in fixed notation `iii.fff` / `0.000fff`, which is laid out anew.
    // Where the exact value lies halfway between two candidates of 16 or 17 digits that both
    // read back as `v`, `zmij` takes the even one and `core::fmt` (today) the one above — the
    // test pins 2⁻²⁵ = 2.98023223876953125e-8, written 2.9802322387695313e-8 — : only an even
    // last digit can be such a tie, and only a value whose exact decimal expansion is that
    // short; those few take `core::fmt`'s own path.
    let is_tie = |count: usize, last: u8| {
        count >= 16 && (last - b'0').is_multiple_of(2) && short_in_decimal(v)
    };
    // The text, padded with ASCII zeros (neither a point nor an `e`) so that the searches and
    // copies below have fixed lengths.
    let len = body.len();
    let mut t = [b'0'; 32];
    t[..len].copy_from_slice(body);
    if let Some(e) = find_byte(&t, b'e') {
        let count = e - usize::from(e > 1);
        if is_tie(count, t[e - 1]) {
            return write_exp_core_fmt(v, out);
        }
        let (head, exp) = body.split_at(e + 1);
        let exp = exp.strip_prefix(b"+").unwrap_or(exp);
        out[n..n + head.len()].copy_from_slice(head);
        n += head.len();
        out[n..n + exp.len()].copy_from_slice(exp);
        return n + exp.len();
    }
    let point = find_byte(&t, b'.').expect("zmij writes a point in fixed notation");
    // The significant digits, `d[..count]`, and the decimal exponent of the first.
    let mut d = [b'0'; 24];
    let (count, exponent) = if point == 1 && t[0] == b'0' {
        // `0.000fff`
        // Fixed notation has at most five zeros after the point but for 0 (`0.0`).
        let word = u64::from_le_bytes(t[2..10].try_into().expect("8 bytes")) ^ ZEROS;
        let lead = (word.trailing_zeros() / 8) as usize;
        if word == 0 || 2 + lead >= len {
            out[n..n + 3].copy_from_slice(b"0e0");
            return n + 3;
        }
        debug_assert!(lead < 8, "fixed notation only for exponents from −5");
        d.copy_from_slice(&t[2 + lead..26 + lead]);
        (len - 2 - lead, -(lead as i32) - 1)
    } else {
        // `iii.fff`: the digits without the point, then without trailing zeros.
        d.copy_from_slice(&t[..24]);
        d[point..].copy_from_slice(&t[point + 1..25]);
        let mut count = len - 1;
        while d[count - 1] == b'0' {
            count -= 1;
        }
        (count, point as i32 - 1)
    };
    if is_tie(count, d[count - 1]) {
        return write_exp_core_fmt(v, out);
    }
    // `d.ddd` (the copy takes every digit there can be; what lies past `count` is overwritten
    // or not returned), then `e` and the exponent (fixed notation: |e| < 100).
    out[n] = d[0];
    out[n + 1] = b'.';
    out[n + 2..n + 19].copy_from_slice(&d[1..18]);
    n += if count > 1 { count + 1 } else { 1 };
    out[n] = b'e';
    n += 1;
    if exponent < 0 {
        out[n] = b'-';
        n += 1;
    }
    let e = exponent.unsigned_abs();
    debug_assert!(e < 100);
    if e >= 10 {
        out[n] = b'0' + (e / 10) as u8;
        n += 1;
    }
    out[n] = b'0' + (e % 10) as u8;
    n + 1
}

/// Eight ASCII zeros.
const ZEROS: u64 = 0x3030_3030_3030_3030;

/// The first position of `byte` in `t`, eight bytes at a time: `x` has a zero byte where `t`
/// has `byte`, and `(x − 0x01…01) & !x & 0x80…80` has its lowest set bit in the first zero byte
/// of `x` (a borrow can only mark bytes above it).
#[inline(always)]
fn find_byte(t: &[u8; 32], byte: u8) -> Option<usize> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    for (w, chunk) in t.chunks_exact(8).enumerate() {
        let x = u64::from_le_bytes(chunk.try_into().expect("8 bytes")) ^ (ONES * u64::from(byte));
        let z = x.wrapping_sub(ONES) & !x & (ONES << 7);
        if z != 0 {
            return Some(8 * w + (z.trailing_zeros() / 8) as usize);
        }
    }
    None
}

/// `{v:e}` by `core::fmt`, for the ties of [`write_exp`].
#[cold]
fn write_exp_core_fmt(v: f64, out: &mut [u8; EXP_MAX_LEN + 1]) -> usize {
    use std::io::Write as _;
    let mut cursor = std::io::Cursor::new(&mut out[..]);
    write!(cursor, "{v:e}").expect("a double fits the buffer");
    cursor.position() as usize
}

/// Values reserved up front by an in-memory recorder at most (128 MiB); a longer series grows
/// as it is recorded, so an absurd duration fails as it runs, not with one huge allocation.
const MAX_RESERVED_VALUES: usize = 1 << 24;

/// Records a row every `every` steps into a [`RowSink`]; [`TimeSeriesRecorder`] keeps them in
/// memory.
#[derive(Debug, Clone)]
pub struct Recorder<S> {
    every: u64,
    stress: StressMap,
    columns: Vec<String>,
    row: Vec<f64>,
    sink: S,
    top_theta: Option<usize>,
    bit_u: usize,
    bit_theta: usize,
    bit_lateral: Option<(usize, usize)>,
    /// The top drive is the PI speed controller of docs/model.md §18.
    controlled: bool,
}

/// Records the time series in memory.
pub type TimeSeriesRecorder = Recorder<TimeSeries>;

/// The column names of `model`'s time series: [`FIXED_CHANNELS`], then one stress per element.
pub fn series_columns(model: &Model) -> Vec<String> {
    let mut columns: Vec<String> = FIXED_CHANNELS.iter().map(|s| s.to_string()).collect();
    for k in 0..model.mesh.elements.len() {
        columns.push(format!("stress_e{}_pa", k + 1));
    }
    columns
}

impl Recorder<TimeSeries> {
    /// A recorder for `model` writing one row every `every` steps of a run of `n_steps` steps.
    pub fn new(model: &Model, every: u64, n_steps: u64) -> Self {
        let columns = series_columns(model);
        let rows = (n_steps / every.max(1)).saturating_add(1);
        let reserve = usize::try_from(rows)
            .unwrap_or(usize::MAX)
            .saturating_mul(columns.len())
            .min(MAX_RESERVED_VALUES);
        let series = TimeSeries {
            columns: columns.clone(),
            data: Vec::with_capacity(reserve),
        };
        Self::with_sink(model, every, series)
    }

    /// The recorded series.
    pub fn finish(self) -> TimeSeries {
        self.sink
    }

    /// The recorded series so far.
    pub fn series(&self) -> &TimeSeries {
        &self.sink
    }
}

impl<S: RowSink> Recorder<S> {
    /// A recorder for `model` sending one row every `every` steps to `sink`.
    pub fn with_sink(model: &Model, every: u64, sink: S) -> Self {
        let columns = series_columns(model);
        Self {
            every: every.max(1),
            stress: StressMap::new(&model.mesh),
            row: vec![0.0; columns.len()],
            columns,
            sink,
            top_theta: model.dofs.top_theta,
            bit_u: model.dofs.bit_u,
            bit_theta: model.dofs.bit_theta,
            bit_lateral: model.dofs.bit_lateral,
            controlled: model.top_drive.speed_control.is_some(),
        }
    }

    /// Column names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// The sink.
    pub fn into_sink(self) -> S {
        self.sink
    }

    /// Records the step if it is an output step. `torque_constant` is the DC motor's `K_m n`
    /// (docs/model.md §9). With the PI speed controller of §18 the torque is the force
    /// evaluation's, and `motor_current_a` holds the current a motor of that constant would draw
    /// for it, `T / (K_m n)`.
    #[inline]
    pub fn observe(&mut self, v: &StepView<'_>, torque_constant: f64) -> std::io::Result<()> {
        if !v.step.is_multiple_of(self.every) {
            return Ok(());
        }
        let (current, torque) = if self.controlled {
            (
                v.forces.motor_torque / torque_constant,
                v.forces.motor_torque,
            )
        } else {
            (v.current, torque_constant * v.current)
        };
        let (bv, bw) = self
            .bit_lateral
            .map_or((0.0, 0.0), |(a, b)| (v.q[a], v.q[b]));
        let fixed = [
            v.time,
            v.q_dot[self.bit_theta],
            self.top_theta.map_or(0.0, |t| v.q_dot[t]),
            v.q[self.bit_u],
            v.q_dot[self.bit_u],
            bv,
            bw,
            v.forces.wob,
            v.forces.tob,
            current,
            torque,
        ];
        let n = fixed.len();
        self.row[..n].copy_from_slice(&fixed);
        let theta = |dof: Option<usize>| dof.map_or(0.0, |i| v.q[i]);
        for (slot, &(a, b, c)) in self.row[n..].iter_mut().zip(&self.stress.terms) {
            *slot = c * (theta(b) - theta(a));
        }
        self.sink.row(&self.row)
    }
}

#[cfg(test)]
mod write_exp_tests {
    use super::*;

    fn check(v: f64) {
        let mut out = [0u8; EXP_MAX_LEN + 1];
        let n = write_exp(v, &mut out);
        let ours = std::str::from_utf8(&out[..n]).expect("ASCII");
        assert_eq!(ours, format!("{v:e}"), "bits {:#018x}", v.to_bits());
    }

    #[test]
    fn writes_what_the_standard_exponent_format_writes() {
        // The reference is `core::fmt`'s `{:e}`, an independent implementation (Grisu with
        // Dragon4 fallback). Special values, both zeros, the extremes, subnormals, powers of
        // two and of ten and their neighbours, integers, then random bit patterns and random
        // values of the magnitudes a run writes.
        for v in [
            0.0,
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            5e-324,
            -5e-324,
            1.0,
            -1.0,
            0.1,
            0.3,
            2.0 / 3.0,
            1e16,
            1e15,
            123456789012345680.0,
            9.416607085429208e-5,
            1.4999999999999996e1,
        ] {
            check(v);
        }
        // A tie, pinned: if `core::fmt` ever rounds ties to even, this says so here.
        let mut out = [0u8; EXP_MAX_LEN + 1];
        let n = write_exp(2f64.powi(-25), &mut out);
        assert_eq!(&out[..n], b"2.9802322387695313e-8");
        for e in -330..310 {
            let p = 10f64.powi(e);
            for v in [
                p,
                p * 1.5,
                p * 9.999999999999999,
                f64::from_bits(p.to_bits() + 1),
            ] {
                check(v);
                check(-v);
            }
        }
        for e in -1074..1024 {
            check(2f64.powi(e));
        }
        for i in 0..10_000 {
            check(i as f64);
            check(-(i as f64) * 0.25);
        }
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..300_000 {
            check(f64::from_bits(next()));
            let u = (next() >> 11) as f64 / (1u64 << 53) as f64;
            let e = (next() % 40) as i32 - 20;
            check((u - 0.5) * 10f64.powi(e));
        }
    }

    #[test]
    fn a_row_is_its_values_joined_by_commas() {
        let mut sink = CsvSink::new(Vec::new(), &["a".into(), "b".into(), "c".into()]).unwrap();
        sink.row(&[0.0, -1.5e-7, 15.0]).unwrap();
        sink.row(&[f64::NAN, 2.0, f64::NEG_INFINITY]).unwrap();
        let text = String::from_utf8(sink.finish().unwrap()).unwrap();
        assert_eq!(text, "a,b,c\n0e0,-1.5e-7,1.5e1\nNaN,2e0,-inf\n");
    }
}
