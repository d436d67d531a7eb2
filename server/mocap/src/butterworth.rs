//! Butterworth low-pass filters as cascaded biquads (bilinear transform, pre-warped cut-off):
//! causal (one forward pass, for live takes) and zero-phase (forward then backward over the
//! take with odd-reflected ends, for offline cleanup: no lag, the magnitude response squared).

/// One second-order section, transposed direct form II.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    /// A low-pass section with quality `q` at `k = tan(π·fc/fs)`.
    fn lowpass(k: f64, q: f64) -> Self {
        let norm = 1.0 / (1.0 + k / q + k * k);
        let b0 = k * k * norm;
        Self {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
        }
    }

    /// The state that holds the output at `x0` for an input held at `x0` (unit DC gain).
    fn steady(&self, x0: f64) -> [f64; 2] {
        let z2 = (self.b[2] - self.a[1]) * x0;
        [(self.b[1] - self.a[0]) * x0 + z2, z2]
    }

    /// Filters `x` in place, starting from the steady state of its first value.
    fn run(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let mut z = self.steady(x0);
        for v in x.iter_mut() {
            *v = self.step(&mut z, *v);
        }
    }

    /// One sample through the section with state `z`.
    fn step(&self, z: &mut [f64; 2], input: f64) -> f64 {
        let y = self.b[0] * input + z[0];
        z[0] = self.b[1] * input - self.a[0] * y + z[1];
        z[1] = self.b[2] * input - self.a[1] * y;
        y
    }
}

/// A Butterworth low-pass of order 2 or 4.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Butterworth {
    sections: Vec<Biquad>,
    /// Samples each end is padded with for the zero-phase pass.
    pad: usize,
}

impl Butterworth {
    /// The filter for cut-off `cutoff_hz` at sample rate `rate_hz` (`cutoff_hz` below
    /// 0.45 × `rate_hz`; `order` 2 or 4, any other is taken as 2).
    pub fn new(cutoff_hz: f64, rate_hz: f64, order: u32) -> Self {
        let k = (std::f64::consts::PI * cutoff_hz / rate_hz).tan();
        let qs: &[f64] = if order == 4 {
            &[0.541_196_100_146_197, 1.306_562_964_876_376_5]
        } else {
            &[std::f64::consts::FRAC_1_SQRT_2]
        };
        Self {
            sections: qs.iter().map(|&q| Biquad::lowpass(k, q)).collect(),
            // Two periods of the cut-off: the ends' transients die out inside the padding.
            pad: (2.0 * rate_hz / cutoff_hz).ceil() as usize,
        }
    }

    /// One forward pass (output `t` depends on inputs up to `t` only).
    pub fn causal(&self, x: &mut [f64]) {
        for s in &self.sections {
            s.run(x);
        }
    }

    /// One sample of a causal stream whose state is `z` (one pair per section; empty
    /// before the first sample, which starts each section at its steady state as
    /// [`Butterworth::causal`] does). A stream of samples gives [`Butterworth::causal`]'s
    /// bits over the same samples.
    pub fn stream(&self, z: &mut Vec<[f64; 2]>, x: f64) -> f64 {
        let first = z.is_empty();
        let mut v = x;
        for (i, s) in self.sections.iter().enumerate() {
            if first {
                z.push(s.steady(v));
            }
            v = s.step(&mut z[i], v);
        }
        v
    }

    /// Forward and backward over `x` padded at each end with its odd reflection
    /// (`2·x₀ − x_k`), so the ends keep their level and slope. No phase lag.
    pub fn zero_phase(&self, x: &mut [f64]) {
        let n = x.len();
        if n < 2 {
            return;
        }
        let pad = self.pad.min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        ext.extend((1..=pad).rev().map(|k| 2.0 * x[0] - x[k]));
        ext.extend_from_slice(x);
        ext.extend((1..=pad).map(|k| 2.0 * x[n - 1] - x[n - 1 - k]));
        self.causal(&mut ext);
        ext.reverse();
        self.causal(&mut ext);
        ext.reverse();
        x.copy_from_slice(&ext[pad..pad + n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(hz: f64, rate: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (std::f64::consts::TAU * hz * i as f64 / rate).sin())
            .collect()
    }

    #[test]
    fn a_stream_gives_the_causal_passs_bits() {
        let f = Butterworth::new(6.0, 120.0, 4);
        let x: Vec<f64> = (0..300)
            .map(|i| (i as f64 * 0.07).sin() + 0.1 * ((i * 7919) % 13) as f64)
            .collect();
        let mut batch = x.clone();
        f.causal(&mut batch);
        let mut z = Vec::new();
        let streamed: Vec<f64> = x.iter().map(|&v| f.stream(&mut z, v)).collect();
        assert_eq!(streamed, batch);
    }

    #[test]
    fn passes_dc_and_the_band_and_stops_above_the_cutoff() {
        let f = Butterworth::new(6.0, 120.0, 2);
        let mut dc = vec![3.5; 200];
        f.causal(&mut dc);
        assert!(
            dc.iter().all(|v| (v - 3.5).abs() < 1e-9),
            "a held input is held"
        );
        let amp = |x: &[f64]| x[240..960].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut low = sine(1.0, 120.0, 1200);
        f.zero_phase(&mut low);
        let mut high = sine(30.0, 120.0, 1200);
        f.zero_phase(&mut high);
        assert!(amp(&low) > 0.99, "1 Hz keeps {}", amp(&low));
        assert!(amp(&high) < 0.01, "30 Hz keeps {}", amp(&high));
    }
}
