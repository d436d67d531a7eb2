//! The decoder of one chain: applies keyframes and deltas and dequantises the pose.

use std::sync::Arc;

use rigstream_anim::Transform;
use rigstream_anim::glam::{Quat, Vec3};

use crate::CodecError;
use crate::bits::BitReader;
use crate::bytes::ByteReader;
use crate::layout::{Layout, Profile};
use crate::quant::{FINE_BITS, dequantise_linear, dequantise_rotation};
use crate::range::RangeReader;
use crate::state::{
    ChannelMap, FRAME_VERSION, FrameKind, MAX_FRAME_BYTES, State, groups, read_delta,
    read_keyframe, wire,
};

/// A decoded pose: what a client skins with.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedPose {
    /// The character's world transform.
    pub world: Transform,
    /// Local joint transforms.
    pub local: Vec<Transform>,
    /// Morph weights.
    pub morph: Vec<f32>,
    /// Ragdoll/physics blend weight (0 when the layout does not code it).
    pub physics: f32,
}

impl DecodedPose {
    /// A pose with the layout's sizes, at its defaults.
    pub fn new(layout: &Layout) -> Self {
        Self {
            world: layout.nodes[0].default,
            local: layout.nodes[1..].iter().map(|n| n.default).collect(),
            morph: layout.morph_defaults.clone(),
            physics: 0.0,
        }
    }
}

/// Decodes the frames of one chain.
#[derive(Debug, Clone)]
pub struct Decoder {
    layout: Arc<Layout>,
    map: ChannelMap,
    groups: Vec<(u32, u8, Option<u16>)>,
    state: State,
    next: State,
    tick: Option<u64>,
}

impl Decoder {
    /// A decoder waiting for its first keyframe.
    pub fn new(layout: Arc<Layout>) -> Self {
        let map = ChannelMap::new(&layout);
        let state = State::new(&layout, &map);
        Self {
            groups: groups(&layout, &map),
            next: state.clone(),
            state,
            tick: None,
            layout,
            map,
        }
    }

    /// The layout.
    pub fn layout(&self) -> &Arc<Layout> {
        &self.layout
    }

    /// The tick of the frame the decoder holds.
    pub fn tick(&self) -> Option<u64> {
        self.tick
    }

    /// Applies the frame for `tick`. A keyframe (or raw frame) replaces the state; a delta
    /// must be based on the tick the decoder holds.
    ///
    /// # Errors
    /// [`CodecError::Truncated`], [`CodecError::Malformed`], [`CodecError::LimitExceeded`],
    /// [`CodecError::UnsupportedVersion`] for bad bytes; [`CodecError::OutOfSequence`] for a
    /// delta that does not follow the held frame. On error the held frame is unchanged.
    pub fn decode(&mut self, tick: u64, frame: &[u8]) -> Result<FrameKind, CodecError> {
        if frame.len() > MAX_FRAME_BYTES {
            return Err(CodecError::LimitExceeded {
                what: "frame size in bytes",
                got: frame.len() as u64,
                max: MAX_FRAME_BYTES as u64,
            });
        }
        let mut br = ByteReader::new(frame);
        let head = br.u8("frame header")?;
        let (version, kind) = (head >> 4, head & 0x0f);
        if version == 0 || version > FRAME_VERSION {
            return Err(CodecError::UnsupportedVersion {
                what: "frame",
                got: version,
                supported: FRAME_VERSION,
            });
        }
        let raw = self.layout.profile == Profile::Raw;
        let crowd = self.layout.profile == Profile::Crowd;
        let v2 = version >= 2;
        match (kind, raw) {
            (wire::RAW, true) => self.decode_raw(tick, &mut br),
            (wire::KEYFRAME, false) | (wire::FRESH_KEYFRAME, false)
                if kind == wire::KEYFRAME || v2 =>
            {
                self.decode_keyframe(tick, kind, &frame[br.position()..])
            }
            (wire::DELTA, false) | (wire::DELTA_NEXT, false)
                if !crowd && (kind == wire::DELTA || v2) =>
            {
                self.decode_delta(tick, kind, version, frame, &mut br)
            }
            (wire::RICE_DELTA, false) | (wire::RICE_DELTA_NEXT, false) if crowd && version >= 3 => {
                self.decode_delta(tick, kind, version, frame, &mut br)
            }
            _ if kind <= 2
                || (v2 && kind <= wire::FRESH_KEYFRAME)
                || (version >= 3 && kind <= wire::RICE_DELTA_NEXT) =>
            {
                Err(CodecError::Malformed(format!(
                    "frame kind {kind} does not belong to a {} stream",
                    self.layout.profile.name()
                )))
            }
            _ => Err(CodecError::Malformed(format!(
                "unknown frame kind {kind} (frame version {version})"
            ))),
        }
    }

    /// A raw frame: every coded value as a finite f32.
    fn decode_raw(&mut self, tick: u64, br: &mut ByteReader<'_>) -> Result<FrameKind, CodecError> {
        let body = br.take(br.remaining(), "raw frame")?;
        if body.len() != 4 * self.map.raw_len {
            return Err(CodecError::Malformed(format!(
                "raw frame has {} bytes; the layout needs {}",
                body.len(),
                4 * self.map.raw_len
            )));
        }
        for (i, b) in body.chunks_exact(4).enumerate() {
            let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            if !v.is_finite() {
                return Err(CodecError::Malformed(format!(
                    "raw value {i} is not finite"
                )));
            }
            self.next.raw[i] = v;
        }
        self.commit(tick, FrameKind::Raw)
    }

    /// A keyframe (`kind` says whether it starts a fresh chain) from its bit payload.
    fn decode_keyframe(
        &mut self,
        tick: u64,
        kind: u8,
        payload: &[u8],
    ) -> Result<FrameKind, CodecError> {
        let fresh = kind == wire::FRESH_KEYFRAME;
        let mut r = BitReader::new(payload);
        read_keyframe(&self.layout, &self.map, &mut self.next, fresh, &mut r)?;
        r.finish()?;
        self.check_rotation_range(&self.next)?;
        self.commit(tick, FrameKind::Keyframe)
    }

    /// A delta on the held frame: its base tick (a varint gap, or the tick before for
    /// `DELTA_NEXT` and `RICE_DELTA_NEXT`), then the residuals, range-coded from version 2
    /// on (damped prediction from version 3), Rice-coded in version 1 and in version 3's
    /// `RICE_DELTA` kinds (with the damped prediction).
    fn decode_delta(
        &mut self,
        tick: u64,
        kind: u8,
        version: u8,
        frame: &[u8],
        br: &mut ByteReader<'_>,
    ) -> Result<FrameKind, CodecError> {
        let v2 = version >= 2;
        let gap = if kind == wire::DELTA || kind == wire::RICE_DELTA {
            br.varint("delta base")?
        } else {
            1
        };
        let base = tick.checked_sub(gap).filter(|_| gap >= 1);
        if base.is_none() || base != self.tick {
            return Err(CodecError::OutOfSequence {
                tick,
                base: base.unwrap_or(0),
                held: self.tick,
            });
        }
        self.next.clone_from(&self.state);
        let payload = &frame[br.position()..];
        let rice = kind == wire::RICE_DELTA || kind == wire::RICE_DELTA_NEXT;
        if v2 && !rice {
            let mut r = RangeReader::new(payload);
            let damped = version >= 3;
            read_delta(&self.layout, &self.groups, &mut self.next, &mut r, damped)?;
            r.finish()?;
        } else {
            let mut r = BitReader::new(payload);
            read_delta(&self.layout, &self.groups, &mut self.next, &mut r, rice)?;
            r.finish()?;
        }
        self.check_rotation_range(&self.next)?;
        self.commit(tick, FrameKind::Delta)
    }

    /// Makes the state just read the held one.
    fn commit(&mut self, tick: u64, kind: FrameKind) -> Result<FrameKind, CodecError> {
        std::mem::swap(&mut self.state, &mut self.next);
        self.tick = Some(tick);
        Ok(kind)
    }

    fn check_rotation_range(&self, s: &State) -> Result<(), CodecError> {
        for (i, node) in self.layout.nodes.iter().enumerate() {
            if node.channels.rotation {
                let max = (1i64 << FINE_BITS) - 1;
                let c = self.map.node_first[i] as usize;
                if s.x[c..c + 3]
                    .iter()
                    .any(|&x| i64::from(x) < 0 || i64::from(x) > max)
                {
                    return Err(CodecError::Malformed(format!(
                        "rotation of node {i} leaves the {FINE_BITS}-bit grid"
                    )));
                }
            }
        }
        Ok(())
    }

    /// Writes the held pose (dequantised) into `out`.
    ///
    /// # Errors
    /// [`CodecError::OutOfSequence`] before the first keyframe;
    /// [`CodecError::PoseMismatch`] when `out` has other sizes than the layout.
    pub fn pose(&self, out: &mut DecodedPose) -> Result<(), CodecError> {
        if self.tick.is_none() {
            return Err(CodecError::OutOfSequence {
                tick: 0,
                base: 0,
                held: None,
            });
        }
        let layout = &*self.layout;
        if out.local.len() != layout.joint_count() || out.morph.len() != layout.morph_defaults.len()
        {
            return Err(CodecError::PoseMismatch(
                "output pose has other sizes than the layout".into(),
            ));
        }
        let raw = layout.profile == Profile::Raw;
        for k in 0..layout.nodes.len() {
            let t = if raw {
                self.raw_transform(k)
            } else {
                self.quantised_transform(k)
            };
            if k == 0 {
                out.world = t;
            } else {
                out.local[k - 1] = t;
            }
        }
        if raw {
            self.raw_weights(out);
        } else {
            self.quantised_weights(out);
        }
        Ok(())
    }

    /// Node `k`'s transform in a raw stream: its coded channels as sent, the others at
    /// their defaults.
    fn raw_transform(&self, k: usize) -> Transform {
        let node = &self.layout.nodes[k];
        let mut t = node.default;
        let mut o = self.map.raw_first[k] as usize;
        let v = &self.state.raw;
        if node.channels.rotation {
            t.rotation = Quat::from_xyzw(v[o], v[o + 1], v[o + 2], v[o + 3]);
            o += 4;
        }
        if node.channels.translation {
            t.translation = Vec3::new(v[o], v[o + 1], v[o + 2]);
            o += 3;
        }
        if node.channels.scale {
            t.scale = Vec3::new(v[o], v[o + 1], v[o + 2]);
        }
        t
    }

    /// Node `k`'s transform dequantised: the rotation from its smallest-three grid
    /// position, translation and scale from their linear grids, uncoded channels at their
    /// defaults.
    fn quantised_transform(&self, k: usize) -> Transform {
        let node = &self.layout.nodes[k];
        let s = &self.state;
        let mut t = node.default;
        let mut c = self.map.node_first[k] as usize;
        if node.channels.rotation {
            let ints = [s.x[c], s.x[c + 1], s.x[c + 2]];
            t.rotation = dequantise_rotation(s.idx[k], ints, FINE_BITS);
            c += 3;
        }
        if node.channels.translation {
            let d = node.default.translation;
            t.translation = Vec3::new(
                dequantise_linear(s.x[c], d.x, node.trans_step),
                dequantise_linear(s.x[c + 1], d.y, node.trans_step),
                dequantise_linear(s.x[c + 2], d.z, node.trans_step),
            );
            c += 3;
        }
        if node.channels.scale {
            let d = node.default.scale;
            t.scale = Vec3::new(
                dequantise_linear(s.x[c], d.x, node.scale_step),
                dequantise_linear(s.x[c + 1], d.y, node.scale_step),
                dequantise_linear(s.x[c + 2], d.z, node.scale_step),
            );
        }
        t
    }

    /// The morph and physics weights of a raw stream, as sent.
    fn raw_weights(&self, out: &mut DecodedPose) {
        let layout = &*self.layout;
        let s = &self.state;
        let m = layout.morph_defaults.len();
        let first = self.map.raw_morph_first as usize;
        out.morph.copy_from_slice(&s.raw[first..first + m]);
        out.physics = if layout.physics {
            s.raw[first + m]
        } else {
            0.0
        };
    }

    /// The morph and physics weights dequantised from their linear grids.
    fn quantised_weights(&self, out: &mut DecodedPose) {
        let layout = &*self.layout;
        let s = &self.state;
        let m = layout.morph_defaults.len();
        let first = self.map.morph_first as usize;
        for (i, w) in out.morph.iter_mut().enumerate() {
            *w = dequantise_linear(s.x[first + i], layout.morph_defaults[i], layout.morph_step);
        }
        out.physics = if layout.physics {
            dequantise_linear(s.x[first + m], 0.0, layout.physics_step)
        } else {
            0.0
        };
    }
}
