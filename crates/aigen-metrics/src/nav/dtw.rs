//! Dynamic time warping between a walked and a reference path (Ilharco et al. 2019, "General
//! Evaluation for Instruction Conditioned Navigation using Dynamic Time Warping"):
//!
//! `DTW(Q, R) = min over monotone alignments of Σ d(q_i, r_j)`, with `d` the geodesic distance,
//! `nDTW = exp(-DTW / (|R| · d_th))` and `SDTW = SR · nDTW`, as VLN-DUET's `cal_dtw` computes them.

/// The DTW cost of aligning `prediction` to `reference` (node indices) under `distance`.
/// Infinite if either is empty.
pub fn dtw(
    prediction: &[usize],
    reference: &[usize],
    distance: impl Fn(usize, usize) -> f64,
) -> f64 {
    let m = reference.len();
    if prediction.is_empty() || m == 0 {
        return f64::INFINITY;
    }
    // Two rows of the (|Q|+1) x (|R|+1) table; row 0 is 0 at column 0 and infinite elsewhere.
    let mut previous = vec![f64::INFINITY; m + 1];
    previous[0] = 0.0;
    let mut current = vec![f64::INFINITY; m + 1];
    for &q in prediction {
        current[0] = f64::INFINITY;
        for (j, &r) in reference.iter().enumerate() {
            let best = previous[j + 1].min(current[j]).min(previous[j]);
            current[j + 1] = distance(q, r) + best;
        }
        std::mem::swap(&mut previous, &mut current);
    }
    previous[m]
}

/// `exp(-dtw / (reference_len · threshold_m))`.
pub fn normalized_dtw(dtw: f64, reference_len: usize, threshold_m: f64) -> f64 {
    (-dtw / (threshold_m * reference_len as f64)).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on a line at x = 0, 2, 4, 6; the distance is |x_a - x_b|.
    fn line(a: usize, b: usize) -> f64 {
        (2.0 * a as f64 - 2.0 * b as f64).abs()
    }

    #[test]
    fn hand_worked_alignments() {
        assert_eq!(dtw(&[0, 1, 2, 3], &[0, 1, 2, 3], line), 0.0);
        // Stopping at the start: 0 is aligned with every reference point: 0 + 2 + 4 + 6.
        assert_eq!(dtw(&[0], &[0, 1, 2, 3], line), 12.0);
        // Lingering and overshooting: the extra points align with their nearest reference point.
        assert_eq!(dtw(&[0, 0, 1, 2, 3, 3], &[0, 1, 2, 3], line), 0.0);
        assert_eq!(dtw(&[0, 2, 3], &[0, 1, 2, 3], line), 2.0);
        // Both ends are always aligned: 3~0 (6) and 0~3 (6), whatever happens between.
        assert_eq!(dtw(&[3, 0], &[0, 3], line), 12.0);
        assert!(dtw(&[], &[0], line).is_infinite());
        let n = normalized_dtw(12.0, 4, 3.0);
        assert!((n - (-1.0f64).exp()).abs() < 1e-15, "{n}");
    }
}
