//! What the data says about the optimum: standard errors and correlations from the Jacobian,
//! and which parameter the data does not determine.
//!
//! The covariance is s²(JᵀJ)⁻¹ with s² = Σr²/(m − n), taken through the eigenvectors of the
//! range-scaled JᵀJ so that a direction the data does not see is named, not inverted.

use nalgebra34::DMatrix;

/// A direction whose eigenvalue is below this share of the largest is not seen by the data.
const RANK_TOL: f64 = 1e-12;

/// A parameter whose standard error exceeds this share of its bound range is not
/// determined by the data (two standard errors either side span two fifths of what it was
/// allowed).
pub const SE_SHARE: f64 = 0.1;

/// The statistics of one point.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Stats {
    /// Standard error of each parameter, in its unit (`None`: not determined).
    pub se: Vec<Option<f64>>,
    /// Correlation matrix (0 off the diagonal where a standard error is `None`).
    pub corr: Vec<Vec<f64>>,
    /// The parameter least determined, when one is not determined at all.
    pub worst: Option<usize>,
}

/// Statistics from the Jacobian `j` (in the parameters' units), residuals `r` and the
/// parameters' bound ranges.
pub(crate) fn stats(j: &DMatrix<f64>, r: &[f64], ranges: &[f64]) -> Stats {
    let n = j.ncols();
    let m = j.nrows();
    let dof = m.saturating_sub(n).max(1);
    #[allow(clippy::cast_precision_loss)]
    let s2 = r.iter().map(|v| v * v).sum::<f64>() / dof as f64;
    let mut js = j.clone();
    for (c, &w) in ranges.iter().enumerate() {
        js.column_mut(c).scale_mut(w);
    }
    let jtj = js.transpose() * &js;
    let eig = jtj.symmetric_eigen();
    let lmax = eig.eigenvalues.iter().fold(0.0_f64, |a, &b| a.max(b));
    let mut blind = vec![false; n];
    let mut worst = None;
    let mut worst_weight = 0.0;
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        if l.is_nan() || l <= RANK_TOL * lmax {
            for (i, b) in blind.iter_mut().enumerate() {
                let w = eig.eigenvectors[(i, k)].abs();
                if w > 0.3 {
                    *b = true;
                }
                if w > worst_weight {
                    worst_weight = w;
                    worst = Some(i);
                }
            }
        }
    }
    // Covariance in the scaled coordinates over the directions the data sees.
    let mut cov = DMatrix::<f64>::zeros(n, n);
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        if l > RANK_TOL * lmax {
            let v = eig.eigenvectors.column(k);
            cov += (v * v.transpose()) * (s2 / l);
        }
    }
    let se: Vec<Option<f64>> = (0..n)
        .map(|i| (!blind[i]).then(|| cov[(i, i)].max(0.0).sqrt() * ranges[i]))
        .collect();
    if worst.is_none() {
        worst = (0..n)
            .filter(|&i| se[i].is_some_and(|s| s > SE_SHARE * ranges[i]))
            .max_by(|&a, &b| {
                let ra = se[a].unwrap_or(0.0) / ranges[a];
                let rb = se[b].unwrap_or(0.0) / ranges[b];
                ra.total_cmp(&rb)
            });
    }
    let corr = (0..n)
        .map(|a| {
            (0..n)
                .map(|b| {
                    if a == b {
                        1.0
                    } else if blind[a] || blind[b] {
                        0.0
                    } else {
                        let d = (cov[(a, a)] * cov[(b, b)]).sqrt();
                        if d > 0.0 { cov[(a, b)] / d } else { 0.0 }
                    }
                })
                .collect()
        })
        .collect();
    Stats { se, corr, worst }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight line y = a + b t with known noise: the standard errors are the textbook ones.
    #[test]
    fn a_line_fit_gives_the_textbook_standard_errors() {
        let t: Vec<f64> = (0..100).map(|i| f64::from(i) * 0.1).collect();
        let j = DMatrix::from_fn(100, 2, |r, c| if c == 0 { 1.0 } else { t[r] });
        let res: Vec<f64> = (0..100)
            .map(|i| if i % 2 == 0 { 0.5 } else { -0.5 })
            .collect();
        // Bounds ten wide: both are determined (an error of ~0.1 is a hundredth of that).
        let s = stats(&j, &res, &[10.0, 10.0]);
        let s2 = 25.0 / 98.0;
        let tm = t.iter().sum::<f64>() / 100.0;
        let sxx: f64 = t.iter().map(|v| (v - tm) * (v - tm)).sum();
        let se_b = (s2 / sxx).sqrt();
        let se_a = (s2 * (1.0 / 100.0 + tm * tm / sxx)).sqrt();
        assert!((s.se[1].unwrap() - se_b).abs() < 1e-12 * se_b.max(1.0));
        assert!((s.se[0].unwrap() - se_a).abs() < 1e-12);
        let rho = -tm / (tm * tm + sxx / 100.0).sqrt();
        assert!((s.corr[0][1] - rho).abs() < 1e-9, "{} {rho}", s.corr[0][1]);
        assert_eq!(s.worst, None);
    }

    #[test]
    fn a_parameter_the_residuals_do_not_see_is_named() {
        let j = DMatrix::from_fn(50, 2, |r, c| if c == 0 { 1.0 + r as f64 } else { 0.0 });
        let res = vec![0.1; 50];
        let s = stats(&j, &res, &[1.0, 1.0]);
        assert_eq!(s.worst, Some(1));
        assert!(s.se[0].is_some() && s.se[1].is_none());
    }
}
