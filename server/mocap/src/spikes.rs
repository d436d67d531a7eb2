//! Spike and pop removal: a Hampel test on each joint's rotation vectors (and moving
//! joints' translations) against a robust local prediction. Each frame is predicted from the
//! frames beside it without itself: offline the median over `k = 1..=half_window` of the
//! midpoints `(x[t−k] + x[t+k]) / 2`, live the median of the extrapolations
//! `2·x[t−k] − x[t−2k]`, so a pop spoils one candidate, not the prediction, and a smooth
//! trend predicts itself. A frame whose distance from its prediction exceeds a floor and
//! `threshold_sigma` robust deviations (1.4826 × the median absolute residual over the
//! window) is a spike. Offline, spikes are replaced by the straight line between the nearest
//! good frames on each side; live, by the last good value.

use rigstream_anim::glam::DVec3;

/// The test's parameters.
#[derive(Debug, Clone, Copy)]
pub struct Hampel {
    /// Frames each side of the tested one (offline) or before it (live).
    pub half_window: usize,
    /// Robust deviations from the prediction past which a frame is a spike.
    pub threshold_sigma: f64,
    /// The smallest distance from the prediction that counts (radians, or metres for
    /// translations), so a still joint's tiny noise is never "a spike".
    pub floor: f64,
}

impl Hampel {
    /// The prediction of frame `t` from its neighbours, or `None` near the ends.
    fn predict(&self, x: &[DVec3], t: usize, causal: bool) -> Option<DVec3> {
        let h = self.half_window.max(1);
        let candidates: Vec<DVec3> = (1..=h)
            .filter_map(|k| {
                if causal {
                    Some(2.0 * x[t.checked_sub(k)?] - x[t.checked_sub(2 * k)?])
                } else {
                    Some(0.5 * (x[t.checked_sub(k)?] + *x.get(t + k)?))
                }
            })
            .collect();
        if candidates.is_empty() {
            return None;
        }
        Some(DVec3::new(
            median(candidates.iter().map(|v| v.x)),
            median(candidates.iter().map(|v| v.y)),
            median(candidates.iter().map(|v| v.z)),
        ))
    }

    /// Which frames of `x` are spikes. `causal`: predictions and the deviation read only
    /// frames before the tested one.
    pub fn spikes(&self, x: &[DVec3], causal: bool) -> Vec<bool> {
        let n = x.len();
        let h = self.half_window.max(1);
        let residual: Vec<Option<f64>> = (0..n)
            .map(|t| self.predict(x, t, causal).map(|p| (x[t] - p).length()))
            .collect();
        (0..n)
            .map(|t| {
                let Some(r) = residual[t] else { return false };
                let (lo, hi) = if causal {
                    (t.saturating_sub(2 * h), t)
                } else {
                    (t.saturating_sub(h), (t + h + 1).min(n))
                };
                let spread = median(residual[lo..hi].iter().flatten().copied());
                r > self.floor && r > self.threshold_sigma * 1.4826 * spread
            })
            .collect()
    }

    /// Replaces the spikes of `x` in place; how many there were.
    pub fn remove(&self, x: &mut [DVec3], causal: bool) -> usize {
        let bad = self.spikes(x, causal);
        let count = bad.iter().filter(|b| **b).count();
        if causal {
            for t in 1..x.len() {
                if bad[t] {
                    x[t] = x[t - 1];
                }
            }
            return count;
        }
        let good: Vec<usize> = (0..x.len()).filter(|&t| !bad[t]).collect();
        if good.is_empty() {
            return 0;
        }
        for t in (0..x.len()).filter(|&t| bad[t]) {
            let after = good.partition_point(|&g| g < t);
            let (a, b) = (
                good.get(after.wrapping_sub(1)).copied(),
                good.get(after).copied(),
            );
            x[t] = match (a, b) {
                (Some(a), Some(b)) => x[a].lerp(x[b], (t - a) as f64 / (b - a) as f64),
                (Some(a), None) => x[a],
                (None, Some(b)) => x[b],
                (None, None) => x[t],
            };
        }
        count
    }
}

/// The median of `values` (the mean of the middle two for an even count).
fn median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_one_frame_pop_is_found_and_bridged_and_a_smooth_signal_is_left_alone() {
        let mut x: Vec<DVec3> = (0..100)
            .map(|i| DVec3::new((i as f64 * 0.1).sin(), 0.0, 0.0))
            .collect();
        let clean = x.clone();
        x[40].y = 0.8;
        let h = Hampel {
            half_window: 3,
            threshold_sigma: 4.0,
            floor: 0.05,
        };
        assert_eq!(h.remove(&mut x, false), 1);
        assert!((x[40] - clean[40]).length() < 0.01);
        let mut smooth = clean.clone();
        assert_eq!(h.remove(&mut smooth, false), 0);
        assert_eq!(smooth, clean);
    }
}
