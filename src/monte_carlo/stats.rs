//! Streaming ensemble statistics (MODEL.md §14): at every output time and for every channel, the
//! sample mean and the sample standard deviation (divisor N − 1), with standard errors `σ/√N` for
//! the mean and `σ/√(2(N − 1))` for the standard deviation.
//!
//! Samples are added one whole path at a time with Welford's update, always in sample order (the
//! engine guarantees it), so the floating-point result is the same for any number of threads.
//! Memory is `rows × channels` running means and sums of squared deviations, independent of the
//! number of samples.

/// Running mean and sum of squared deviations per (output row, channel).
#[derive(Debug, Clone, PartialEq)]
pub struct EnsembleStats {
    rows: usize,
    channels: usize,
    count: u64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

/// One (row, channel) cell of the statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellStats {
    /// Sample mean.
    pub mean: f64,
    /// Sample standard deviation (divisor N − 1; NaN for N < 2).
    pub std: f64,
    /// Standard error of the mean `σ/√N`.
    pub se_mean: f64,
    /// Standard error of the standard deviation `σ/√(2(N − 1))`.
    pub se_std: f64,
}

impl EnsembleStats {
    /// Empty statistics for paths of `rows` output times × `channels` channels (row-major).
    pub fn new(rows: usize, channels: usize) -> Self {
        Self {
            rows,
            channels,
            count: 0,
            mean: vec![0.0; rows * channels],
            m2: vec![0.0; rows * channels],
        }
    }

    /// Output rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Channels.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Samples added so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Adds one sample path (row-major `rows × channels`), Welford's update.
    pub fn push_path(&mut self, path: &[f64]) {
        assert_eq!(
            path.len(),
            self.mean.len(),
            "a sample path must have rows × channels values"
        );
        self.count += 1;
        let n = self.count as f64;
        for ((m, s), &x) in self.mean.iter_mut().zip(self.m2.iter_mut()).zip(path) {
            let delta = x - *m;
            *m += delta / n;
            *s += delta * (x - *m);
        }
    }

    /// Sample variance (divisor N − 1) at `row`, `channel`; NaN for fewer than two samples.
    pub fn variance(&self, row: usize, channel: usize) -> f64 {
        if self.count < 2 {
            return f64::NAN;
        }
        // Rounding can leave a tiny negative sum for identical samples.
        (self.m2[row * self.channels + channel] / (self.count - 1) as f64).max(0.0)
    }

    /// Mean, standard deviation and their standard errors at `row`, `channel`.
    pub fn cell(&self, row: usize, channel: usize) -> CellStats {
        let n = self.count as f64;
        let std = self.variance(row, channel).sqrt();
        CellStats {
            mean: self.mean[row * self.channels + channel],
            std,
            se_mean: std / n.sqrt(),
            se_std: std / (2.0 * (n - 1.0)).sqrt(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_two_pass_formulas() {
        // Three samples of a 2-row × 2-channel path.
        let paths = [
            [1.0, 10.0, 2.0, -1.0],
            [2.0, 12.0, 2.0, 1.0],
            [4.0, 11.0, 2.0, 3.0],
        ];
        let mut st = EnsembleStats::new(2, 2);
        for p in &paths {
            st.push_path(p);
        }
        assert_eq!(st.count(), 3);
        let c = st.cell(0, 0);
        // mean 7/3; deviations −4/3, −1/3, 5/3 → Σ = 42/9; var = 21/9.
        assert!((c.mean - 7.0 / 3.0).abs() < 1e-15);
        assert!((c.std - (21.0f64 / 9.0).sqrt()).abs() < 1e-15);
        assert!((c.se_mean - c.std / 3f64.sqrt()).abs() < 1e-15);
        assert!((c.se_std - c.std / 2.0).abs() < 1e-15);
        assert_eq!(st.cell(1, 0).std, 0.0);
        assert!((st.cell(1, 1).std - 2.0).abs() < 1e-15);
        assert!((st.cell(0, 1).mean - 11.0).abs() < 1e-15);
    }

    #[test]
    fn stays_accurate_with_a_large_offset() {
        // Welford keeps the variance of values around 1e9 to the rounding of the running mean
        // (ulp(1e9) ≈ 1.2e-7 against deviations of a few units); the textbook Σx² − N x̄² would
        // cancel 1e21 against 1e21 and keep nothing.
        let mut st = EnsembleStats::new(1, 1);
        for k in 0..1000 {
            st.push_path(&[1e9 + (k % 10) as f64]);
        }
        let var_exact = {
            let xs: Vec<f64> = (0..1000).map(|k| (k % 10) as f64).collect();
            let m = xs.iter().sum::<f64>() / 1000.0;
            xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 999.0
        };
        assert!((st.variance(0, 0) / var_exact - 1.0).abs() < 1e-6);
    }
}
