//! numpy's float summation order, so corpus means agree with the toolkit to the last bit.

/// `np.add.reduce` over a contiguous float64 array: pairwise summation (blocks of 8
/// accumulators, split in halves above 128 elements), not left to right.
pub fn sum(values: &[f64]) -> f64 {
    pairwise(values)
}

/// `np.mean`: [`sum`] divided by the count (NaN for an empty slice, as numpy).
pub fn mean(values: &[f64]) -> f64 {
    sum(values) / values.len() as f64
}

fn pairwise(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for v in a {
            res += v;
        }
        res
    } else if n <= 128 {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - (n % 8) {
            for j in 0..8 {
                r[j] += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res += a[i];
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise(&a[..n2]) + pairwise(&a[n2..])
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn small_sums_are_exact() {
        assert_eq!(super::sum(&[1.0, 2.0, 3.0]), 6.0);
        assert_eq!(super::mean(&[1.0, 2.0, 3.0, 4.0]), 2.5);
        let many: Vec<f64> = (0..1000).map(f64::from).collect();
        assert_eq!(super::sum(&many), 499_500.0);
    }
}
