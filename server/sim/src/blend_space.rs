//! Blend spaces: clips placed at points of a 1D or 2D parameter space (speed; direction and
//! speed), weighted by where the parameter is. Synchronised: every clip plays at the same
//! normalised phase, so feet stay in phase across clips of different lengths.

/// A blend space definition.
#[derive(Debug, Clone, PartialEq)]
pub struct BlendSpace {
    /// Name (scenarios refer to it).
    pub name: String,
    /// 1 or 2 parameters.
    pub dims: u8,
    /// (clip, position); for 1D only `x` is used.
    pub points: Vec<(u16, [f32; 2])>,
}

impl BlendSpace {
    /// Writes the weight of each point for parameter `p` into `out` (summing to 1).
    ///
    /// 1D: linear between the two neighbouring points (clamped at the ends). 2D: inverse
    /// squared distance weighting (a point the parameter sits on gets all the weight).
    pub fn weights(&self, p: [f32; 2], out: &mut Vec<f32>) {
        out.clear();
        out.resize(self.points.len(), 0.0);
        if self.points.is_empty() {
            return;
        }
        if self.dims == 1 {
            let x = if p[0].is_finite() { p[0] } else { 0.0 };
            // Points sorted by x at build time.
            let first = self.points[0].1[0];
            let last = self.points[self.points.len() - 1].1[0];
            if x <= first {
                out[0] = 1.0;
                return;
            }
            if x >= last {
                out[self.points.len() - 1] = 1.0;
                return;
            }
            for i in 0..self.points.len() - 1 {
                let (a, b) = (self.points[i].1[0], self.points[i + 1].1[0]);
                if x >= a && x <= b {
                    let s = if b > a { (x - a) / (b - a) } else { 0.0 };
                    out[i] = 1.0 - s;
                    out[i + 1] = s;
                    return;
                }
            }
            return;
        }
        let mut total = 0.0;
        for (i, (_, q)) in self.points.iter().enumerate() {
            let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
            if d2.is_nan() || d2 <= 1e-12 {
                out.fill(0.0);
                out[i] = 1.0;
                return;
            }
            out[i] = 1.0 / d2;
            total += out[i];
        }
        for w in out.iter_mut() {
            *w /= total;
        }
    }

    /// Sorts 1D points by position (done once when the space is defined).
    pub fn sorted(mut self) -> Self {
        if self.dims == 1 {
            self.points.sort_by(|a, b| a.1[0].total_cmp(&b.1[0]));
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_dimensional_weights_interpolate_neighbours() {
        let s = BlendSpace {
            name: "loco".into(),
            dims: 1,
            points: vec![(2, [4.0, 0.0]), (0, [0.0, 0.0]), (1, [1.5, 0.0])],
        }
        .sorted();
        let mut w = Vec::new();
        s.weights([0.75, 0.0], &mut w);
        assert_eq!(w, vec![0.5, 0.5, 0.0]);
        s.weights([9.0, 0.0], &mut w);
        assert_eq!(w, vec![0.0, 0.0, 1.0]);
        s.weights([-1.0, 0.0], &mut w);
        assert_eq!(w, vec![1.0, 0.0, 0.0]);
    }

    #[test]
    fn two_dimensional_weights_sum_to_one_and_hit_points_exactly() {
        let s = BlendSpace {
            name: "dir".into(),
            dims: 2,
            points: vec![
                (0, [0.0, 1.0]),
                (1, [1.0, 0.0]),
                (2, [0.0, -1.0]),
                (3, [-1.0, 0.0]),
            ],
        };
        let mut w = Vec::new();
        s.weights([0.3, 0.4], &mut w);
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(w[0] > w[2] && w[1] > w[3]);
        s.weights([1.0, 0.0], &mut w);
        assert_eq!(w, vec![0.0, 1.0, 0.0, 0.0]);
    }
}
