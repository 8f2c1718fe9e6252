//! The reporting half of `contextslam bench slam` (paper §5.1, issue 3): one row per run in
//! `runs.csv`, the per-world statistics and paired Wilcoxon signed-rank tests in
//! `summary.json`, a box plot like the paper's Figure 6 as SVG, and a Markdown table.
//!
//! Conventions, stated once and also written into `summary.json`:
//!
//! - **Failed runs.** A run whose `rmse_m` is not finite (NaN from a failed run, or ±∞) is
//!   counted as failed, reported, and left out of every statistic; it never enters a mean. A
//!   pair in which either run failed is counted and left out of the Wilcoxon test.
//! - **Quantiles** are Hyndman & Fan's type 7 (linear interpolation between order statistics,
//!   the default of R and NumPy): for sorted `x[0..n]` and probability `p`, `h = (n − 1)·p`
//!   and `Q(p) = x[⌊h⌋] + (h − ⌊h⌋)·(x[⌊h⌋ + 1] − x[⌊h⌋])`.
//! - **Pairing.** A contextSLAM run and a laser-only run are a pair when they share world,
//!   path, σ_r², σ_θ² and repeat. A run with no partner (or one more run of the same key than
//!   its partner has) is listed in the summary, never silently dropped.
//! - **Wilcoxon signed-rank test** on the differences `d = contextSLAM − laser-only`: zero
//!   differences are dropped (Wilcoxon's original convention, not Pratt's), tied |d| get the
//!   average of their ranks. See [`wilcoxon_signed_rank`] for the statistic, the normal
//!   approximation and the exact distribution, and which p-value is used.

use std::cmp::Ordering;
use std::collections::BTreeMap;
use std::fmt::{self, Write as _};
use std::io;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::atomic_file::{OutputError, write_atomic};

/// The header of `runs.csv`, in column order.
pub const RUNS_CSV_HEADER: &str = "world,path,sigma_r2,sigma_theta2,repeat,seed,method,rmse_m,path_length_m,collisions,wall_seconds";

/// The columns of `runs.csv`.
const COLUMNS: [&str; 11] = [
    "world",
    "path",
    "sigma_r2",
    "sigma_theta2",
    "repeat",
    "seed",
    "method",
    "rmse_m",
    "path_length_m",
    "collisions",
    "wall_seconds",
];

/// For at most this many non-zero differences the exact p-value is computed and used;
/// above it the normal approximation is used.
pub const EXACT_MAX_N: usize = 25;

/// The quantile definition, as written into `summary.json`.
pub const QUANTILE_DEFINITION: &str = "Hyndman-Fan type 7: linear interpolation between order statistics, h = (n-1)p (R and NumPy default)";

/// The zero-difference convention, as written into `summary.json`.
pub const ZERO_DIFFERENCE_CONVENTION: &str = "zero differences are dropped before ranking (Wilcoxon's convention); tied |d| get average ranks";

/// Which p-value is used, as written into `summary.json`.
pub const P_VALUE_RULE: &str = "exact (enumerated distribution of W+ given the observed ties) when n <= 25 non-zero differences, otherwise the normal approximation with tie-corrected variance and continuity correction";

/// The SLAM method of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Method {
    /// The particle filter with text landmarks.
    #[serde(rename = "contextslam")]
    ContextSlam,
    /// The same filter without text.
    #[serde(rename = "laser_only")]
    LaserOnly,
}

impl Method {
    /// The name used in `runs.csv` and `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::ContextSlam => "contextslam",
            Method::LaserOnly => "laser_only",
        }
    }

    /// The name used in figures and tables.
    pub fn label(self) -> &'static str {
        match self {
            Method::ContextSlam => "contextSLAM",
            Method::LaserOnly => "laser-only",
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "contextslam" => Ok(Method::ContextSlam),
            "laser_only" => Ok(Method::LaserOnly),
            other => Err(format!(
                "unknown method `{other}` (expected `contextslam` or `laser_only`)"
            )),
        }
    }
}

/// One run of the §5.1 experiment: one row of `runs.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRow {
    pub world: String,
    pub path: u32,
    pub sigma_r2: f32,
    pub sigma_theta2: f32,
    pub repeat: u32,
    pub seed: u64,
    pub method: Method,
    /// RMSE of Eq. (21); not finite when the run failed.
    pub rmse_m: f64,
    pub path_length_m: f64,
    pub collisions: u64,
    pub wall_seconds: f64,
}

impl RunRow {
    /// The key that pairs this run with the other method's run.
    pub fn key(&self) -> RunKey {
        RunKey {
            world: self.world.clone(),
            path: self.path,
            sigma_r2: self.sigma_r2,
            sigma_theta2: self.sigma_theta2,
            repeat: self.repeat,
        }
    }
}

/// What pairs a contextSLAM run with a laser-only run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunKey {
    pub world: String,
    pub path: u32,
    pub sigma_r2: f32,
    pub sigma_theta2: f32,
    pub repeat: u32,
}

impl Eq for RunKey {}

impl Ord for RunKey {
    fn cmp(&self, other: &Self) -> Ordering {
        self.world
            .cmp(&other.world)
            .then(self.path.cmp(&other.path))
            .then(self.sigma_r2.total_cmp(&other.sigma_r2))
            .then(self.sigma_theta2.total_cmp(&other.sigma_theta2))
            .then(self.repeat.cmp(&other.repeat))
    }
}

impl PartialOrd for RunKey {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Writing an output file failed; nothing was written.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// Reading `runs.csv` failed.
    #[error("cannot read `{}`: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// The header of `runs.csv` lacks a column or repeats one.
    #[error("`{}` line 1: bad header: {message}", path.display())]
    Header { path: PathBuf, message: String },
    /// A row of `runs.csv` is malformed.
    #[error("`{}` line {line}, field `{field}`: {message}", path.display())]
    Field {
        path: PathBuf,
        line: usize,
        field: String,
        message: String,
    },
    /// A row has the wrong number of fields.
    #[error("`{}` line {line}: expected {expected} fields, found {found}", path.display())]
    FieldCount {
        path: PathBuf,
        line: usize,
        expected: usize,
        found: usize,
    },
    /// A world name cannot be written to a CSV field without quoting.
    #[error(
        "world name {world:?} cannot be written to runs.csv: it must not contain a comma, a quote or a line break"
    )]
    WorldName { world: String },
    /// Serialising the summary failed.
    #[error("cannot serialise the summary: {0}")]
    Json(#[from] serde_json::Error),
}

/// Errors of the statistics functions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    #[error("paired samples have different lengths: {0} and {1}")]
    LengthMismatch(usize, usize),
    #[error("sample value {index} is not finite: {value}")]
    NotFinite { index: usize, value: f64 },
}

// ---------------------------------------------------------------------------------------------
// runs.csv

/// Writes `rows` to `path` as `runs.csv` (header [`RUNS_CSV_HEADER`]), atomically.
///
/// Numbers are written in Rust's shortest round-trip form, so [`read_runs_csv`] gives the same
/// values back; a failed run's RMSE is written as `NaN`.
pub fn write_runs_csv(path: &Path, rows: &[RunRow]) -> Result<(), ReportError> {
    let mut text = String::with_capacity(64 * (rows.len() + 1));
    text.push_str(RUNS_CSV_HEADER);
    text.push('\n');
    for row in rows {
        if row.world.is_empty() || row.world.contains([',', '"', '\n', '\r']) {
            return Err(ReportError::WorldName {
                world: row.world.clone(),
            });
        }
        // Writing to a String cannot fail.
        let _ = writeln!(
            text,
            "{},{},{},{},{},{},{},{},{},{},{}",
            row.world,
            row.path,
            row.sigma_r2,
            row.sigma_theta2,
            row.repeat,
            row.seed,
            row.method,
            row.rmse_m,
            row.path_length_m,
            row.collisions,
            row.wall_seconds
        );
    }
    write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// Reads a `runs.csv`. Columns are found by their header names, so extra columns and a
/// different order are accepted; every column of [`RUNS_CSV_HEADER`] must be present. Blank
/// lines are skipped. Errors name the file, the line (1-based) and the field.
pub fn read_runs_csv(path: &Path) -> Result<Vec<RunRow>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_runs_csv(path, &text)
}

fn parse_runs_csv(path: &Path, text: &str) -> Result<Vec<RunRow>, ReportError> {
    let mut lines = text.lines().enumerate();
    let header_error = |message: String| ReportError::Header {
        path: path.to_path_buf(),
        message,
    };
    let header = match lines.next() {
        Some((_, h)) => h.trim_start_matches('\u{feff}'),
        None => return Err(header_error("the file is empty".into())),
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut index = [0usize; COLUMNS.len()];
    for (slot, column) in index.iter_mut().zip(COLUMNS) {
        let mut found = names.iter().enumerate().filter(|(_, n)| **n == column);
        *slot = match (found.next(), found.next()) {
            (Some((i, _)), None) => i,
            (None, _) => return Err(header_error(format!("missing column `{column}`"))),
            (Some(_), Some(_)) => return Err(header_error(format!("column `{column}` twice"))),
        };
    }

    let mut rows = Vec::new();
    for (i, line) in lines {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(ReportError::FieldCount {
                path: path.to_path_buf(),
                line: line_no,
                expected: names.len(),
                found: fields.len(),
            });
        }
        let get = |c: usize| fields[index[c]];
        let bad = |c: usize, message: String| ReportError::Field {
            path: path.to_path_buf(),
            line: line_no,
            field: COLUMNS[c].to_string(),
            message,
        };
        fn num<T: FromStr>(
            c: usize,
            s: &str,
            bad: &dyn Fn(usize, String) -> ReportError,
        ) -> Result<T, ReportError>
        where
            T::Err: fmt::Display,
        {
            s.parse::<T>()
                .map_err(|e| bad(c, format!("cannot parse `{s}`: {e}")))
        }
        let world = get(0);
        if world.is_empty() {
            return Err(bad(0, "empty world name".into()));
        }
        let sigma_r2: f32 = num(2, get(2), &bad)?;
        let sigma_theta2: f32 = num(3, get(3), &bad)?;
        for (c, v) in [(2, sigma_r2), (3, sigma_theta2)] {
            if !v.is_finite() || v < 0.0 {
                return Err(bad(
                    c,
                    format!("a variance must be finite and >= 0, not {v}"),
                ));
            }
        }
        rows.push(RunRow {
            world: world.to_string(),
            path: num(1, get(1), &bad)?,
            sigma_r2,
            sigma_theta2,
            repeat: num(4, get(4), &bad)?,
            seed: num(5, get(5), &bad)?,
            method: get(6).parse().map_err(|e| bad(6, e))?,
            rmse_m: num(7, get(7), &bad)?,
            path_length_m: num(8, get(8), &bad)?,
            collisions: num(9, get(9), &bad)?,
            wall_seconds: num(10, get(10), &bad)?,
        });
    }
    Ok(rows)
}

// ---------------------------------------------------------------------------------------------
// Descriptive statistics

/// The distribution of a sample of finite values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    pub n: usize,
    pub mean: f64,
    pub median: f64,
    /// First quartile (type 7).
    pub q1: f64,
    /// Third quartile (type 7).
    pub q3: f64,
    pub min: f64,
    pub max: f64,
}

impl Distribution {
    /// The distribution of `values`; `None` when it is empty or a value is not finite.
    pub fn of(values: &[f64]) -> Option<Distribution> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        Some(Distribution {
            n,
            mean: sorted.iter().sum::<f64>() / n as f64,
            median: quantile_sorted(&sorted, 0.5),
            q1: quantile_sorted(&sorted, 0.25),
            q3: quantile_sorted(&sorted, 0.75),
            min: sorted[0],
            max: sorted[n - 1],
        })
    }
}

/// The type-7 quantile of an ascending, non-empty, finite sample (see the module docs).
/// Returns NaN for an empty sample.
pub fn quantile_sorted(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

// ---------------------------------------------------------------------------------------------
// Wilcoxon signed-rank test

/// Which p-value [`WilcoxonResult::p_two_sided`] and friends are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PMethod {
    Exact,
    Normal,
}

/// The result of [`wilcoxon_signed_rank`].
///
/// "less" is the alternative that the first sample tends to be smaller than the second
/// (differences `x − y` tend to be negative, so W+ is small); "greater" the opposite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WilcoxonResult {
    /// Pairs given.
    pub n_pairs: usize,
    /// Pairs with a zero difference, dropped.
    pub n_zero: usize,
    /// Non-zero differences ranked.
    pub n: usize,
    /// Sum of the ranks of the positive differences.
    pub w_plus: f64,
    /// Sum of the ranks of the negative differences.
    pub w_minus: f64,
    /// `min(W+, W−)`, the usual two-sided statistic (what SciPy reports as the statistic; the
    /// paper's "Z = 3150.0" is this kind of rank sum, not a standard normal deviate).
    pub statistic: f64,
    /// `n(n+1)/4`, the mean of W+ under the null hypothesis.
    pub mean_w: f64,
    /// `n(n+1)(2n+1)/24 − Σ(t³−t)/48` over groups of `t` tied |d|.
    pub variance_w: f64,
    /// `Σ(t³−t)/48`, the tie correction subtracted from the variance.
    pub tie_correction: f64,
    /// `(W+ − mean ∓ 0.5)/σ` with the continuity correction towards the mean (0 when
    /// `|W+ − mean| ≤ 0.5` or n = 0). Positive when the first sample tends to be larger.
    pub z: f64,
    pub p_two_sided_normal: f64,
    pub p_less_normal: f64,
    pub p_greater_normal: f64,
    /// Exact p-values, computed when `n ≤ EXACT_MAX_N`.
    pub p_two_sided_exact: Option<f64>,
    pub p_less_exact: Option<f64>,
    pub p_greater_exact: Option<f64>,
    /// The p-values used: exact when available, otherwise normal.
    pub p_method: PMethod,
    pub p_two_sided: f64,
    pub p_less: f64,
    pub p_greater: f64,
}

/// Wilcoxon signed-rank test of paired samples `x[i]`, `y[i]` on the differences `x − y`.
///
/// - Zero differences are dropped (Wilcoxon's convention), the remaining `n` are ranked by
///   `|d|`, ties getting the average rank.
/// - Normal approximation: mean `n(n+1)/4`, variance `n(n+1)(2n+1)/24 − Σ(t³−t)/48`, a
///   continuity correction of 0.5 towards the mean; two-sided `p = erfc(|Z|/√2)`, one-sided
///   `p_less = Φ((W+ − mean + 0.5)/σ)`, `p_greater = 1 − Φ((W+ − mean − 0.5)/σ)`.
/// - Exact (for `n ≤ EXACT_MAX_N`): under the null hypothesis each of the `2ⁿ` sign
///   assignments of the observed ranks is equally likely. Ranks are doubled to integers (an
///   average rank is a multiple of ½) and the distribution of doubled W+ is counted by dynamic
///   programming, which handles ties exactly. `p_less = P(W+ ≤ w)`, `p_greater = P(W+ ≥ w)`,
///   two-sided `p = min(1, 2·min(p_less, p_greater))`.
/// - With `n = 0` (no pairs, or all differences zero) there is no evidence: Z = 0 and every
///   p-value is 1.
pub fn wilcoxon_signed_rank(x: &[f64], y: &[f64]) -> Result<WilcoxonResult, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::LengthMismatch(x.len(), y.len()));
    }
    let differences: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
    for (index, (&a, &b)) in x.iter().zip(y).enumerate() {
        for value in [a, b] {
            if !value.is_finite() {
                return Err(StatsError::NotFinite { index, value });
            }
        }
    }
    wilcoxon_signed_rank_differences(&differences)
}

/// [`wilcoxon_signed_rank`] given the differences `d = x − y` directly.
pub fn wilcoxon_signed_rank_differences(d: &[f64]) -> Result<WilcoxonResult, StatsError> {
    if let Some((index, &value)) = d.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(StatsError::NotFinite { index, value });
    }
    let mut nonzero: Vec<f64> = d.iter().copied().filter(|&v| v != 0.0).collect();
    let n_zero = d.len() - nonzero.len();
    let n = nonzero.len();
    nonzero.sort_by(|a, b| a.abs().total_cmp(&b.abs()));

    // Doubled ranks: a tie group occupying ranks i+1..=j gets the average (i+1+j)/2, doubled
    // i+1+j, an integer.
    let mut doubled = vec![0u64; n];
    let mut tie_sum = 0.0; // Σ(t³ − t)
    let mut i = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && nonzero[j].abs() == nonzero[i].abs() {
            j += 1;
        }
        let r = (i + 1 + j) as u64;
        doubled[i..j].fill(r);
        let t = (j - i) as f64;
        tie_sum += t * t * t - t;
        i = j;
    }
    let w_plus_2: u64 = nonzero
        .iter()
        .zip(&doubled)
        .filter(|(v, _)| **v > 0.0)
        .map(|(_, r)| r)
        .sum();
    let total_2 = (n * (n + 1)) as u64;
    let w_plus = w_plus_2 as f64 / 2.0;
    let w_minus = (total_2 - w_plus_2) as f64 / 2.0;

    let nf = n as f64;
    let mean_w = nf * (nf + 1.0) / 4.0;
    let tie_correction = tie_sum / 48.0;
    let variance_w = nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0 - tie_correction;

    let (z, p_two_sided_normal, p_less_normal, p_greater_normal) = if n == 0 {
        (0.0, 1.0, 1.0, 1.0)
    } else {
        let sigma = variance_w.sqrt();
        let dev = w_plus - mean_w;
        let z = dev.signum() * (dev.abs() - 0.5).max(0.0) / sigma;
        let z = if z == 0.0 { 0.0 } else { z }; // no −0
        let p_two = erfc(z.abs() / std::f64::consts::SQRT_2).min(1.0);
        let p_less = normal_cdf((dev + 0.5) / sigma);
        let p_greater = normal_cdf(-(dev - 0.5) / sigma);
        (z, p_two, p_less, p_greater)
    };

    let exact = (n <= EXACT_MAX_N).then(|| {
        let counts = signed_rank_distribution(&doubled);
        let all: f64 = counts.iter().sum();
        let w = w_plus_2 as usize;
        let p_less = counts[..=w].iter().sum::<f64>() / all;
        let p_greater = counts[w..].iter().sum::<f64>() / all;
        let p_two = (2.0 * p_less.min(p_greater)).min(1.0);
        (p_two, p_less, p_greater)
    });

    let (p_method, p_two_sided, p_less, p_greater) = match exact {
        Some((t, l, g)) => (PMethod::Exact, t, l, g),
        None => (
            PMethod::Normal,
            p_two_sided_normal,
            p_less_normal,
            p_greater_normal,
        ),
    };
    Ok(WilcoxonResult {
        n_pairs: d.len(),
        n_zero,
        n,
        w_plus,
        w_minus,
        statistic: w_plus.min(w_minus),
        mean_w,
        variance_w,
        tie_correction,
        z,
        p_two_sided_normal,
        p_less_normal,
        p_greater_normal,
        p_two_sided_exact: exact.map(|e| e.0),
        p_less_exact: exact.map(|e| e.1),
        p_greater_exact: exact.map(|e| e.2),
        p_method,
        p_two_sided,
        p_less,
        p_greater,
    })
}

/// `counts[s]` = number of subsets of `doubled_ranks` whose sum is `s` (the null distribution
/// of doubled W+, times 2ⁿ). Counts are exact in f64 up to 2⁵³ subsets.
fn signed_rank_distribution(doubled_ranks: &[u64]) -> Vec<f64> {
    let total: usize = doubled_ranks.iter().map(|&r| r as usize).sum();
    let mut counts = vec![0.0f64; total + 1];
    counts[0] = 1.0;
    let mut reach = 0usize;
    for &r in doubled_ranks {
        let r = r as usize;
        for s in (0..=reach).rev() {
            let c = counts[s];
            if c != 0.0 {
                counts[s + r] += c;
            }
        }
        reach += r;
    }
    counts
}

/// The standard normal distribution function Φ(x) = erfc(−x/√2)/2.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// The complementary error function, relative error below 1e-13 over the real line (tested
/// against reference values).
///
/// For `0 ≤ x < 2`: `erfc = 1 − erf`, with the series of positive terms
/// `erf(x) = (2/√π)·e^{−x²}·Σ_k 2^k x^{2k+1}/(1·3·…·(2k+1))`, which has no cancellation; the
/// subtraction loses at most a factor 1/erfc(2) ≈ 214 of the double precision. For `x ≥ 2`:
/// the continued fraction `erfc(x) = e^{−x²}/√π · 1/(x + ½/(x + 1/(x + (3/2)/(x + …))))`,
/// evaluated with the modified Lentz method. For `x < 0`: `erfc(x) = 2 − erfc(−x)`.
pub fn erfc(x: f64) -> f64 {
    const FRAC_2_SQRT_PI: f64 = std::f64::consts::FRAC_2_SQRT_PI;
    if x.is_nan() {
        return f64::NAN;
    }
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.0 {
        let x2 = x * x;
        let mut term = x;
        let mut sum = x;
        let mut k = 0.0;
        while term > 1e-17 * sum {
            k += 1.0;
            term *= 2.0 * x2 / (2.0 * k + 1.0);
            sum += term;
        }
        return 1.0 - FRAC_2_SQRT_PI * (-x2).exp() * sum;
    }
    if x > 27.3 {
        return 0.0; // below the smallest subnormal
    }
    const TINY: f64 = 1e-300;
    let mut f = x;
    let mut c = x;
    let mut d = 0.0;
    for k in 1..10_000 {
        let a = k as f64 / 2.0;
        d = x + a * d;
        if d.abs() < TINY {
            d = TINY;
        }
        d = 1.0 / d;
        c = x + a / c;
        if c.abs() < TINY {
            c = TINY;
        }
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    (-x * x).exp() / (std::f64::consts::PI.sqrt() * f)
}

// ---------------------------------------------------------------------------------------------
// Summary

/// The RMSE statistics of one method on one world (or on all worlds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodStats {
    pub method: Method,
    /// Runs, failed ones included.
    pub runs: usize,
    /// Runs whose RMSE is not finite; not in `rmse`.
    pub failed_runs: usize,
    /// The distribution of the finite RMSEs (m); `None` when there are none.
    pub rmse: Option<Distribution>,
    /// Sum of the runs' wall-clock seconds.
    pub total_wall_seconds: f64,
    /// Sum of the runs' collisions.
    pub total_collisions: u64,
}

/// Why a run is not in a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnpairedReason {
    /// No run of the other method has this key.
    MissingPartner,
    /// More runs of this method have this key than of the other method.
    Duplicate,
}

/// A run that is not in any pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnpairedRun {
    pub key: RunKey,
    pub method: Method,
    pub seed: u64,
    pub reason: UnpairedReason,
}

/// contextSLAM against laser-only over paired runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Pairs of runs (same world, path, σ_r², σ_θ², repeat).
    pub pairs: usize,
    /// Pairs in which a run failed; not in the test.
    pub pairs_with_failed_run: usize,
    /// Runs without a partner.
    pub unpaired: Vec<UnpairedRun>,
    /// Median RMSE of contextSLAM / median RMSE of laser-only, over each method's finite runs
    /// (`None` when either is missing or the laser-only median is 0).
    pub median_ratio: Option<f64>,
    /// The same for the means.
    pub mean_ratio: Option<f64>,
    /// Whether contextSLAM's median RMSE is larger than laser-only's.
    pub contextslam_median_worse: Option<bool>,
    /// The signed-rank test on `d = contextSLAM − laser-only` over the pairs without a failed
    /// run; `p_less` is the one-sided alternative contextSLAM < laser-only.
    pub wilcoxon: WilcoxonResult,
}

/// The statistics of one world, or of all worlds together.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldSummary {
    /// The world's name; `all` for all worlds together.
    pub world: String,
    pub contextslam: MethodStats,
    pub laser_only: MethodStats,
    pub comparison: Comparison,
}

/// What `summary.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub quantile_definition: String,
    pub zero_difference_convention: String,
    pub p_value_rule: String,
    /// Per world, in the order of first appearance in the runs.
    pub worlds: Vec<WorldSummary>,
    /// All worlds together (`world` = `all`); the test pools every pair.
    pub all_worlds: WorldSummary,
    /// Worlds on which contextSLAM's median RMSE is worse than laser-only's.
    pub contextslam_median_worse_on: Vec<String>,
    pub contextslam_median_worse_on_any_world: bool,
    /// Runs whose RMSE is not finite, over all worlds and methods.
    pub failed_runs: usize,
}

/// The statistics of `rows` (see the module docs for the conventions).
pub fn summarize(rows: &[RunRow]) -> Summary {
    let mut world_names: Vec<&str> = Vec::new();
    for row in rows {
        if !world_names.contains(&row.world.as_str()) {
            world_names.push(&row.world);
        }
    }
    let worlds: Vec<WorldSummary> = world_names
        .iter()
        .map(|&name| {
            let subset: Vec<&RunRow> = rows.iter().filter(|r| r.world == name).collect();
            summarize_group(name, &subset)
        })
        .collect();
    let all: Vec<&RunRow> = rows.iter().collect();
    let all_worlds = summarize_group("all", &all);
    let contextslam_median_worse_on: Vec<String> = worlds
        .iter()
        .filter(|w| w.comparison.contextslam_median_worse == Some(true))
        .map(|w| w.world.clone())
        .collect();
    Summary {
        quantile_definition: QUANTILE_DEFINITION.into(),
        zero_difference_convention: ZERO_DIFFERENCE_CONVENTION.into(),
        p_value_rule: P_VALUE_RULE.into(),
        contextslam_median_worse_on_any_world: !contextslam_median_worse_on.is_empty(),
        contextslam_median_worse_on,
        failed_runs: rows.iter().filter(|r| !r.rmse_m.is_finite()).count(),
        worlds,
        all_worlds,
    }
}

fn method_stats(method: Method, rows: &[&RunRow]) -> MethodStats {
    let mine: Vec<&&RunRow> = rows.iter().filter(|r| r.method == method).collect();
    let finite: Vec<f64> = mine
        .iter()
        .map(|r| r.rmse_m)
        .filter(|v| v.is_finite())
        .collect();
    MethodStats {
        method,
        runs: mine.len(),
        failed_runs: mine.len() - finite.len(),
        rmse: Distribution::of(&finite),
        total_wall_seconds: mine.iter().map(|r| r.wall_seconds).sum(),
        total_collisions: mine.iter().map(|r| r.collisions).sum(),
    }
}

fn ratio(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) if b != 0.0 => Some(a / b),
        _ => None,
    }
}

fn summarize_group(name: &str, rows: &[&RunRow]) -> WorldSummary {
    let contextslam = method_stats(Method::ContextSlam, rows);
    let laser_only = method_stats(Method::LaserOnly, rows);

    let mut by_key: BTreeMap<RunKey, (Vec<&RunRow>, Vec<&RunRow>)> = BTreeMap::new();
    for &row in rows {
        let entry = by_key.entry(row.key()).or_default();
        match row.method {
            Method::ContextSlam => entry.0.push(row),
            Method::LaserOnly => entry.1.push(row),
        }
    }
    let mut pairs = 0;
    let mut pairs_with_failed_run = 0;
    let mut unpaired = Vec::new();
    let mut ctx = Vec::new();
    let mut laser = Vec::new();
    for (key, (c, l)) in &by_key {
        for (a, b) in c.iter().zip(l) {
            pairs += 1;
            if a.rmse_m.is_finite() && b.rmse_m.is_finite() {
                ctx.push(a.rmse_m);
                laser.push(b.rmse_m);
            } else {
                pairs_with_failed_run += 1;
            }
        }
        let paired = c.len().min(l.len());
        let reason = if paired == 0 {
            UnpairedReason::MissingPartner
        } else {
            UnpairedReason::Duplicate
        };
        for extra in c.iter().skip(paired).chain(l.iter().skip(paired)) {
            unpaired.push(UnpairedRun {
                key: key.clone(),
                method: extra.method,
                seed: extra.seed,
                reason,
            });
        }
    }
    // Only finite values reach the test, so it cannot fail; fall back to the empty test.
    let wilcoxon = wilcoxon_signed_rank(&ctx, &laser)
        .or_else(|_| wilcoxon_signed_rank_differences(&[]))
        .unwrap_or_else(|_| unreachable!("the empty test cannot fail"));

    let median = |s: &MethodStats| s.rmse.as_ref().map(|d| d.median);
    let mean = |s: &MethodStats| s.rmse.as_ref().map(|d| d.mean);
    let contextslam_median_worse = match (median(&contextslam), median(&laser_only)) {
        (Some(a), Some(b)) => Some(a > b),
        _ => None,
    };
    WorldSummary {
        world: name.to_string(),
        comparison: Comparison {
            pairs,
            pairs_with_failed_run,
            unpaired,
            median_ratio: ratio(median(&contextslam), median(&laser_only)),
            mean_ratio: ratio(mean(&contextslam), mean(&laser_only)),
            contextslam_median_worse,
            wilcoxon,
        },
        contextslam,
        laser_only,
    }
}

/// Writes `summary` to `path` as pretty-printed JSON, atomically.
pub fn write_summary_json(path: &Path, summary: &Summary) -> Result<(), ReportError> {
    let mut bytes = serde_json::to_vec_pretty(summary)?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Box plot

/// A Tukey box: quartiles (type 7), whiskers at the most extreme values within 1.5 IQR of the
/// box, and the values beyond them.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxStats {
    pub n: usize,
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    pub whisker_low: f64,
    pub whisker_high: f64,
    pub outliers: Vec<f64>,
}

impl BoxStats {
    /// The box of the finite values of `values`; `None` when there are none.
    pub fn of(values: &[f64]) -> Option<BoxStats> {
        let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let q1 = quantile_sorted(&sorted, 0.25);
        let median = quantile_sorted(&sorted, 0.5);
        let q3 = quantile_sorted(&sorted, 0.75);
        let iqr = q3 - q1;
        let (lo_fence, hi_fence) = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
        let inside = || {
            sorted
                .iter()
                .copied()
                .filter(|v| *v >= lo_fence && *v <= hi_fence)
        };
        Some(BoxStats {
            n: sorted.len(),
            q1,
            median,
            q3,
            // The quartiles lie within the fences, so `inside` is never empty.
            whisker_low: inside().next().unwrap_or(q1),
            whisker_high: inside().next_back().unwrap_or(q3),
            outliers: sorted
                .iter()
                .copied()
                .filter(|v| *v < lo_fence || *v > hi_fence)
                .collect(),
        })
    }
}

fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// A "nice" tick step (1, 2 or 5 × 10^k) for about five intervals up to `max`.
fn tick_step(max: f64) -> f64 {
    let raw = max / 5.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let fraction = raw / magnitude;
    let nice = if fraction <= 1.0 {
        1.0
    } else if fraction <= 2.0 {
        2.0
    } else if fraction <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

const COLOR_CONTEXTSLAM: &str = "#1f5fbf";
const COLOR_LASER_ONLY: &str = "#555555";

/// A box plot of the runs' RMSE like the paper's Figure 6, as a standalone SVG document: per
/// world (in order of first appearance) and for all worlds together, a contextSLAM box and a
/// laser-only box; Tukey whiskers at 1.5 IQR, outliers as dots, y axis RMSE (m) from 0 with
/// ticks, a legend and a title. Failed runs are not drawn; their number is stated under the
/// title.
pub fn box_plot_svg(rows: &[RunRow]) -> String {
    let mut groups: Vec<String> = Vec::new();
    for row in rows {
        if !groups.contains(&row.world) {
            groups.push(row.world.clone());
        }
    }
    let values = |world: Option<&str>, method: Method| -> Vec<f64> {
        rows.iter()
            .filter(|r| r.method == method && world.is_none_or(|w| r.world == w))
            .map(|r| r.rmse_m)
            .collect()
    };
    let mut boxes: Vec<(String, [Option<BoxStats>; 2])> = groups
        .iter()
        .map(|w| {
            (
                w.clone(),
                [
                    BoxStats::of(&values(Some(w), Method::ContextSlam)),
                    BoxStats::of(&values(Some(w), Method::LaserOnly)),
                ],
            )
        })
        .collect();
    boxes.push((
        "all".to_string(),
        [
            BoxStats::of(&values(None, Method::ContextSlam)),
            BoxStats::of(&values(None, Method::LaserOnly)),
        ],
    ));
    let failed = rows.iter().filter(|r| !r.rmse_m.is_finite()).count();

    let data_max = rows
        .iter()
        .map(|r| r.rmse_m)
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let (step, y_max) = if data_max > 0.0 {
        let step = tick_step(data_max);
        (step, (data_max / step).ceil() * step)
    } else {
        (0.2, 1.0)
    };

    let (left, right, top, bottom) = (80.0, 30.0, 90.0, 70.0);
    let group_width = 120.0;
    let plot_w = (group_width * boxes.len() as f64).max(360.0);
    let plot_h = 360.0;
    let width = left + plot_w + right;
    let height = top + plot_h + bottom;
    let y = |v: f64| top + plot_h * (1.0 - v / y_max);

    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif" font-size="13">"#
    );
    let _ = writeln!(
        s,
        r#"<rect x="0" y="0" width="{width:.0}" height="{height:.0}" fill="white"/>"#
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="28" text-anchor="middle" font-size="17" font-weight="bold">RMSE of predicted trajectories: contextSLAM and laser-only</text>"#,
        width / 2.0
    );
    let note = if failed > 0 {
        format!(
            "{} runs; {failed} failed runs (no RMSE) not shown",
            rows.len()
        )
    } else {
        format!("{} runs", rows.len())
    };
    let _ = writeln!(
        s,
        r##"<text x="{:.1}" y="48" text-anchor="middle" font-size="12" fill="#444444">{}</text>"##,
        width / 2.0,
        xml_escape(&note)
    );

    // Axes, grid and ticks.
    let _ = writeln!(s, r#"<g class="y-axis">"#);
    let ticks = (y_max / step).round() as usize;
    for k in 0..=ticks {
        let v = k as f64 * step;
        let yy = y(v);
        let _ = writeln!(
            s,
            r##"<line x1="{left:.1}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="#dddddd"/>"##,
            left + plot_w
        );
        let _ = writeln!(
            s,
            r#"<line x1="{:.1}" y1="{yy:.1}" x2="{left:.1}" y2="{yy:.1}" stroke="black"/>"#,
            left - 5.0
        );
        let decimals = if step >= 1.0 {
            0
        } else {
            (-step.log10().floor()) as usize
        };
        let _ = writeln!(
            s,
            r#"<text class="tick" x="{:.1}" y="{:.1}" text-anchor="end">{v:.decimals$}</text>"#,
            left - 8.0,
            yy + 4.0
        );
    }
    let _ = writeln!(
        s,
        r#"<line x1="{left:.1}" y1="{top:.1}" x2="{left:.1}" y2="{:.1}" stroke="black"/>"#,
        top + plot_h
    );
    let _ = writeln!(
        s,
        r#"<line x1="{left:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="black"/>"#,
        top + plot_h,
        left + plot_w,
        top + plot_h
    );
    let _ = writeln!(
        s,
        r#"<text x="22" y="{:.1}" text-anchor="middle" transform="rotate(-90 22 {:.1})">RMSE (m)</text>"#,
        top + plot_h / 2.0,
        top + plot_h / 2.0
    );
    let _ = writeln!(s, "</g>");

    // Boxes.
    for (g, (name, pair)) in boxes.iter().enumerate() {
        let center = left + plot_w / boxes.len() as f64 * (g as f64 + 0.5);
        let _ = writeln!(s, r#"<g class="group" data-world="{}">"#, xml_escape(name));
        for (m, (stats, color, method)) in [
            (&pair[0], COLOR_CONTEXTSLAM, Method::ContextSlam),
            (&pair[1], COLOR_LASER_ONLY, Method::LaserOnly),
        ]
        .into_iter()
        .enumerate()
        {
            let Some(b) = stats else { continue };
            let cx = center + if m == 0 { -22.0 } else { 22.0 };
            let half = 16.0;
            let _ = writeln!(
                s,
                r#"<g class="box" data-method="{}" data-n="{}">"#,
                method.as_str(),
                b.n
            );
            // Whiskers and caps.
            for (from, to) in [(b.q1, b.whisker_low), (b.q3, b.whisker_high)] {
                let _ = writeln!(
                    s,
                    r#"<line x1="{cx:.1}" y1="{:.1}" x2="{cx:.1}" y2="{:.1}" stroke="{color}"/>"#,
                    y(from),
                    y(to)
                );
                let _ = writeln!(
                    s,
                    r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{color}"/>"#,
                    cx - half / 2.0,
                    y(to),
                    cx + half / 2.0,
                    y(to)
                );
            }
            let _ = writeln!(
                s,
                r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{color}" fill-opacity="0.25" stroke="{color}"/>"#,
                cx - half,
                y(b.q3),
                2.0 * half,
                (y(b.q1) - y(b.q3)).max(0.5)
            );
            let _ = writeln!(
                s,
                r#"<line class="median" x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{color}" stroke-width="2.5"/>"#,
                cx - half,
                y(b.median),
                cx + half,
                y(b.median)
            );
            for &o in &b.outliers {
                let _ = writeln!(
                    s,
                    r#"<circle class="outlier" cx="{cx:.1}" cy="{:.1}" r="2.5" fill="none" stroke="{color}"/>"#,
                    y(o)
                );
            }
            let _ = writeln!(s, "</g>");
        }
        let _ = writeln!(
            s,
            r#"<text x="{center:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            top + plot_h + 22.0,
            xml_escape(name)
        );
        let _ = writeln!(s, "</g>");
    }

    // Legend: one row between the title and the plot.
    let _ = writeln!(s, r#"<g class="legend">"#);
    for (i, (method, color)) in [
        (Method::ContextSlam, COLOR_CONTEXTSLAM),
        (Method::LaserOnly, COLOR_LASER_ONLY),
    ]
    .into_iter()
    .enumerate()
    {
        let lx = left + 140.0 * i as f64;
        let ly = top - 14.0;
        let _ = writeln!(
            s,
            r#"<rect x="{lx:.1}" y="{:.1}" width="14" height="12" fill="{color}" fill-opacity="0.25" stroke="{color}"/>"#,
            ly - 11.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{ly:.1}">{}</text>"#,
            lx + 20.0,
            method.label()
        );
    }
    let _ = writeln!(s, "</g>");
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="12">world</text>"#,
        left + plot_w / 2.0,
        top + plot_h + 50.0
    );
    s.push_str("</svg>\n");
    s
}

/// Writes [`box_plot_svg`] of `rows` to `path`, atomically.
pub fn write_box_plot(path: &Path, rows: &[RunRow]) -> Result<(), ReportError> {
    write_atomic(path, box_plot_svg(rows).as_bytes())?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Table

fn fmt_opt(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) => format!("{v:.decimals$}"),
        None => "–".to_string(),
    }
}

fn fmt_p(p: f64) -> String {
    if p >= 0.001 {
        format!("{p:.3}")
    } else {
        format!("{p:.1e}")
    }
}

/// The summary as a Markdown table: per world and for all worlds, the pairs, the median RMSE
/// of both methods, their ratio, Z, and the two-sided and one-sided (contextSLAM <
/// laser-only) p-values with the method used; then failed and unpaired runs and the worlds on
/// which contextSLAM's median is worse.
pub fn print_table(summary: &Summary) -> String {
    let mut s = String::new();
    s.push_str("| world | pairs tested | contextSLAM median RMSE (m) | laser-only median RMSE (m) | ratio of medians | Z | p two-sided | p contextSLAM < laser-only |\n");
    s.push_str("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n");
    for w in summary
        .worlds
        .iter()
        .chain(std::iter::once(&summary.all_worlds))
    {
        let median = |m: &MethodStats| m.rmse.as_ref().map(|d| d.median);
        let t = &w.comparison.wilcoxon;
        let method = match t.p_method {
            PMethod::Exact => "exact",
            PMethod::Normal => "normal",
        };
        let name = if w.world == "all" {
            "**all**".to_string()
        } else {
            w.world.replace('|', "\\|")
        };
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} | {} | {:.2} | {} ({method}) | {} ({method}) |",
            t.n_pairs,
            fmt_opt(median(&w.contextslam), 3),
            fmt_opt(median(&w.laser_only), 3),
            fmt_opt(w.comparison.median_ratio, 2),
            t.z,
            fmt_p(t.p_two_sided),
            fmt_p(t.p_less),
        );
    }
    let all = &summary.all_worlds;
    let _ = writeln!(
        s,
        "\nFailed runs (no RMSE): {} ({} contextSLAM, {} laser-only); pairs left out of the test for a failed run: {}; unpaired runs: {}.",
        summary.failed_runs,
        all.contextslam.failed_runs,
        all.laser_only.failed_runs,
        all.comparison.pairs_with_failed_run,
        all.comparison.unpaired.len()
    );
    if summary.contextslam_median_worse_on_any_world {
        let _ = writeln!(
            s,
            "contextSLAM's median RMSE is worse on: {}.",
            summary.contextslam_median_worse_on.join(", ")
        );
    } else {
        s.push_str("contextSLAM's median RMSE is worse on no world.\n");
    }
    s
}

// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn row(world: &str, path: u32, repeat: u32, method: Method, rmse: f64) -> RunRow {
        RunRow {
            world: world.into(),
            path,
            sigma_r2: 0.015,
            sigma_theta2: 0.005,
            repeat,
            seed: 1000 + u64::from(repeat),
            method,
            rmse_m: rmse,
            path_length_m: 123.25,
            collisions: 2,
            wall_seconds: 1.5,
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    // --- CSV -----------------------------------------------------------------------------

    #[test]
    fn csv_round_trips_including_nan_and_f32_variances() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.csv");
        let mut rows = vec![
            row("mixed", 1, 0, Method::ContextSlam, 0.123456789012345),
            row("dead-ends", 4, 2, Method::LaserOnly, f64::NAN),
        ];
        rows[1].sigma_r2 = 0.035;
        rows[1].sigma_theta2 = 0.045;
        rows[1].seed = u64::MAX;
        write_runs_csv(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next().unwrap(), RUNS_CSV_HEADER);
        assert!(text.contains(",laser_only,NaN,"), "{text}");
        assert!(text.contains(",contextslam,"), "{text}");
        let back = read_runs_csv(&path).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[0], rows[0]);
        assert!(back[1].rmse_m.is_nan());
        assert_eq!(back[1].sigma_r2, 0.035f32);
        assert_eq!(back[1].sigma_theta2, 0.045f32);
        assert_eq!(back[1].seed, u64::MAX);
        assert_eq!(back[1].method, Method::LaserOnly);
        // The summary recomputed from the csv equals the one from the rows.
        let rows_ok = vec![
            row("mixed", 1, 0, Method::ContextSlam, 0.1),
            row("mixed", 1, 0, Method::LaserOnly, 0.3),
        ];
        write_runs_csv(&path, &rows_ok).unwrap();
        assert_eq!(
            summarize(&read_runs_csv(&path).unwrap()),
            summarize(&rows_ok)
        );
    }

    #[test]
    fn csv_accepts_reordered_and_extra_columns_and_blank_lines() {
        let text = "method,world,extra,path,sigma_r2,sigma_theta2,repeat,seed,rmse_m,path_length_m,collisions,wall_seconds\r\n\
                    laser_only,loops,x,2,0.005,0.025,1,7,0.5,80,0,2.25\r\n\r\n";
        let rows = parse_runs_csv(Path::new("r.csv"), text).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].world, "loops");
        assert_eq!(rows[0].method, Method::LaserOnly);
        assert_eq!(rows[0].sigma_theta2, 0.025);
        assert_eq!(rows[0].wall_seconds, 2.25);
    }

    #[test]
    fn csv_errors_name_file_line_and_field() {
        let p = Path::new("/tmp/some/runs.csv");
        let good = "mixed,1,0.005,0.005,0,1,contextslam,0.2,10,0,1";
        let text =
            format!("{RUNS_CSV_HEADER}\n{good}\nmixed,1,0.005,0.005,0,1,contextslam,zero,10,0,1\n");
        let err = parse_runs_csv(p, &text).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("/tmp/some/runs.csv"), "{msg}");
        assert!(msg.contains("line 3"), "{msg}");
        assert!(msg.contains("`rmse_m`"), "{msg}");
        assert!(matches!(err, ReportError::Field { line: 3, ref field, .. } if field == "rmse_m"));

        let text = format!("{RUNS_CSV_HEADER}\nmixed,1,0.005,0.005,0,1,gmapping,0.2,10,0,1\n");
        let msg = parse_runs_csv(p, &text).unwrap_err().to_string();
        assert!(
            msg.contains("line 2") && msg.contains("`method`") && msg.contains("gmapping"),
            "{msg}"
        );

        let text = format!("{RUNS_CSV_HEADER}\nmixed,-1,0.005,0.005,0,1,contextslam,0.2,10,0,1\n");
        let msg = parse_runs_csv(p, &text).unwrap_err().to_string();
        assert!(msg.contains("`path`"), "{msg}");

        let text = format!("{RUNS_CSV_HEADER}\nmixed,1,0.005,0.005,0,1,contextslam,0.2,10,0\n");
        let err = parse_runs_csv(p, &text).unwrap_err();
        assert!(
            matches!(
                err,
                ReportError::FieldCount {
                    line: 2,
                    expected: 11,
                    found: 10,
                    ..
                }
            ),
            "{err}"
        );

        let text =
            "world,path,sigma_r2,repeat,seed,method,rmse_m,path_length_m,collisions,wall_seconds\n";
        let msg = parse_runs_csv(p, text).unwrap_err().to_string();
        assert!(
            msg.contains("line 1") && msg.contains("sigma_theta2"),
            "{msg}"
        );

        assert!(matches!(
            parse_runs_csv(p, ""),
            Err(ReportError::Header { .. })
        ));
        let err = read_runs_csv(Path::new("/nonexistent/dir/runs.csv")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/dir/runs.csv"));
    }

    #[test]
    fn world_name_with_a_comma_is_refused_and_nothing_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.csv");
        let err = write_runs_csv(&path, &[row("a,b", 1, 0, Method::ContextSlam, 0.1)]).unwrap_err();
        assert!(matches!(err, ReportError::WorldName { .. }));
        assert!(!path.exists());
    }

    // --- descriptive statistics ------------------------------------------------------------

    #[test]
    fn type7_quantiles() {
        // [1, 2, 3, 4]: h = 3p; Q(.25) = x[0] + .75·(x[1]−x[0]) = 1.75, Q(.5) = 2.5,
        // Q(.75) = x[2] + .25·(x[3]−x[2]) = 3.25.
        let d = Distribution::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!((d.q1, d.median, d.q3), (1.75, 2.5, 3.25));
        assert_eq!((d.min, d.max, d.mean, d.n), (1.0, 4.0, 2.5, 4));
        let d = Distribution::of(&[5.0]).unwrap();
        assert_eq!((d.q1, d.median, d.q3), (5.0, 5.0, 5.0));
        assert!(Distribution::of(&[]).is_none());
        assert!(Distribution::of(&[1.0, f64::NAN]).is_none());
    }

    // --- erfc ------------------------------------------------------------------------------

    #[test]
    fn erfc_matches_reference_values() {
        // Reference values from CPython's math.erfc.
        let reference = [
            (0.0, 1.0),
            (0.5, 0.4795001221869535),
            (1.0, 0.15729920705028513),
            (1.9999, 0.004679802092970608),
            (2.0, 0.004677734981047265),
            (3.0, 2.2090496998585438e-05),
            (5.0, 1.5374597944280351e-12),
            (10.0, 2.088487583762545e-45),
        ];
        for (x, want) in reference {
            let got = erfc(x);
            assert!(
                ((got - want) / want).abs() < 1e-13,
                "erfc({x}) = {got}, want {want}"
            );
            assert!(close(erfc(-x), 2.0 - want, 1e-15));
        }
        assert_eq!(erfc(40.0), 0.0);
        assert!(close(normal_cdf(1.959963984540054), 0.975, 1e-12));
    }

    // --- Wilcoxon ----------------------------------------------------------------------------

    #[test]
    fn wilcoxon_hand_worked_example_with_ties_and_a_zero() {
        // Differences d = x − y (x = y + d, y = 10):
        //   1.5, −0.5, 2.0, 0.0, 1.0, −1.0, 3.0, 2.0, 0.5, 4.0
        // Drop the zero → n = 9. Sorted by |d|:
        //   |d|:   0.5  0.5  1.0  1.0  1.5  2.0  2.0  3.0  4.0
        //   sign:   −    +    +    −    +    +    +    +    +
        //   rank:  1.5  1.5  3.5  3.5   5   6.5  6.5   8    9
        // W− = 1.5 + 3.5 = 5; W+ = 45 − 5 = 40; statistic min = 5.
        // mean = 9·10/4 = 22.5. Ties: three pairs, Σ(t³−t) = 3·6 = 18, /48 = 0.375.
        // σ² = 9·10·19/24 − 0.375 = 71.25 − 0.375 = 70.875, σ = 8.418729120241368.
        // Z = (40 − 22.5 − 0.5)/σ = 17/σ = 2.0193071611160955; two-sided p = erfc(Z/√2)
        //   = 0.04345530404779366; p_greater (normal) = 0.021727652023896.
        // Exact: doubled ranks 3 3 7 7 10 13 13 16 18 (sum 90), doubled W+ = 80.
        // P(W+ ≥ 40) = P(doubled W− ≤ 10) = #subsets with sum ≤ 10 / 2⁹:
        //   {} ; {3},{3},{7},{7},{10} ; {3,3}=6 ; {3,7}×4 = 10  → 1 + 5 + 1 + 4 = 11.
        // p_greater = 11/512, two-sided = 22/512 = 0.04296875.
        // P(W+ ≤ 40) = 1 − P(doubled W− ≤ 9) = 1 − (1 + 4 + 1)/512 = 506/512.
        let d = [1.5, -0.5, 2.0, 0.0, 1.0, -1.0, 3.0, 2.0, 0.5, 4.0];
        let y = [10.0; 10];
        let x: Vec<f64> = d.iter().map(|d| 10.0 + d).collect();
        let r = wilcoxon_signed_rank(&x, &y).unwrap();
        assert_eq!((r.n_pairs, r.n_zero, r.n), (10, 1, 9));
        assert_eq!((r.w_plus, r.w_minus, r.statistic), (40.0, 5.0, 5.0));
        assert_eq!(r.mean_w, 22.5);
        assert_eq!(r.tie_correction, 0.375);
        assert_eq!(r.variance_w, 70.875);
        assert!(close(r.z, 2.0193071611160955, 1e-12), "{}", r.z);
        assert!(close(r.p_two_sided_normal, 0.04345530404779366, 1e-12));
        assert!(close(r.p_greater_normal, 0.021727652023896, 1e-12));
        assert_eq!(r.p_two_sided_exact, Some(22.0 / 512.0));
        assert_eq!(r.p_greater_exact, Some(11.0 / 512.0));
        assert_eq!(r.p_less_exact, Some(506.0 / 512.0));
        assert_eq!(r.p_method, PMethod::Exact);
        assert_eq!(r.p_two_sided, 22.0 / 512.0);
    }

    #[test]
    fn wilcoxon_five_positive_differences() {
        // d = 1..5, no ties: W+ = 15, W− = 0. Exact: only the all-positive sign assignment
        // reaches 15, P = 1/32, two-sided 1/16. Normal: mean 7.5, σ² = 5·6·11/24 = 13.75,
        // Z = (15 − 7.5 − 0.5)/√13.75 = 1.8877596148970779, p = 0.05905822909053674.
        let r = wilcoxon_signed_rank_differences(&[3.0, 1.0, 5.0, 2.0, 4.0]).unwrap();
        assert_eq!((r.w_plus, r.w_minus, r.statistic), (15.0, 0.0, 0.0));
        assert_eq!(r.variance_w, 13.75);
        assert!(close(r.z, 1.8877596148970779, 1e-12));
        assert!(close(r.p_two_sided_normal, 0.05905822909053674, 1e-12));
        assert_eq!(r.p_two_sided_exact, Some(1.0 / 16.0));
        assert_eq!(r.p_greater_exact, Some(1.0 / 32.0));
        assert_eq!(r.p_less_exact, Some(1.0));
    }

    #[test]
    fn wilcoxon_swapping_samples_flips_z_and_keeps_p() {
        let x = [0.3, 0.9, 0.45, 1.2, 0.8, 0.33, 0.7, 0.61, 0.52, 0.2, 0.3];
        let y = [0.5, 1.0, 0.4, 1.6, 1.1, 0.33, 0.75, 0.9, 0.5, 0.6, 0.1];
        let a = wilcoxon_signed_rank(&x, &y).unwrap();
        let b = wilcoxon_signed_rank(&y, &x).unwrap();
        assert!(a.z < 0.0);
        assert_eq!(a.z, -b.z);
        assert_eq!((a.w_plus, a.w_minus), (b.w_minus, b.w_plus));
        assert_eq!(a.p_two_sided_normal, b.p_two_sided_normal);
        assert_eq!(a.p_two_sided_exact, b.p_two_sided_exact);
        assert_eq!(a.p_less_exact, b.p_greater_exact);
        assert!(close(a.p_less_normal, b.p_greater_normal, 1e-15));
    }

    #[test]
    fn wilcoxon_all_equal_and_empty() {
        for (x, y) in [(vec![1.0; 7], vec![1.0; 7]), (vec![], vec![])] {
            let r = wilcoxon_signed_rank(&x, &y).unwrap();
            assert_eq!(r.n, 0);
            assert_eq!(r.n_zero, x.len());
            assert_eq!(r.z, 0.0);
            assert_eq!((r.p_two_sided, r.p_less, r.p_greater), (1.0, 1.0, 1.0));
            assert_eq!(r.p_two_sided_normal, 1.0);
            assert_eq!(r.p_two_sided_exact, Some(1.0));
        }
        // One non-zero difference: exact two-sided p is min(1, 2·½) = 1.
        let r = wilcoxon_signed_rank_differences(&[0.0, 2.0]).unwrap();
        assert_eq!((r.n, r.w_plus), (1, 1.0));
        assert_eq!(r.p_two_sided_exact, Some(1.0));
        assert_eq!(
            wilcoxon_signed_rank(&[1.0], &[1.0, 2.0]),
            Err(StatsError::LengthMismatch(1, 2))
        );
        assert!(matches!(
            wilcoxon_signed_rank(&[1.0, f64::NAN], &[1.0, 2.0]),
            Err(StatsError::NotFinite { index: 1, .. })
        ));
    }

    #[test]
    fn wilcoxon_all_tied_magnitudes_exact_distribution() {
        // d = +1, +1, −1, +1: all |d| tied, every rank 2.5 (doubled 5). W+ = 7.5.
        // W+ = 2.5·(number of positives), which is Binomial(4, ½): counts 1 4 6 4 1 for
        // 0..=4 positives. P(W+ ≥ 7.5) = P(≥ 3 positives) = (4 + 1)/16 = 5/16;
        // P(W+ ≤ 7.5) = P(≤ 3 positives) = 15/16; two-sided 2·5/16 = 10/16.
        let r = wilcoxon_signed_rank_differences(&[1.0, 1.0, -1.0, 1.0]).unwrap();
        assert_eq!(r.w_plus, 7.5);
        assert_eq!(r.p_greater_exact, Some(5.0 / 16.0));
        assert_eq!(r.p_less_exact, Some(15.0 / 16.0));
        assert_eq!(r.p_two_sided_exact, Some(10.0 / 16.0));
        // Tie correction: Σ(t³−t)/48 = 60/48 = 1.25; σ² = 4·5·9/24 − 1.25 = 6.25.
        assert_eq!(r.variance_w, 6.25);
    }

    #[test]
    fn large_n_uses_normal() {
        let d: Vec<f64> = (1..=40)
            .map(|i| if i % 3 == 0 { -(i as f64) } else { i as f64 })
            .collect();
        let r = wilcoxon_signed_rank_differences(&d).unwrap();
        assert_eq!(r.p_method, PMethod::Normal);
        assert_eq!(r.p_two_sided_exact, None);
        assert_eq!(r.p_two_sided, r.p_two_sided_normal);
    }

    proptest! {
        #[test]
        fn wilcoxon_p_values_valid_and_exact_close_to_normal_for_n_25(
            pairs in proptest::collection::vec((0.0f64..5.0, 0.0f64..5.0), 25),
            shift in -1.5f64..1.5,
        ) {
            let x: Vec<f64> = pairs.iter().map(|p| p.0 + shift).collect();
            let y: Vec<f64> = pairs.iter().map(|p| p.1).collect();
            let r = wilcoxon_signed_rank(&x, &y).unwrap();
            for p in [r.p_two_sided, r.p_less, r.p_greater, r.p_two_sided_normal,
                      r.p_less_normal, r.p_greater_normal] {
                prop_assert!((0.0..=1.0).contains(&p), "{p}");
            }
            prop_assert_eq!(r.n, 25);
            let exact = r.p_two_sided_exact.unwrap();
            prop_assert!((exact - r.p_two_sided_normal).abs() < 0.02,
                "exact {} normal {}", exact, r.p_two_sided_normal);
            prop_assert!((r.p_less_exact.unwrap() - r.p_less_normal).abs() < 0.02);
            prop_assert!((r.p_greater_exact.unwrap() - r.p_greater_normal).abs() < 0.02);
        }

        #[test]
        fn wilcoxon_p_in_unit_interval_any_n_with_ties(
            d in proptest::collection::vec(-3i32..=3, 0..40),
        ) {
            let d: Vec<f64> = d.into_iter().map(f64::from).collect();
            let r = wilcoxon_signed_rank_differences(&d).unwrap();
            prop_assert_eq!(r.w_plus + r.w_minus, (r.n * (r.n + 1)) as f64 / 2.0);
            for p in [r.p_two_sided, r.p_less, r.p_greater, r.p_two_sided_normal] {
                prop_assert!((0.0..=1.0).contains(&p), "{p}");
            }
            if let (Some(l), Some(g)) = (r.p_less_exact, r.p_greater_exact) {
                // P(W ≤ w) + P(W ≥ w) = 1 + P(W = w) ≥ 1.
                prop_assert!(l + g >= 1.0 - 1e-12);
            }
        }
    }

    // --- summary -----------------------------------------------------------------------------

    fn experiment() -> Vec<RunRow> {
        let mut rows = Vec::new();
        // "mixed": contextSLAM better on every pair, 6 pairs.
        for rep in 0..6 {
            let base = 0.1 * f64::from(rep + 1);
            rows.push(row("mixed", 1, rep, Method::ContextSlam, base));
            rows.push(row("mixed", 1, rep, Method::LaserOnly, 2.0 * base + 0.05));
        }
        // "loops": contextSLAM worse; one laser-only run failed; one contextSLAM run has no
        // partner.
        for rep in 0..4 {
            rows.push(row(
                "loops",
                2,
                rep,
                Method::ContextSlam,
                1.0 + f64::from(rep),
            ));
            let laser = if rep == 3 {
                f64::NAN
            } else {
                0.5 + f64::from(rep)
            };
            rows.push(row("loops", 2, rep, Method::LaserOnly, laser));
        }
        rows.push(row("loops", 3, 0, Method::ContextSlam, 0.7));
        rows
    }

    #[test]
    fn summary_per_world_all_worlds_failed_and_unpaired() {
        let s = summarize(&experiment());
        assert_eq!(s.worlds.len(), 2);
        assert_eq!(s.worlds[0].world, "mixed");
        assert_eq!(s.all_worlds.world, "all");
        assert_eq!(s.failed_runs, 1);

        let mixed = &s.worlds[0];
        let c = mixed.contextslam.rmse.as_ref().unwrap();
        assert_eq!(c.n, 6);
        assert!(close(c.median, 0.35, 1e-12));
        assert!(close(c.mean, 0.35, 1e-12));
        let l = mixed.laser_only.rmse.as_ref().unwrap();
        assert!(close(l.median, 0.75, 1e-12));
        assert!(close(
            mixed.comparison.median_ratio.unwrap(),
            0.35 / 0.75,
            1e-12
        ));
        assert_eq!(mixed.comparison.pairs, 6);
        assert!(mixed.comparison.unpaired.is_empty());
        let t = &mixed.comparison.wilcoxon;
        assert_eq!((t.n, t.w_plus, t.w_minus), (6, 0.0, 21.0));
        assert_eq!(t.p_less_exact, Some(1.0 / 64.0));
        assert_eq!(t.p_less, 1.0 / 64.0);
        assert!(t.z < 0.0);
        assert_eq!(mixed.comparison.contextslam_median_worse, Some(false));

        let loops = &s.worlds[1];
        assert_eq!(loops.laser_only.runs, 4);
        assert_eq!(loops.laser_only.failed_runs, 1);
        assert_eq!(loops.laser_only.rmse.as_ref().unwrap().n, 3);
        assert!(loops.laser_only.rmse.as_ref().unwrap().mean.is_finite());
        assert_eq!(loops.contextslam.runs, 5);
        assert_eq!(loops.comparison.pairs, 4);
        assert_eq!(loops.comparison.pairs_with_failed_run, 1);
        assert_eq!(loops.comparison.wilcoxon.n_pairs, 3);
        assert_eq!(loops.comparison.unpaired.len(), 1);
        let u = &loops.comparison.unpaired[0];
        assert_eq!(
            (u.key.path, u.method, u.reason),
            (3, Method::ContextSlam, UnpairedReason::MissingPartner)
        );
        assert_eq!(loops.comparison.contextslam_median_worse, Some(true));
        assert_eq!(s.contextslam_median_worse_on, vec!["loops".to_string()]);
        assert!(s.contextslam_median_worse_on_any_world);

        let all = &s.all_worlds;
        assert_eq!(all.comparison.pairs, 10);
        assert_eq!(all.comparison.wilcoxon.n_pairs, 9);
        assert_eq!(all.comparison.unpaired.len(), 1);
        assert_eq!(all.contextslam.runs + all.laser_only.runs, 21);
        assert_eq!(all.laser_only.total_collisions, 20);
    }

    #[test]
    fn duplicate_runs_are_reported() {
        let rows = vec![
            row("w", 1, 0, Method::ContextSlam, 0.1),
            row("w", 1, 0, Method::ContextSlam, 0.2),
            row("w", 1, 0, Method::LaserOnly, 0.3),
        ];
        let s = summarize(&rows);
        assert_eq!(s.all_worlds.comparison.pairs, 1);
        assert_eq!(
            s.all_worlds.comparison.unpaired[0].reason,
            UnpairedReason::Duplicate
        );
    }

    #[test]
    fn summary_json_is_written_atomically_and_has_no_nan() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.json");
        let s = summarize(&experiment());
        write_summary_json(&path, &s).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["worlds"][0]["world"], "mixed");
        assert_eq!(v["worlds"][0]["contextslam"]["method"], "contextslam");
        assert_eq!(v["worlds"][0]["laser_only"]["method"], "laser_only");
        assert_eq!(
            v["worlds"][0]["comparison"]["wilcoxon"]["p_method"],
            "exact"
        );
        assert_eq!(v["contextslam_median_worse_on_any_world"], true);
        assert!(
            v["quantile_definition"]
                .as_str()
                .unwrap()
                .contains("type 7")
        );
        // It reads back (serde_json's default float parser may differ in the last ulp, so
        // compare with a tolerance).
        let back: Summary = serde_json::from_str(&text).unwrap();
        assert_eq!(back.worlds.len(), 2);
        assert_eq!(
            back.all_worlds.comparison.unpaired,
            s.all_worlds.comparison.unpaired
        );
        let (a, b) = (
            &back.worlds[0].comparison.wilcoxon,
            &s.worlds[0].comparison.wilcoxon,
        );
        assert_eq!(a.p_less_exact, b.p_less_exact);
        assert!(close(a.z, b.z, 1e-12));
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
        // Writing into a missing directory fails with the path named.
        let err = write_summary_json(&dir.path().join("no/summary.json"), &s).unwrap_err();
        assert!(err.to_string().contains("no/summary.json"));
    }

    #[test]
    fn summary_of_nothing() {
        let s = summarize(&[]);
        assert!(s.worlds.is_empty());
        assert_eq!(s.all_worlds.comparison.wilcoxon.p_two_sided, 1.0);
        assert!(s.all_worlds.contextslam.rmse.is_none());
        assert_eq!(s.all_worlds.comparison.median_ratio, None);
        assert!(!s.contextslam_median_worse_on_any_world);
        let table = print_table(&s);
        assert!(table.contains("| **all** | 0 | – | – | – |"), "{table}");
    }

    // --- box plot ----------------------------------------------------------------------------

    /// A tiny well-formedness check: every tag is closed in order, attribute values are quoted,
    /// and text has no raw `<` or `&` that is not an entity.
    fn assert_well_formed(svg: &str) {
        let mut stack: Vec<String> = Vec::new();
        let mut rest = svg;
        let mut roots = 0;
        while let Some(start) = rest.find('<') {
            let text = &rest[..start];
            for (i, _) in text.match_indices('&') {
                let entity = &text[i..];
                assert!(
                    ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"]
                        .iter()
                        .any(|e| entity.starts_with(e)),
                    "bad entity in {text:?}"
                );
            }
            let end = start + rest[start..].find('>').expect("unclosed tag");
            let tag = &rest[start + 1..end];
            rest = &rest[end + 1..];
            if tag.starts_with('?') {
                assert!(tag.ends_with('?'));
                continue;
            }
            assert_eq!(
                tag.matches('"').count() % 2,
                0,
                "unbalanced quotes in <{tag}>"
            );
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(
                    stack.pop().as_deref(),
                    Some(name.trim()),
                    "mismatched </{name}>"
                );
                continue;
            }
            let name: String = tag
                .chars()
                .take_while(|c| !c.is_whitespace() && *c != '/')
                .collect();
            assert!(!name.is_empty(), "empty tag");
            if stack.is_empty() {
                roots += 1;
            }
            if !tag.ends_with('/') {
                stack.push(name);
            }
        }
        assert!(stack.is_empty(), "unclosed: {stack:?}");
        assert_eq!(roots, 1);
        assert!(rest.trim().is_empty());
    }

    #[test]
    fn box_plot_has_groups_boxes_outliers_axis_legend_title() {
        let mut rows = experiment();
        // An outlier: far above the mixed contextSLAM box.
        rows.push(row("mixed", 2, 0, Method::ContextSlam, 9.0));
        rows.push(row("mixed", 2, 0, Method::LaserOnly, 1.0));
        rows.push(row("a<b&c", 1, 0, Method::ContextSlam, 0.4));
        let svg = box_plot_svg(&rows);
        assert_well_formed(&svg);
        assert!(svg.starts_with("<?xml"));
        assert!(svg.contains("<svg xmlns=\"http://www.w3.org/2000/svg\""));
        assert!(svg.contains("RMSE (m)"));
        assert!(svg.contains("contextSLAM") && svg.contains("laser-only"));
        assert!(svg.contains("RMSE of predicted trajectories"));
        assert!(svg.contains("1 failed runs (no RMSE) not shown"));
        assert_eq!(svg.matches("<g class=\"group\"").count(), 4);
        assert!(svg.contains("data-world=\"all\""));
        assert!(svg.contains("a&lt;b&amp;c"));
        // 3 worlds + all, both methods each, except "a<b&c" has no laser-only run.
        assert_eq!(svg.matches("<g class=\"box\"").count(), 7);
        assert!(svg.matches("class=\"outlier\"").count() >= 2); // in "mixed" and in "all"
        // y ticks 0, 2, 4, 6, 8, 10 for a maximum of 9.
        let ticks: Vec<&str> = svg
            .match_indices("class=\"tick\"")
            .map(|(i, _)| {
                let t = &svg[i..];
                let a = t.find('>').unwrap() + 1;
                &t[a..a + t[a..].find('<').unwrap()]
            })
            .collect();
        assert_eq!(ticks, ["0", "2", "4", "6", "8", "10"]);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
    }

    #[test]
    fn box_stats_tukey_whiskers() {
        // 1..=8 and 30: q1 = 3, q3 = 7 (type 7, h = 2 and 6), IQR 4, fences −3 and 13.
        let mut v: Vec<f64> = (1..=8).map(f64::from).collect();
        v.push(30.0);
        v.push(f64::NAN);
        let b = BoxStats::of(&v).unwrap();
        assert_eq!((b.n, b.q1, b.median, b.q3), (9, 3.0, 5.0, 7.0));
        assert_eq!((b.whisker_low, b.whisker_high), (1.0, 8.0));
        assert_eq!(b.outliers, vec![30.0]);
        assert!(BoxStats::of(&[f64::NAN]).is_none());
    }

    #[test]
    fn box_plot_of_nothing_and_written_file() {
        let svg = box_plot_svg(&[]);
        assert_well_formed(&svg);
        assert!(svg.contains("data-world=\"all\""));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rmse_boxplot.svg");
        write_box_plot(&path, &experiment()).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            box_plot_svg(&experiment())
        );
    }

    // --- table -------------------------------------------------------------------------------

    #[test]
    fn table_has_a_row_per_world_and_all() {
        let s = summarize(&experiment());
        let t = print_table(&s);
        let lines: Vec<&str> = t.lines().collect();
        assert!(lines[0].starts_with("| world | pairs tested | contextSLAM median RMSE (m)"));
        assert_eq!(
            lines[1],
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
        );
        assert!(
            lines[2].starts_with("| mixed | 6 | 0.350 | 0.750 | 0.47 | "),
            "{}",
            lines[2]
        );
        assert!(lines[2].contains("0.016 (exact)"), "{}", lines[2]); // one-sided 1/64
        assert!(lines[3].starts_with("| loops | 3 | "), "{}", lines[3]);
        assert!(lines[4].starts_with("| **all** | 9 | "), "{}", lines[4]);
        assert!(
            t.contains("Failed runs (no RMSE): 1 (0 contextSLAM, 1 laser-only)"),
            "{t}"
        );
        assert!(t.contains("unpaired runs: 1"), "{t}");
        assert!(t.contains("worse on: loops."), "{t}");
    }
}
