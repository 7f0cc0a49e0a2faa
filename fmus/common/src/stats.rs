//! The statistics of the noise tests: a sample of an execution or registration error is checked
//! against its declared normal distribution, its mean against the normal band of the mean and
//! its variance against the chi-square band of the sample variance ([`assert_normal`]), whose
//! bounds come from the Wilson-Hilferty quantile ([`chi2_quantile`]).

/// Quantile of the chi-square distribution with `k` degrees of freedom at the standard normal
/// quantile `z`, by the Wilson-Hilferty approximation `k (1 - 2/(9k) + z sqrt(2/(9k)))^3`
/// (Wilson and Hilferty, 1931). Its relative error falls with `k` and grows into the tails: up to
/// 6e-3 at k = 10 and 4e-4 at k = 100 (0.999 quantile), below 1e-5 for k in the thousands, the
/// sample sizes of the noise tests.
pub fn chi2_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

/// Checks `samples ~ N(0, sigma^2)` at the two-sided normal bound `z` (e.g. 4: a correct
/// generator fails one check with probability 6.3e-5): the sample mean against
/// `+-z sigma / sqrt(n)` (the mean of n normals has sd `sigma / sqrt(n)`), and the sample
/// variance against the band `(n-1) s^2 / sigma^2 ~ chi2(n-1)`, exact for normal samples. `what`
/// names the sample in the messages.
pub fn assert_normal(samples: &[f64], sigma: f64, z: f64, what: &str) {
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    eprintln!(
        "{what}: n {n}, mean {mean:e}, std {:e}, declared sigma {sigma:e}",
        var.sqrt()
    );
    let mean_bound = z * sigma / n.sqrt();
    assert!(
        mean.abs() < mean_bound,
        "{what}: mean {mean:e} outside +-{mean_bound:e}"
    );
    let lo = chi2_quantile(n - 1.0, -z) * sigma * sigma / (n - 1.0);
    let hi = chi2_quantile(n - 1.0, z) * sigma * sigma / (n - 1.0);
    assert!(
        lo < var && var < hi,
        "{what}: std {:e} outside [{:e}, {:e}] for sigma {sigma:e}",
        var.sqrt(),
        lo.sqrt(),
        hi.sqrt()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_hilferty_matches_the_tabulated_quantiles() {
        // (k, z, tabulated quantile, relative tolerance). The quantiles are those of the
        // NIST/SEMATECH e-Handbook of Statistical Methods, Section 1.3.6.7.4, "Critical values
        // of the chi-square distribution"; z is the standard normal quantile at the same
        // probability (0.05: -1.644854, 0.95: 1.644854, 0.999: 3.090232).
        let table = [
            (10.0, -1.644854, 3.940, 5e-3),
            (10.0, 1.644854, 18.307, 1e-3),
            (10.0, 3.090232, 29.588, 1e-2),
            (100.0, -1.644854, 77.929, 1e-4),
            (100.0, 1.644854, 124.342, 1e-4),
            (100.0, 3.090232, 149.449, 1e-3),
        ];
        for (k, z, tabulated, tol) in table {
            let q = chi2_quantile(k, z);
            assert!(
                ((q - tabulated) / tabulated).abs() < tol,
                "chi2({k}) at z = {z}: {q}, tabulated {tabulated}"
            );
        }
    }

    #[test]
    fn normal_samples_pass_and_a_wrong_sigma_fails() {
        // Alternating +-1 has mean 0 and sample variance n / (n - 1): inside the bands for
        // sigma = 1, outside the variance band for a sigma 10 % too large.
        let n = 20_000;
        let samples: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert_normal(&samples, 1.0, 4.0, "+-1");
        let wrong = std::panic::catch_unwind(|| assert_normal(&samples, 1.1, 4.0, "+-1"));
        assert!(wrong.is_err(), "a sigma 10 % off must fail");
    }
}
