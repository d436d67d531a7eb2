//! The shared state of a delta chain (what a decoder holds after a frame) and the coding
//! of keyframes (the state itself) and deltas (residuals against the state's prediction).
//!
//! Each scalar channel holds a grid index `x`, its last change `v` and an adaptive Rice
//! state. A delta codes the residual against a prediction from `x` and `v` ([`predict`]):
//! `x + v` in versions 1 and 2, and in version 3 `x` plus `v` damped by the channel's Rice
//! parameter `k` (a channel with small residuals moves by less than its quantisation noise,
//! so its last change is mostly noise). Residuals are `rice(zigzag(r), k)` in version 1 and
//! range-coded with static probabilities chosen by `k` in versions 2 and 3
//! ([`crate::range`]). For translations, scales and weights `x_new = p + r`; rotation
//! components live on the 24-bit fine grid and their residual is in units of the joint's
//! step `m = rot_unit`: `x_new = p + r·m` (wrapping i32 arithmetic). Channels are grouped
//! per node (rotation, translation, scale), per morph weight and for the physics weight. A
//! group whose last coded frame had a non-zero residual is *active* and codes its residuals
//! directly; an inactive group first sends one bit saying whether anything in it changed
//! (if not, every channel takes its prediction). An escape (in version 1 a rotation's first
//! residual [`REINDEX`], in versions 2 and 3 a flag) sends the rotation exactly on the fine
//! grid: when its dropped component changes, or when the encoder refines it to keep the
//! error bound.

use crate::CodecError;
use crate::bits::{BitReader, BitWriter, RiceState, unzigzag, zigzag};
use crate::layout::{Layout, Profile};
use crate::quant::FINE_BITS;
use crate::range::{
    P_NO_ESCAPE, P_UNCHANGED, RangeReader, RangeWriter, read_residual, write_residual,
};

/// Frame kinds: the low nibble of a frame's first byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// The whole chain state; a decoder can start here.
    Keyframe = 0,
    /// Residuals against the previous frame of the chain.
    Delta = 1,
    /// f32 values (the raw profile); independent of other frames.
    Raw = 2,
}

/// The zigzag value of the first rotation residual that announces an escape: the dropped
/// component (2 bits) and the three fine-grid indices (24 bits each) follow. (It would be a
/// residual of `i32::MIN`, which the encoder never produces.)
pub const REINDEX: u32 = u32::MAX;

/// Frame format version (the high nibble of a frame's first byte): 2 range-codes deltas
/// and adds kinds 3 and 4; 3 damps the predicted velocity by the channel's Rice parameter
/// (`docs/wire-format.md` §5). Decoders still read versions 1 (Rice-coded deltas) and 2.
pub const FRAME_VERSION: u8 = 3;

/// Version 3's velocity weights in eighths, by Rice parameter `k` (0, 1, 2, 3, 4, 5 and
/// above): a channel whose residuals are small (small `k`) moves by less than its
/// quantisation noise per frame, so its last change is mostly noise and predicts little.
pub const DAMPING: [i32; 6] = [0, 2, 4, 6, 7, 8];

/// The prediction of a channel at grid index `x` whose last change was `v` and whose Rice
/// parameter is `k`: `x + v` in versions 1 and 2 (`damped` false); in version 3
/// `x + ((v · DAMPING[k]) >> 3)` for `k < 5` (wrapping i32 multiply, arithmetic shift) and
/// `x + v` from `k = 5` on.
#[inline(always)]
pub fn predict(x: i32, v: i32, k: u32, damped: bool) -> i32 {
    if damped && k < 5 {
        x.wrapping_add(v.wrapping_mul(DAMPING[k as usize]) >> 3)
    } else {
        x.wrapping_add(v)
    }
}

/// Wire kinds (the low nibble of a frame's first byte).
pub(crate) mod wire {
    /// The whole chain state.
    pub const KEYFRAME: u8 = 0;
    /// A delta with its gap (varint) before the payload.
    pub const DELTA: u8 = 1;
    /// f32 values.
    pub const RAW: u8 = 2;
    /// Version 2: a delta based on the tick just before it (gap 1, not sent).
    pub const DELTA_NEXT: u8 = 3;
    /// Version 2: the state of a fresh chain (every `v` 0, every Rice state and `active`
    /// flag initial), so only the dropped components and grid indices are sent.
    pub const FRESH_KEYFRAME: u8 = 4;
    /// Version 3: a delta with its gap (varint) before a Rice-coded payload (version 1's
    /// codes, version 3's damped prediction); what the crowd profile writes.
    pub const RICE_DELTA: u8 = 5;
    /// Version 3: a [`RICE_DELTA`] based on the tick just before it (gap 1, not sent).
    pub const RICE_DELTA_NEXT: u8 = 6;
}

/// The kind of `frame` (by its first byte), or `None` when it is empty or of an unknown
/// version or kind.
pub fn frame_kind(frame: &[u8]) -> Option<FrameKind> {
    let head = *frame.first()?;
    let (version, kind) = (head >> 4, head & 0x0f);
    match (version, kind) {
        (1..=FRAME_VERSION, wire::KEYFRAME) | (2..=FRAME_VERSION, wire::FRESH_KEYFRAME) => {
            Some(FrameKind::Keyframe)
        }
        (1..=FRAME_VERSION, wire::DELTA)
        | (2..=FRAME_VERSION, wire::DELTA_NEXT)
        | (3..=FRAME_VERSION, wire::RICE_DELTA | wire::RICE_DELTA_NEXT) => Some(FrameKind::Delta),
        (1..=FRAME_VERSION, wire::RAW) => Some(FrameKind::Raw),
        _ => None,
    }
}
/// The largest frame a decoder accepts.
pub const MAX_FRAME_BYTES: usize = 1 << 20;

/// Where each node's and weight's scalar channels live.
#[derive(Debug, Clone)]
pub(crate) struct ChannelMap {
    /// First scalar channel of each node.
    pub node_first: Vec<u32>,
    /// First f32 of each node in a raw frame (rotation takes 4).
    pub raw_first: Vec<u32>,
    /// First morph-weight channel.
    pub morph_first: u32,
    /// First morph weight in a raw frame.
    pub raw_morph_first: u32,
    /// Scalar channel count.
    pub scalars: usize,
    /// Floats in a raw frame.
    pub raw_len: usize,
}

impl ChannelMap {
    pub fn new(layout: &Layout) -> Self {
        let mut node_first = Vec::with_capacity(layout.nodes.len());
        let mut raw_first = Vec::with_capacity(layout.nodes.len());
        let (mut s, mut r) = (0u32, 0u32);
        for n in &layout.nodes {
            node_first.push(s);
            raw_first.push(r);
            s += n.channels.scalar_count() as u32;
            r += n.channels.scalar_count() as u32 + u32::from(n.channels.rotation);
        }
        let morph = layout.morph_defaults.len() as u32;
        let phys = u32::from(layout.physics);
        Self {
            node_first,
            raw_first,
            morph_first: s,
            raw_morph_first: r,
            scalars: (s + morph + phys) as usize,
            raw_len: (r + morph + phys) as usize,
        }
    }
}

/// A chain's state.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct State {
    /// Grid index per scalar channel.
    pub x: Vec<i32>,
    /// Last change of `x` per scalar channel.
    pub v: Vec<i32>,
    /// Rice state per scalar channel.
    pub rice: Vec<RiceState>,
    /// Dropped smallest-three component per node (0 where rotation is not coded).
    pub idx: Vec<u8>,
    /// Per group: whether its last coded frame changed anything.
    pub active: Vec<bool>,
    /// Values of a raw chain.
    pub raw: Vec<f32>,
}

impl State {
    pub fn new(layout: &Layout, map: &ChannelMap) -> Self {
        let raw = layout.profile == Profile::Raw;
        let group_count = if raw { 0 } else { groups(layout, map).len() };
        Self {
            active: vec![false; group_count],
            x: vec![0; if raw { 0 } else { map.scalars }],
            v: vec![0; if raw { 0 } else { map.scalars }],
            rice: vec![RiceState::INITIAL; if raw { 0 } else { map.scalars }],
            idx: vec![0; layout.nodes.len()],
            raw: vec![0.0; if raw { map.raw_len } else { 0 }],
        }
    }
}

/// Writes the payload of a keyframe: per group, the state of each channel. A `fresh`
/// keyframe (version 2, kind 4) is of a state whose `v`, Rice states and `active` flags are
/// all initial, and sends only the grid indices and dropped components.
pub(crate) fn write_keyframe(
    layout: &Layout,
    map: &ChannelMap,
    s: &State,
    fresh: bool,
    w: &mut BitWriter<'_>,
) {
    let put = |c: usize, w: &mut BitWriter<'_>, raw_bits: Option<u8>| {
        match raw_bits {
            Some(b) => w.write(s.x[c] as u32, u32::from(b)),
            None => w.uvar(zigzag(s.x[c])),
        }
        if fresh {
            return;
        }
        w.uvar(zigzag(s.v[c]));
        w.uvar(s.rice[c].a);
        w.write(s.rice[c].n, 4);
    };
    for (i, node) in layout.nodes.iter().enumerate() {
        let mut c = map.node_first[i] as usize;
        if node.channels.rotation {
            w.write(u32::from(s.idx[i]), 2);
            for _ in 0..3 {
                put(c, w, Some(FINE_BITS));
                c += 1;
            }
        }
        for _ in 0..3 * (usize::from(node.channels.translation) + usize::from(node.channels.scale))
        {
            put(c, w, None);
            c += 1;
        }
    }
    for c in map.morph_first as usize..map.scalars {
        put(c, w, None);
    }
    if fresh {
        return;
    }
    for &a in &s.active {
        w.bit(a);
    }
}

/// Reads a keyframe payload into `s` (which must have the layout's sizes); `fresh` as in
/// [`write_keyframe`].
pub(crate) fn read_keyframe(
    layout: &Layout,
    map: &ChannelMap,
    s: &mut State,
    fresh: bool,
    r: &mut BitReader<'_>,
) -> Result<(), CodecError> {
    let mut get =
        |c: usize, r: &mut BitReader<'_>, raw_bits: Option<u8>| -> Result<(), CodecError> {
            s.x[c] = match raw_bits {
                Some(b) => r.read(u32::from(b))? as i32,
                None => unzigzag(r.uvar()?),
            };
            if fresh {
                s.v[c] = 0;
                s.rice[c] = RiceState::INITIAL;
                return Ok(());
            }
            s.v[c] = unzigzag(r.uvar()?);
            let rice = RiceState {
                a: r.uvar()?,
                n: r.read(4)?,
            };
            if !rice.is_valid() {
                return Err(CodecError::Malformed(format!(
                    "keyframe channel {c}: adaptive coder state a={} n={} cannot occur",
                    rice.a, rice.n
                )));
            }
            s.rice[c] = rice;
            Ok(())
        };
    for (i, node) in layout.nodes.iter().enumerate() {
        let mut c = map.node_first[i] as usize;
        if node.channels.rotation {
            s.idx[i] = r.read(2)? as u8;
            for _ in 0..3 {
                get(c, r, Some(FINE_BITS))?;
                c += 1;
            }
        }
        for _ in 0..3 * (usize::from(node.channels.translation) + usize::from(node.channels.scale))
        {
            get(c, r, None)?;
            c += 1;
        }
    }
    for c in map.morph_first as usize..map.scalars {
        get(c, r, None)?;
    }
    for a in s.active.iter_mut() {
        *a = !fresh && r.bit()?;
    }
    Ok(())
}

/// The groups of a layout in coding order: (first scalar, scalar count, node with a coded
/// rotation).
pub(crate) fn groups(layout: &Layout, map: &ChannelMap) -> Vec<(u32, u8, Option<u16>)> {
    let mut g = Vec::new();
    for (i, node) in layout.nodes.iter().enumerate() {
        let n = node.channels.scalar_count();
        if n > 0 {
            let rot = node.channels.rotation.then_some(i as u16);
            g.push((map.node_first[i], n as u8, rot));
        }
    }
    for c in map.morph_first as usize..map.scalars {
        g.push((c as u32, 1, None));
    }
    g
}

/// One frame's quantisation as [`write_delta`] codes it.
pub(crate) struct Quantised<'a> {
    /// Every channel's new grid index.
    pub x_new: &'a [i32],
    /// The rotation residuals, in units of each joint's step.
    pub rot_res: &'a [i32],
    /// Every node's new dropped component.
    pub idx_new: &'a [u8],
    /// Which rotations are sent exactly (escapes) instead of by residuals.
    pub escape: &'a [bool],
}

/// Writes a version-3 delta payload (range-coded, damped prediction) to `out` taking `s` to
/// the frame `q`, and updates `s`. (The range writer is made here, a local whose state the
/// compiler keeps in registers; behind a reference it went through memory.) `pred` holds
/// every channel's prediction for this frame and gets the one for the next (so the encoder's
/// quantisation reads one value per channel, computed here while the channel's state is at
/// hand).
#[allow(clippy::needless_range_loop)] // parallel per-channel arrays
pub(crate) fn write_delta(
    groups: &[(u32, u8, Option<u16>)],
    s: &mut State,
    q: &Quantised<'_>,
    pred: &mut [i32],
    out: &mut Vec<u8>,
) {
    let Quantised {
        x_new,
        rot_res,
        idx_new,
        escape,
    } = *q;
    let mut w = RangeWriter::new(out);
    for (g, &(first, count, rot)) in groups.iter().enumerate() {
        let first = first as usize;
        let end = first + count as usize;
        let esc = rot.is_some_and(|n| escape[n as usize]);
        let lin_first = if rot.is_some() { first + 3 } else { first };
        // Whether anything moved off its prediction (branch-free over the channels).
        let mut off = 0i32;
        if rot.is_some() {
            off = rot_res[first] | rot_res[first + 1] | rot_res[first + 2];
        }
        for c in lin_first..end {
            off |= x_new[c] ^ pred[c];
        }
        let moved = esc || off != 0;
        if !s.active[g] {
            w.bit(P_UNCHANGED, moved);
            if !moved {
                for c in first..end {
                    s.v[c] = x_new[c].wrapping_sub(s.x[c]);
                    s.x[c] = x_new[c];
                    pred[c] = predict(s.x[c], s.v[c], s.rice[c].k(), true);
                }
                continue;
            }
        }
        s.active[g] = moved;
        if let Some(node) = rot {
            let node = node as usize;
            w.bit(P_NO_ESCAPE, esc);
            if esc {
                w.bypass(u32::from(idx_new[node]), 2);
                let same = idx_new[node] == s.idx[node];
                for c in first..first + 3 {
                    w.bypass(x_new[c] as u32, u32::from(FINE_BITS));
                    s.v[c] = if same {
                        x_new[c].wrapping_sub(s.x[c])
                    } else {
                        0
                    };
                    s.x[c] = x_new[c];
                    pred[c] = predict(s.x[c], s.v[c], s.rice[c].k(), true);
                }
                s.idx[node] = idx_new[node];
            } else {
                for c in first..first + 3 {
                    write_residual(&mut w, rot_res[c], s.rice[c].k(), 0);
                    s.rice[c].update(zigzag(rot_res[c]));
                    s.v[c] = x_new[c].wrapping_sub(s.x[c]);
                    s.x[c] = x_new[c];
                    pred[c] = predict(s.x[c], s.v[c], s.rice[c].k(), true);
                }
            }
        }
        for c in lin_first..end {
            let r = x_new[c].wrapping_sub(pred[c]);
            write_residual(&mut w, r, s.rice[c].k(), 1);
            s.rice[c].update(zigzag(r));
            s.v[c] = x_new[c].wrapping_sub(s.x[c]);
            s.x[c] = x_new[c];
            pred[c] = predict(s.x[c], s.v[c], s.rice[c].k(), true);
        }
    }
    w.finish();
}

/// The first thing a coded rotation group reads: an escape, or its first residual.
pub(crate) enum RotationStart {
    /// The rotation is sent exactly.
    Escape,
    /// The zigzag value of the first residual.
    Residual(u32),
}

/// Where [`read_delta`] gets its symbols: the Rice-coded bits of version 1 or the range
/// coder of versions 2 and 3. Residuals come back as zigzag values.
pub(crate) trait DeltaSource {
    /// Whether a group inactive in the last frame changed.
    fn changed(&mut self) -> Result<bool, CodecError>;
    /// The start of a coded rotation group; `k` is its first channel's Rice parameter.
    fn rotation_start(&mut self, k: u32) -> Result<RotationStart, CodecError>;
    /// A residual after the first of a rotation (`class` 0) or of another channel (1).
    fn residual(&mut self, k: u32, class: usize, channel: usize) -> Result<u32, CodecError>;
    /// `n` raw bits.
    fn raw(&mut self, n: u32) -> Result<u32, CodecError>;
}

impl DeltaSource for BitReader<'_> {
    fn changed(&mut self) -> Result<bool, CodecError> {
        self.bit()
    }
    fn rotation_start(&mut self, k: u32) -> Result<RotationStart, CodecError> {
        Ok(match self.rice(k)? {
            REINDEX => RotationStart::Escape,
            u => RotationStart::Residual(u),
        })
    }
    fn residual(&mut self, k: u32, class: usize, channel: usize) -> Result<u32, CodecError> {
        let u = self.rice(k)?;
        if class == 0 && u == REINDEX {
            return Err(CodecError::Malformed(format!(
                "escape on channel {channel}, which is not the first of a rotation"
            )));
        }
        Ok(u)
    }
    fn raw(&mut self, n: u32) -> Result<u32, CodecError> {
        self.read(n)
    }
}

impl DeltaSource for RangeReader<'_> {
    fn changed(&mut self) -> Result<bool, CodecError> {
        Ok(self.bit(P_UNCHANGED))
    }
    fn rotation_start(&mut self, k: u32) -> Result<RotationStart, CodecError> {
        Ok(if self.bit(P_NO_ESCAPE) {
            RotationStart::Escape
        } else {
            RotationStart::Residual(zigzag(read_residual(self, k, 0)))
        })
    }
    fn residual(&mut self, k: u32, class: usize, _channel: usize) -> Result<u32, CodecError> {
        Ok(zigzag(read_residual(self, k, class)))
    }
    fn raw(&mut self, n: u32) -> Result<u32, CodecError> {
        Ok(self.bypass(n))
    }
}

/// Reads a delta payload into `out` (a copy of the state being updated), so that a bad
/// frame leaves the decoder's state untouched. `damped`: version 3's prediction
/// ([`predict`]).
#[allow(clippy::needless_range_loop)] // parallel per-channel arrays
pub(crate) fn read_delta(
    layout: &Layout,
    groups: &[(u32, u8, Option<u16>)],
    out: &mut State,
    r: &mut impl DeltaSource,
    damped: bool,
) -> Result<(), CodecError> {
    for (g, &(first, count, rot)) in groups.iter().enumerate() {
        let first = first as usize;
        let end = first + count as usize;
        if !out.active[g] && !r.changed()? {
            for c in first..end {
                let x = predict(out.x[c], out.v[c], out.rice[c].k(), damped);
                out.v[c] = x.wrapping_sub(out.x[c]);
                out.x[c] = x;
            }
            continue;
        }
        let mut moved = false;
        let mut c = first;
        if let Some(node) = rot {
            let node = node as usize;
            match r.rotation_start(out.rice[c].k())? {
                RotationStart::Escape => {
                    let idx = r.raw(2)? as u8;
                    let same = idx == out.idx[node];
                    for c in first..first + 3 {
                        let x = r.raw(u32::from(FINE_BITS))? as i32;
                        out.v[c] = if same { x.wrapping_sub(out.x[c]) } else { 0 };
                        out.x[c] = x;
                    }
                    out.idx[node] = idx;
                    moved = true;
                }
                RotationStart::Residual(mut u) => {
                    let m = layout.nodes[node].rot_unit as i32;
                    loop {
                        let k = out.rice[c].k();
                        out.rice[c].update(u);
                        moved |= u != 0;
                        let x = predict(out.x[c], out.v[c], k, damped)
                            .wrapping_add(unzigzag(u).wrapping_mul(m));
                        out.v[c] = x.wrapping_sub(out.x[c]);
                        out.x[c] = x;
                        c += 1;
                        if c == first + 3 {
                            break;
                        }
                        u = r.residual(out.rice[c].k(), 0, c)?;
                    }
                }
            }
            c = first + 3;
        }
        while c < end {
            let k = out.rice[c].k();
            let u = r.residual(k, 1, c)?;
            out.rice[c].update(u);
            moved |= u != 0;
            let x = predict(out.x[c], out.v[c], k, damped).wrapping_add(unzigzag(u));
            out.v[c] = x.wrapping_sub(out.x[c]);
            out.x[c] = x;
            c += 1;
        }
        out.active[g] = moved;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_3_damps_the_velocity_by_the_rice_parameter_and_floors() {
        // Undamped (versions 1 and 2), and version 3 from k = 5 on: x + v.
        assert_eq!(predict(100, 16, 0, false), 116);
        assert_eq!(predict(100, 16, 5, true), 116);
        assert_eq!(predict(100, 16, 24, true), 116);
        // Eighths by k: 0, 2, 4, 6, 7.
        let damped: Vec<i32> = (0..5).map(|k| predict(100, 16, k, true)).collect();
        assert_eq!(damped, [100, 104, 108, 112, 114]);
        // The shift floors: −3 · 2 / 8 = −0.75 → −1, not 0.
        assert_eq!(predict(0, -3, 1, true), -1);
        assert_eq!(predict(0, 3, 1, true), 0);
        // Wrapping i32 arithmetic, as the other decoders do it (no panic on a hostile state).
        assert_eq!(predict(i32::MAX, 1, 5, true), i32::MIN);
        assert_eq!(predict(0, i32::MAX, 4, true), i32::MAX.wrapping_mul(7) >> 3);
    }
}
