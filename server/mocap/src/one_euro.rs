//! The one-euro filter (Casiez, Roussel and Vogel, CHI 2012) on vectors: a low-pass whose
//! cut-off rises with the signal's speed, so slow motion loses its jitter and fast motion
//! keeps up. Causal by construction: each output reads only the inputs so far.

use rigstream_anim::glam::DVec3;

/// The filter's parameters.
#[derive(Debug, Clone, Copy)]
pub struct OneEuro {
    /// The cut-off at rest, Hz.
    pub min_cutoff_hz: f64,
    /// How much the cut-off rises per unit of speed (per unit/s of the signal).
    pub beta: f64,
    /// The cut-off of the speed estimate, Hz.
    pub d_cutoff_hz: f64,
}

/// The smoothing factor of a one-pole low-pass at `cutoff` for samples `dt` apart.
fn alpha(cutoff: f64, dt: f64) -> f64 {
    let tau = 1.0 / (std::f64::consts::TAU * cutoff);
    1.0 / (1.0 + tau / dt)
}

/// A one-euro stream's state: the last output and the speed estimate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OneEuroState {
    /// The last output.
    pub prev: DVec3,
    /// The filtered speed, units per second.
    pub speed: DVec3,
}

impl OneEuro {
    /// Filters `x` (samples `1 / rate_hz` apart) in place.
    pub fn run(&self, x: &mut [DVec3], rate_hz: f64) {
        let Some(&first) = x.first() else { return };
        let mut state = OneEuroState {
            prev: first,
            speed: DVec3::ZERO,
        };
        for v in x.iter_mut().skip(1) {
            *v = self.step(&mut state, *v, rate_hz);
        }
    }

    /// One sample after the first (which starts `state` at itself, speed zero): the
    /// output, as [`OneEuro::run`] computes it.
    pub fn step(&self, state: &mut OneEuroState, raw: DVec3, rate_hz: f64) -> DVec3 {
        let dt = 1.0 / rate_hz;
        let d = (raw - state.prev) / dt;
        state.speed += (d - state.speed) * alpha(self.d_cutoff_hz, dt);
        let cutoff = self.min_cutoff_hz + self.beta * state.speed.length();
        state.prev += (raw - state.prev) * alpha(cutoff, dt);
        state.prev
    }
}
