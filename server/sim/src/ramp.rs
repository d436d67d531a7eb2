//! A value moving from one number to another over a duration along an easing curve: fades,
//! layer weight ramps and morph weight ramps.

use crate::easing::Easing;

/// An eased transition between two values.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ramp {
    /// Value at the start.
    pub from: f32,
    /// Value at the end.
    pub to: f32,
    /// Seconds since the start.
    pub elapsed: f32,
    /// Length in seconds (0: already at `to`).
    pub duration: f32,
    /// Curve.
    pub easing: Easing,
}

impl Ramp {
    /// A ramp that is already at `value`.
    pub fn constant(value: f32) -> Self {
        Self {
            from: value,
            to: value,
            elapsed: 0.0,
            duration: 0.0,
            easing: Easing::Linear,
        }
    }

    /// A ramp from the current value of `self` to `to`.
    pub fn retarget(&self, to: f32, duration: f32, easing: Easing) -> Self {
        Self {
            from: self.value(),
            to,
            elapsed: 0.0,
            duration,
            easing,
        }
    }

    /// The current value.
    pub fn value(&self) -> f32 {
        if self.duration <= 0.0 || self.elapsed >= self.duration {
            self.to
        } else {
            self.from + (self.to - self.from) * self.easing.apply(self.elapsed / self.duration)
        }
    }

    /// Whether the ramp has arrived.
    pub fn done(&self) -> bool {
        self.duration <= 0.0 || self.elapsed >= self.duration
    }

    /// Advances by `dt`; returns the fraction of `dt` at which the ramp arrived, when it
    /// arrived during this step.
    pub fn advance(&mut self, dt: f32) -> Option<f32> {
        if self.done() {
            return None;
        }
        let before = self.elapsed;
        self.elapsed += dt;
        (self.elapsed >= self.duration).then(|| ((self.duration - before) / dt).clamp(0.0, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramps_arrive_once_at_the_right_fraction() {
        let mut r = Ramp::constant(0.0).retarget(1.0, 0.25, Easing::Linear);
        assert_eq!(r.value(), 0.0);
        assert_eq!(r.advance(0.1), None);
        assert!((r.value() - 0.4).abs() < 1e-6);
        assert_eq!(r.advance(0.1), None);
        let f = r.advance(0.1).unwrap();
        assert!(
            (f - 0.5).abs() < 1e-5,
            "arrived half way through the third step: {f}"
        );
        assert_eq!(r.value(), 1.0);
        assert_eq!(r.advance(0.1), None, "only once");
    }
}
