//! Live cleanup: a [`LiveFilter`] takes a take's poses one at a time as they are pushed and
//! gives each one's causal output at once (no output reads a later sample). Rotations are
//! filtered as rotation vectors about each joint's first pushed rotation, the root joint's
//! translation as a vector: the same space and the same bits as a [`crate::FilterStack`]
//! run with [`crate::Mode::Live`] over the samples so far.

use rigstream_anim::Transform;
use rigstream_anim::glam::{DQuat, DVec3, Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::MocapError;
use crate::butterworth::Butterworth;
use crate::one_euro::{OneEuro, OneEuroState};
use crate::rotation_space::{exp, nearest_branch};

/// The causal filter of a live take, as a push names it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LiveFilterSpec {
    /// Samples shown as pushed.
    None,
    /// A forward-only Butterworth low-pass: `cutoff_hz` 0.1..=0.45 × the push rate, `order`
    /// 2 or 4.
    Butterworth {
        /// The cut-off, Hz.
        cutoff_hz: f64,
        /// 2 or 4.
        order: u32,
    },
    /// The one-euro filter: `min_cutoff_hz` 0.01..=0.45 × the push rate, `beta` 0..=100.
    OneEuro {
        /// The cut-off at rest, Hz.
        min_cutoff_hz: f64,
        /// Cut-off rise per rad/s (or m/s).
        beta: f64,
    },
}

impl LiveFilterSpec {
    /// Every parameter checked for a take pushed at `rate_hz` (1..=1000), the error naming
    /// the parameter (`filter.cutoff_hz`).
    ///
    /// # Errors
    /// [`MocapError::BadParameter`].
    pub fn check(&self, rate_hz: f64) -> Result<(), MocapError> {
        check("rate_hz", rate_hz, 1.0, 1000.0)?;
        match *self {
            LiveFilterSpec::None => Ok(()),
            LiveFilterSpec::Butterworth { cutoff_hz, order } => {
                check("filter.cutoff_hz", cutoff_hz, 0.1, 0.45 * rate_hz)?;
                if order == 2 || order == 4 {
                    Ok(())
                } else {
                    Err(MocapError::BadParameter {
                        parameter: "filter.order".into(),
                        value: f64::from(order),
                        range: "2 or 4".into(),
                    })
                }
            }
            LiveFilterSpec::OneEuro {
                min_cutoff_hz,
                beta,
            } => {
                check("filter.min_cutoff_hz", min_cutoff_hz, 0.01, 0.45 * rate_hz)?;
                check("filter.beta", beta, 0.0, 100.0)
            }
        }
    }
}

fn check(parameter: &str, value: f64, lo: f64, hi: f64) -> Result<(), MocapError> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        return Ok(());
    }
    Err(MocapError::BadParameter {
        parameter: parameter.into(),
        value,
        range: format!("{lo}..={hi}"),
    })
}

/// What one vector channel (a joint's rotation vector, the root's translation) keeps
/// between samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Channel {
    /// Unfiltered.
    None,
    /// Butterworth sections' state, per axis.
    Butterworth([Vec<[f64; 2]>; 3]),
    /// One-euro state (none before the first sample).
    OneEuro(Option<OneEuroState>),
}

/// One joint's rotation stream: its reference (the first sample) and the last raw vector,
/// whose branch the next one follows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RotationStream {
    reference: DQuat,
    raw: DVec3,
    channel: Channel,
}

/// A live take's causal filter, sample by sample, with its state (saved with the world that
/// runs it, so a restore goes on with the same bits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveFilter {
    spec: LiveFilterSpec,
    rate_hz: f64,
    butterworth: Option<Butterworth>,
    rotations: Vec<RotationStream>,
    root: Channel,
}

impl LiveFilter {
    /// A filter for samples pushed at `rate_hz` (`spec` checked with
    /// [`LiveFilterSpec::check`] first).
    ///
    /// # Errors
    /// [`MocapError::BadParameter`].
    pub fn new(spec: LiveFilterSpec, rate_hz: f64) -> Result<Self, MocapError> {
        spec.check(rate_hz)?;
        let butterworth = match spec {
            LiveFilterSpec::Butterworth { cutoff_hz, order } => {
                Some(Butterworth::new(cutoff_hz, rate_hz, order))
            }
            _ => None,
        };
        Ok(Self {
            spec,
            rate_hz,
            butterworth,
            rotations: Vec::new(),
            root: Channel::None,
        })
    }

    /// The filter's parameters.
    pub fn spec(&self) -> LiveFilterSpec {
        self.spec
    }

    /// Every number the filter's next output depends on (each joint's reference and last
    /// raw vector, every channel's state), as bits in a fixed order: what a digest of the
    /// state covers.
    pub fn state_bits(&self, mut out: impl FnMut(u64)) {
        let (kind, a, b) = match self.spec {
            LiveFilterSpec::None => (0, 0.0, 0.0),
            LiveFilterSpec::Butterworth { cutoff_hz, order } => (1, cutoff_hz, f64::from(order)),
            LiveFilterSpec::OneEuro {
                min_cutoff_hz,
                beta,
            } => (2, min_cutoff_hz, beta),
        };
        for v in [kind, a.to_bits(), b.to_bits(), self.rate_hz.to_bits()] {
            out(v);
        }
        let channel = |c: &Channel, out: &mut dyn FnMut(u64)| match c {
            Channel::None => out(0),
            Channel::Butterworth(axes) => {
                for z in axes.iter().flatten() {
                    out(z[0].to_bits());
                    out(z[1].to_bits());
                }
            }
            Channel::OneEuro(None) => out(1),
            Channel::OneEuro(Some(s)) => {
                for v in s.prev.to_array().into_iter().chain(s.speed.to_array()) {
                    out(v.to_bits());
                }
            }
        };
        for r in &self.rotations {
            for v in r.reference.to_array().into_iter().chain(r.raw.to_array()) {
                out(v.to_bits());
            }
            channel(&r.channel, &mut out);
        }
        channel(&self.root, &mut out);
    }

    fn fresh_channel(&self) -> Channel {
        match self.spec {
            LiveFilterSpec::None => Channel::None,
            LiveFilterSpec::Butterworth { .. } => Channel::Butterworth(Default::default()),
            LiveFilterSpec::OneEuro { .. } => Channel::OneEuro(None),
        }
    }

    /// One vector through `channel`.
    fn filter(&self, channel: &mut Channel, v: DVec3) -> DVec3 {
        match channel {
            Channel::None => v,
            Channel::Butterworth(z) => {
                let bw = self.butterworth.as_ref().expect("a Butterworth spec");
                DVec3::new(
                    bw.stream(&mut z[0], v.x),
                    bw.stream(&mut z[1], v.y),
                    bw.stream(&mut z[2], v.z),
                )
            }
            Channel::OneEuro(state) => {
                let LiveFilterSpec::OneEuro {
                    min_cutoff_hz,
                    beta,
                } = self.spec
                else {
                    return v;
                };
                let oe = OneEuro {
                    min_cutoff_hz,
                    beta,
                    d_cutoff_hz: 1.0,
                };
                match state {
                    None => {
                        *state = Some(OneEuroState {
                            prev: v,
                            speed: DVec3::ZERO,
                        });
                        v
                    }
                    Some(s) => oe.step(s, v, self.rate_hz),
                }
            }
        }
    }

    /// One pushed sample (a unit rotation per joint of `pose`, and the root joint's
    /// translation when it has one) filtered into `pose`: each joint's rotation, and
    /// `pose[root]`'s translation. The joint count is fixed by the first sample.
    ///
    /// # Errors
    /// [`MocapError::BadParameter`] for a sample whose joint count differs from the first.
    pub fn push(
        &mut self,
        rotations: &[Quat],
        root: Option<(usize, Vec3)>,
        pose: &mut [Transform],
    ) -> Result<(), MocapError> {
        if self.rotations.is_empty() {
            self.rotations = rotations
                .iter()
                .map(|q| RotationStream {
                    reference: q.as_dquat(),
                    raw: DVec3::ZERO,
                    channel: self.fresh_channel(),
                })
                .collect();
            self.root = self.fresh_channel();
        }
        if rotations.len() != self.rotations.len() || pose.len() < rotations.len() {
            return Err(MocapError::BadParameter {
                parameter: "rotations".into(),
                value: rotations.len() as f64,
                range: format!("{} joints, as the first sample", self.rotations.len()),
            });
        }
        let mut streams = std::mem::take(&mut self.rotations);
        for ((s, q), t) in streams.iter_mut().zip(rotations).zip(pose.iter_mut()) {
            s.raw = nearest_branch(s.reference.inverse() * q.as_dquat(), s.raw);
            let v = self.filter(&mut s.channel, s.raw);
            t.rotation = (s.reference * exp(v)).normalize().as_quat();
        }
        self.rotations = streams;
        if let Some((j, p)) = root
            && let Some(t) = pose.get_mut(j)
        {
            let mut channel = std::mem::replace(&mut self.root, Channel::None);
            let v = self.filter(&mut channel, p.as_dvec3());
            self.root = channel;
            t.translation = Vec3::new(v.x as f32, v.y as f32, v.z as f32);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_out_of_range_are_named() {
        let bad = LiveFilterSpec::Butterworth {
            cutoff_hz: 90.0,
            order: 2,
        };
        let e = bad.check(120.0).unwrap_err().to_string();
        assert!(e.contains("filter.cutoff_hz"), "{e}");
        let e = LiveFilterSpec::None.check(0.0).unwrap_err().to_string();
        assert!(e.contains("rate_hz"), "{e}");
        let e = LiveFilterSpec::OneEuro {
            min_cutoff_hz: 1.0,
            beta: f64::NAN,
        }
        .check(120.0)
        .unwrap_err()
        .to_string();
        assert!(e.contains("filter.beta"), "{e}");
    }

    #[test]
    fn a_changed_joint_count_is_refused() {
        let mut f = LiveFilter::new(LiveFilterSpec::None, 120.0).unwrap();
        let mut pose = vec![Transform::IDENTITY; 3];
        f.push(&[Quat::IDENTITY; 3], None, &mut pose).unwrap();
        assert!(f.push(&[Quat::IDENTITY; 2], None, &mut pose).is_err());
    }
}
