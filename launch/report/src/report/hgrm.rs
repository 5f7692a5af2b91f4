//! `.hgrm` files (HdrHistogram percentile distributions): parsing, reading
//! them from a run directory, and turning them into percentile curves and
//! uniform histogram buckets.

use std::path::Path;

/// One row of an `.hgrm` file: value (µs), percentile (0..1), cumulative count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HgrmRow {
    /// Value (µs).
    pub value_us: f64,
    /// Fraction of samples at or below the value (0..=1).
    pub quantile: f64,
    /// Samples at or below the value.
    pub total: u64,
}

/// Parses an HdrHistogram percentile distribution (`.hgrm`).
pub fn parse_hgrm(text: &str) -> Vec<HgrmRow> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim();
            if l.is_empty() || l.starts_with('#') || l.starts_with("Value") {
                return None;
            }
            let mut it = l.split_whitespace();
            let value_us = it.next()?.parse().ok()?;
            let quantile = it.next()?.parse().ok()?;
            let total = it.next()?.parse().ok()?;
            Some(HgrmRow {
                value_us,
                quantile,
                total,
            })
        })
        .collect()
}

/// Reads `dir/NAME.HIST.hgrm`, if present and not empty.
pub fn read_hgrm(dir: &Path, name: &str, hist: &str) -> Option<Vec<HgrmRow>> {
    let text = std::fs::read_to_string(dir.join(format!("{name}.{hist}.hgrm"))).ok()?;
    let rows = parse_hgrm(&text);
    (!rows.is_empty()).then_some(rows)
}

/// Percentile curve `(percentile 0..100, value µs)` for [`plots::plot_percentiles`].
///
/// [`plots::plot_percentiles`]: crate::plots::plot_percentiles
pub fn percentile_curve(rows: &[HgrmRow]) -> Vec<(f64, f64)> {
    rows.iter()
        .map(|r| (r.quantile * 100.0, r.value_us))
        .collect()
}

/// Uniform histogram buckets `(lower edge µs, count)` from a percentile
/// distribution: the count between two consecutive rows is put in the bucket
/// of the upper row's value (exact to the `.hgrm`'s resolution). About
/// `n_buckets` buckets from 0 to the maximum, on a 1-2-5 width.
pub fn buckets_from_hgrm(rows: &[HgrmRow], n_buckets: usize) -> Vec<(f64, u64)> {
    let max = rows.iter().map(|r| r.value_us).fold(0.0f64, f64::max);
    if rows.is_empty() || max <= 0.0 {
        return Vec::new();
    }
    let width = nice_width(max / n_buckets.max(1) as f64);
    let n = (max / width).floor() as usize + 1;
    let mut counts = vec![0u64; n];
    let mut prev = 0u64;
    for r in rows {
        let c = r.total.saturating_sub(prev);
        prev = prev.max(r.total);
        let k = ((r.value_us / width).floor() as usize).min(n - 1);
        counts[k] += c;
    }
    counts
        .into_iter()
        .enumerate()
        .map(|(k, c)| (k as f64 * width, c))
        .collect()
}

fn nice_width(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let n = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    (n * mag).max(0.001)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HGRM: &str = "       Value     Percentile TotalCount 1/(1-Percentile)

       4.000 0.000000000000          1           1.00
       5.000 0.500000000000        500           2.00
       9.000 0.990000000000        990         100.00
      50.000 0.999000000000        999        1000.00
     250.000 1.000000000000       1000
#[Mean    =        5.000, StdDeviation   =        1.000]
#[Max     =      250.000, Total count    =         1000]
#[Buckets =           24, SubBuckets     =         2048]
";

    #[test]
    fn hgrm_parses_and_becomes_curves_and_buckets() {
        let rows = parse_hgrm(HGRM);
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[4].total, 1000);
        assert_eq!(rows[1].quantile, 0.5);
        let c = percentile_curve(&rows);
        assert_eq!(c[2], (99.0, 9.0));
        let b = buckets_from_hgrm(&rows, 50);
        // width 5 µs: 0..250 → 51 buckets, every sample counted once.
        assert_eq!(b.len(), 51);
        assert_eq!(b.iter().map(|x| x.1).sum::<u64>(), 1000);
        assert_eq!(b[0].1, 1); // 4 µs
        assert_eq!(b[1].1, 499 + 490); // 5 and 9 µs
        assert_eq!(b[50].1, 1); // 250 µs
        assert!(buckets_from_hgrm(&[], 10).is_empty());
        assert_eq!(nice_width(3.3), 5.0);
        assert_eq!(nice_width(0.15), 0.2);
    }
}
