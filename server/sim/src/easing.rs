//! Easing curves for fades and ramps: the standard Penner set (in, out, in-out of quad,
//! cubic, quart, quint, sine, expo, circ, back, elastic, bounce), linear and smoothstep.
//! Every curve maps 0 → 0 and 1 → 1; inputs are clamped to [0, 1].

use std::f32::consts::PI;

/// An easing curve.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[allow(missing_docs)] // the names are the curves
pub enum Easing {
    #[default]
    Linear,
    Smoothstep,
    QuadIn,
    QuadOut,
    QuadInOut,
    CubicIn,
    CubicOut,
    CubicInOut,
    QuartIn,
    QuartOut,
    QuartInOut,
    QuintIn,
    QuintOut,
    QuintInOut,
    SineIn,
    SineOut,
    SineInOut,
    ExpoIn,
    ExpoOut,
    ExpoInOut,
    CircIn,
    CircOut,
    CircInOut,
    BackIn,
    BackOut,
    BackInOut,
    ElasticIn,
    ElasticOut,
    ElasticInOut,
    BounceIn,
    BounceOut,
    BounceInOut,
}

const NAMES: [(Easing, &str); 32] = [
    (Easing::Linear, "linear"),
    (Easing::Smoothstep, "smoothstep"),
    (Easing::QuadIn, "quad_in"),
    (Easing::QuadOut, "quad_out"),
    (Easing::QuadInOut, "quad_in_out"),
    (Easing::CubicIn, "cubic_in"),
    (Easing::CubicOut, "cubic_out"),
    (Easing::CubicInOut, "cubic_in_out"),
    (Easing::QuartIn, "quart_in"),
    (Easing::QuartOut, "quart_out"),
    (Easing::QuartInOut, "quart_in_out"),
    (Easing::QuintIn, "quint_in"),
    (Easing::QuintOut, "quint_out"),
    (Easing::QuintInOut, "quint_in_out"),
    (Easing::SineIn, "sine_in"),
    (Easing::SineOut, "sine_out"),
    (Easing::SineInOut, "sine_in_out"),
    (Easing::ExpoIn, "expo_in"),
    (Easing::ExpoOut, "expo_out"),
    (Easing::ExpoInOut, "expo_in_out"),
    (Easing::CircIn, "circ_in"),
    (Easing::CircOut, "circ_out"),
    (Easing::CircInOut, "circ_in_out"),
    (Easing::BackIn, "back_in"),
    (Easing::BackOut, "back_out"),
    (Easing::BackInOut, "back_in_out"),
    (Easing::ElasticIn, "elastic_in"),
    (Easing::ElasticOut, "elastic_out"),
    (Easing::ElasticInOut, "elastic_in_out"),
    (Easing::BounceIn, "bounce_in"),
    (Easing::BounceOut, "bounce_out"),
    (Easing::BounceInOut, "bounce_in_out"),
];

fn bounce_out(t: f32) -> f32 {
    const N: f32 = 7.5625;
    const D: f32 = 2.75;
    if t < 1.0 / D {
        N * t * t
    } else if t < 2.0 / D {
        let t = t - 1.5 / D;
        N * t * t + 0.75
    } else if t < 2.5 / D {
        let t = t - 2.25 / D;
        N * t * t + 0.9375
    } else {
        let t = t - 2.625 / D;
        N * t * t + 0.984375
    }
}

impl Easing {
    /// Every curve.
    pub const ALL: [Easing; 32] = {
        let mut all = [Easing::Linear; 32];
        let mut i = 0;
        while i < 32 {
            all[i] = NAMES[i].0;
            i += 1;
        }
        all
    };

    /// The curve's scenario name (`quad_in_out`, `smoothstep`, …).
    pub fn name(self) -> &'static str {
        NAMES
            .iter()
            .find(|(e, _)| *e == self)
            .map_or("linear", |(_, n)| n)
    }

    /// Parses a scenario name.
    pub fn from_name(name: &str) -> Option<Self> {
        NAMES.iter().find(|(_, n)| *n == name).map(|(e, _)| *e)
    }

    /// Whether the curve leaves [0, 1] between its ends (back and elastic overshoot).
    pub fn overshoots(self) -> bool {
        matches!(
            self,
            Easing::BackIn
                | Easing::BackOut
                | Easing::BackInOut
                | Easing::ElasticIn
                | Easing::ElasticOut
                | Easing::ElasticInOut
        )
    }

    /// Whether the curve is monotonic (all but back, elastic and bounce).
    pub fn is_monotonic(self) -> bool {
        !self.overshoots()
            && !matches!(
                self,
                Easing::BounceIn | Easing::BounceOut | Easing::BounceInOut
            )
    }

    /// The eased value of `t` (clamped to [0, 1]; NaN counts as 0).
    pub fn apply(self, t: f32) -> f32 {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        if t == 0.0 || t == 1.0 {
            return t;
        }
        const C1: f32 = 1.70158;
        const C2: f32 = C1 * 1.525;
        const C3: f32 = C1 + 1.0;
        const C4: f32 = 2.0 * PI / 3.0;
        const C5: f32 = 2.0 * PI / 4.5;
        let in_out = |f: fn(f32) -> f32| {
            if t < 0.5 {
                f(2.0 * t) / 2.0
            } else {
                1.0 - f(2.0 - 2.0 * t) / 2.0
            }
        };
        match self {
            Easing::Linear => t,
            Easing::Smoothstep => t * t * (3.0 - 2.0 * t),
            Easing::QuadIn => t * t,
            Easing::QuadOut => 1.0 - (1.0 - t) * (1.0 - t),
            Easing::QuadInOut => in_out(|x| x * x),
            Easing::CubicIn => t * t * t,
            Easing::CubicOut => 1.0 - (1.0 - t).powi(3),
            Easing::CubicInOut => in_out(|x| x * x * x),
            Easing::QuartIn => t.powi(4),
            Easing::QuartOut => 1.0 - (1.0 - t).powi(4),
            Easing::QuartInOut => in_out(|x| x.powi(4)),
            Easing::QuintIn => t.powi(5),
            Easing::QuintOut => 1.0 - (1.0 - t).powi(5),
            Easing::QuintInOut => in_out(|x| x.powi(5)),
            Easing::SineIn => 1.0 - (t * PI / 2.0).cos(),
            Easing::SineOut => (t * PI / 2.0).sin(),
            Easing::SineInOut => -((PI * t).cos() - 1.0) / 2.0,
            Easing::ExpoIn => 2f32.powf(10.0 * t - 10.0),
            Easing::ExpoOut => 1.0 - 2f32.powf(-10.0 * t),
            Easing::ExpoInOut => in_out(|x| 2f32.powf(10.0 * x - 10.0)),
            Easing::CircIn => 1.0 - (1.0 - t * t).max(0.0).sqrt(),
            Easing::CircOut => (1.0 - (t - 1.0) * (t - 1.0)).max(0.0).sqrt(),
            Easing::CircInOut => in_out(|x| 1.0 - (1.0 - x * x).max(0.0).sqrt()),
            Easing::BackIn => C3 * t * t * t - C1 * t * t,
            Easing::BackOut => 1.0 + C3 * (t - 1.0).powi(3) + C1 * (t - 1.0).powi(2),
            Easing::BackInOut => in_out(|x| (C2 + 1.0) * x * x * x - C2 * x * x),
            Easing::ElasticIn => -(2f32.powf(10.0 * t - 10.0)) * ((t * 10.0 - 10.75) * C4).sin(),
            Easing::ElasticOut => 2f32.powf(-10.0 * t) * ((t * 10.0 - 0.75) * C4).sin() + 1.0,
            Easing::ElasticInOut => {
                if t < 0.5 {
                    -(2f32.powf(20.0 * t - 10.0) * ((20.0 * t - 11.125) * C5).sin()) / 2.0
                } else {
                    2f32.powf(-20.0 * t + 10.0) * ((20.0 * t - 11.125) * C5).sin() / 2.0 + 1.0
                }
            }
            Easing::BounceIn => 1.0 - bounce_out(1.0 - t),
            Easing::BounceOut => bounce_out(t),
            Easing::BounceInOut => {
                if t < 0.5 {
                    (1.0 - bounce_out(1.0 - 2.0 * t)) / 2.0
                } else {
                    (1.0 + bounce_out(2.0 * t - 1.0)) / 2.0
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_curve_starts_at_0_and_ends_at_1() {
        for e in Easing::ALL {
            assert_eq!(e.apply(0.0), 0.0, "{}", e.name());
            assert_eq!(e.apply(1.0), 1.0, "{}", e.name());
            // Continuity at the ends: close to them just inside.
            assert!(
                e.apply(1e-5).abs() < 0.01,
                "{} near 0: {}",
                e.name(),
                e.apply(1e-5)
            );
            assert!(
                (e.apply(1.0 - 1e-5) - 1.0).abs() < 0.01,
                "{} near 1",
                e.name()
            );
            assert_eq!(e.apply(-3.0), 0.0);
            assert_eq!(e.apply(7.0), 1.0);
            assert_eq!(e.apply(f32::NAN), 0.0);
            assert_eq!(Easing::from_name(e.name()), Some(e));
        }
    }

    #[test]
    fn monotonic_curves_never_go_back_and_stay_in_range() {
        for e in Easing::ALL.into_iter().filter(|e| e.is_monotonic()) {
            let mut last = 0.0;
            for i in 0..=1000 {
                let v = e.apply(i as f32 / 1000.0);
                assert!(
                    v >= last - 1e-6,
                    "{} decreases at {i}: {v} < {last}",
                    e.name()
                );
                assert!((0.0..=1.0).contains(&v), "{} leaves [0,1]: {v}", e.name());
                last = v;
            }
        }
    }

    #[test]
    fn back_and_elastic_overshoot_bounce_stays_in_range() {
        let min = |e: Easing| {
            (0..=1000)
                .map(|i| e.apply(i as f32 / 1000.0))
                .fold(f32::MAX, f32::min)
        };
        let max = |e: Easing| {
            (0..=1000)
                .map(|i| e.apply(i as f32 / 1000.0))
                .fold(f32::MIN, f32::max)
        };
        assert!(min(Easing::BackIn) < -0.05);
        assert!(max(Easing::BackOut) > 1.05);
        assert!(max(Easing::ElasticOut) > 1.05);
        assert!(min(Easing::ElasticIn) < -0.05);
        for e in [Easing::BounceIn, Easing::BounceOut, Easing::BounceInOut] {
            assert!(min(e) >= -1e-6 && max(e) <= 1.0 + 1e-6, "{}", e.name());
        }
        assert!((Easing::QuadInOut.apply(0.5) - 0.5).abs() < 1e-6);
        assert!((Easing::Smoothstep.apply(0.25) - 0.15625).abs() < 1e-6);
    }
}
