//! Least squares: the slope of a series, and a linear fit of three regressors (the soak's
//! database growth against journaled commands, uploaded bytes and ticks).

/// The least-squares slope of `points` (y per unit of x); NaN with fewer than two distinct x.
pub fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), &(x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    if sxx > 0.0 { sxy / sxx } else { f64::NAN }
}

/// One sample of the database fit: the regressors (journaled, new upload bytes, ticks) and
/// the bytes in use.
pub type Row = ([f64; 3], f64);

/// Ordinary least squares of `y = c + Σ βᵢ·xᵢ` for three regressors, on centred and scaled
/// columns (so the normal equations stay well conditioned), solved by Gaussian elimination
/// with partial pivoting; None when a column is constant or the system is singular.
pub fn least_squares(rows: &[Row]) -> Option<[f64; 3]> {
    let n = rows.len() as f64;
    if rows.len() < 5 {
        return None;
    }
    let mean = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).sum::<f64>() / n;
    let mx = [0, 1, 2].map(|j| mean(&|r| r.0[j]));
    let my = mean(&|r| r.1);
    let sd = [0, 1, 2].map(|j| (mean(&|r| (r.0[j] - mx[j]).powi(2))).sqrt());
    if sd.iter().any(|&s| s <= 0.0) {
        return None;
    }
    // The normal equations [XᵀX | Xᵀy] of the standardised columns.
    let mut m = [[0.0f64; 4]; 3];
    for r in rows {
        let z = [0, 1, 2].map(|j| (r.0[j] - mx[j]) / sd[j]);
        for (mi, zi) in m.iter_mut().zip(z) {
            for (mij, zj) in mi.iter_mut().zip(z) {
                *mij += zi * zj;
            }
            mi[3] += zi * (r.1 - my);
        }
    }
    for col in 0..3 {
        let pivot = (col..3).max_by(|&a, &b| m[a][col].abs().total_cmp(&m[b][col].abs()))?;
        m.swap(col, pivot);
        let p = m[col];
        if p[col].abs() < 1e-9 * n {
            return None;
        }
        for (row, mr) in m.iter_mut().enumerate() {
            if row != col {
                let f = mr[col] / p[col];
                for (a, b) in mr.iter_mut().zip(p).skip(col) {
                    *a -= f * b;
                }
            }
        }
    }
    Some([0, 1, 2].map(|j| m[j][3] / m[j][j] / sd[j]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_slope_of_a_line_is_its_gradient_and_of_a_point_nan() {
        let line: Vec<(f64, f64)> = (0..10)
            .map(|i| (f64::from(i), 3.0 + 0.5 * f64::from(i)))
            .collect();
        assert!((slope(&line) - 0.5).abs() < 1e-12);
        assert!(slope(&[(1.0, 2.0)]).is_nan());
        let flat: Vec<(f64, f64)> = (0..10).map(|i| (f64::from(i), 7.0)).collect();
        assert_eq!(slope(&flat), 0.0);
    }

    #[test]
    fn the_database_fit_recovers_bytes_per_command_upload_and_tick() {
        // 300 bytes a command, 0.1 a new upload byte, 2 a tick, on a schedule with quiet
        // stretches (no commands) and uploads now and then.
        let mut rows = Vec::new();
        let (mut commands, mut uploaded) = (0.0, 0.0);
        for i in 0..200 {
            let ticks = f64::from(i) * 300.0;
            if i % 4 != 3 {
                commands += 50.0;
            }
            if i % 7 == 0 {
                uploaded += 4000.0;
            }
            let y = 1e5 + 300.0 * commands + 0.1 * uploaded + 2.0 * ticks;
            rows.push(([commands, uploaded, ticks], y));
        }
        let [a, b, r] = least_squares(&rows).unwrap();
        assert!((a - 300.0).abs() < 1e-6, "{a}");
        assert!((b - 0.1).abs() < 1e-9, "{b}");
        assert!((r - 2.0).abs() < 1e-9, "{r}");
        // Nothing uploaded: the uploads' column is constant and the fit says it cannot tell.
        let none: Vec<Row> = rows.iter().map(|r| ([r.0[0], 0.0, r.0[2]], r.1)).collect();
        assert!(least_squares(&none).is_none());
    }
}
