//! The shared state of a delta chain (what a decoder holds after a frame) and the coding
//! of keyframes (the state itself) and deltas (residuals against the state's prediction).
//!
//! Each scalar channel holds a grid index `x`, its last change `v` and an adaptive Rice
//! state. A delta codes the residual against the second-order prediction `x + v` as
//! `rice(zigzag(r), k)`: for translations, scales and weights `x_new = x + v + r`; rotation
//! components live on the 24-bit fine grid and their residual is in units of the joint's
//! step `m = 2^(24 - rot_bits)`: `x_new = x + v + r·m` (wrapping i32 arithmetic). Channels are grouped per node (rotation,
//! translation, scale), per morph weight and for the physics weight. A group whose last
//! coded frame had a non-zero residual is *active* and codes its residuals directly; an
//! inactive group first sends one bit saying whether anything in it changed. An escape in a
//! rotation's first residual ([`REINDEX`]) sends the rotation exactly on the fine grid: when
//! its dropped component changes, or when the encoder refines it to keep the error bound.

use crate::CodecError;
use crate::bits::{BitReader, BitWriter, RiceState, unzigzag, zigzag};
use crate::layout::{Layout, Profile};
use crate::quant::FINE_BITS;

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

/// Frame format version (the high nibble of a frame's first byte).
pub const FRAME_VERSION: u8 = 1;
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

/// Writes the payload of a keyframe: per group, the state of each channel.
pub(crate) fn write_keyframe(layout: &Layout, map: &ChannelMap, s: &State, w: &mut BitWriter<'_>) {
    let put = |c: usize, w: &mut BitWriter<'_>, raw_bits: Option<u8>| {
        match raw_bits {
            Some(b) => w.write(s.x[c] as u32, u32::from(b)),
            None => w.uvar(zigzag(s.x[c])),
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
    for &a in &s.active {
        w.bit(a);
    }
}

/// Reads a keyframe payload into `s` (which must have the layout's sizes).
pub(crate) fn read_keyframe(
    layout: &Layout,
    map: &ChannelMap,
    s: &mut State,
    r: &mut BitReader<'_>,
) -> Result<(), CodecError> {
    let mut get =
        |c: usize, r: &mut BitReader<'_>, raw_bits: Option<u8>| -> Result<(), CodecError> {
            s.x[c] = match raw_bits {
                Some(b) => r.read(u32::from(b))? as i32,
                None => unzigzag(r.uvar()?),
            };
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
        *a = r.bit()?;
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

/// Writes a delta payload taking `s` to the new indices `x_new`/`idx_new`, and updates `s`.
/// `rot_res` holds the rotation residuals (in units of each joint's step) and `escape` says
/// which rotations are sent exactly instead.
#[allow(clippy::needless_range_loop)] // parallel per-channel arrays
pub(crate) fn write_delta(
    groups: &[(u32, u8, Option<u16>)],
    s: &mut State,
    x_new: &[i32],
    rot_res: &[i32],
    idx_new: &[u8],
    escape: &[bool],
    w: &mut BitWriter<'_>,
) {
    for (g, &(first, count, rot)) in groups.iter().enumerate() {
        let first = first as usize;
        let end = first + count as usize;
        let esc = rot.is_some_and(|n| escape[n as usize]);
        let lin_first = if rot.is_some() { first + 3 } else { first };
        let moved = esc
            || (rot.is_some() && rot_res[first..first + 3].iter().any(|&r| r != 0))
            || (lin_first..end).any(|c| x_new[c] != s.x[c].wrapping_add(s.v[c]));
        if !s.active[g] {
            w.bit(moved);
            if !moved {
                s.x[first..end].copy_from_slice(&x_new[first..end]);
                continue;
            }
        }
        s.active[g] = moved;
        if let Some(node) = rot {
            let node = node as usize;
            if esc {
                w.rice(REINDEX, s.rice[first].k());
                w.write(u32::from(idx_new[node]), 2);
                let same = idx_new[node] == s.idx[node];
                for c in first..first + 3 {
                    w.write(x_new[c] as u32, u32::from(FINE_BITS));
                    s.v[c] = if same {
                        x_new[c].wrapping_sub(s.x[c])
                    } else {
                        0
                    };
                    s.x[c] = x_new[c];
                }
                s.idx[node] = idx_new[node];
            } else {
                for c in first..first + 3 {
                    let u = zigzag(rot_res[c]);
                    w.rice(u, s.rice[c].k());
                    s.rice[c].update(u);
                    s.v[c] = x_new[c].wrapping_sub(s.x[c]);
                    s.x[c] = x_new[c];
                }
            }
        }
        for c in lin_first..end {
            let r = x_new[c].wrapping_sub(s.x[c].wrapping_add(s.v[c]));
            let u = zigzag(r);
            w.rice(u, s.rice[c].k());
            s.rice[c].update(u);
            s.v[c] = x_new[c].wrapping_sub(s.x[c]);
            s.x[c] = x_new[c];
        }
    }
}

/// Reads a delta payload into `out` (a copy of the state being updated), so that a bad
/// frame leaves the decoder's state untouched.
#[allow(clippy::needless_range_loop)] // parallel per-channel arrays
pub(crate) fn read_delta(
    layout: &Layout,
    groups: &[(u32, u8, Option<u16>)],
    out: &mut State,
    r: &mut BitReader<'_>,
) -> Result<(), CodecError> {
    for (g, &(first, count, rot)) in groups.iter().enumerate() {
        let first = first as usize;
        let end = first + count as usize;
        if !out.active[g] && !r.bit()? {
            for c in first..end {
                out.x[c] = out.x[c].wrapping_add(out.v[c]);
            }
            continue;
        }
        let mut moved = false;
        let mut c = first;
        if let Some(node) = rot {
            let node = node as usize;
            let u = r.rice(out.rice[c].k())?;
            if u == REINDEX {
                let idx = r.read(2)? as u8;
                let same = idx == out.idx[node];
                for c in first..first + 3 {
                    let x = r.read(u32::from(FINE_BITS))? as i32;
                    out.v[c] = if same { x.wrapping_sub(out.x[c]) } else { 0 };
                    out.x[c] = x;
                }
                out.idx[node] = idx;
                moved = true;
            } else {
                let m = 1i32 << (FINE_BITS - layout.nodes[node].rot_bits);
                let mut u = u;
                loop {
                    out.rice[c].update(u);
                    moved |= u != 0;
                    let x = out.x[c]
                        .wrapping_add(out.v[c])
                        .wrapping_add(unzigzag(u).wrapping_mul(m));
                    out.v[c] = x.wrapping_sub(out.x[c]);
                    out.x[c] = x;
                    c += 1;
                    if c == first + 3 {
                        break;
                    }
                    u = r.rice(out.rice[c].k())?;
                    if u == REINDEX {
                        return Err(CodecError::Malformed(format!(
                            "escape on channel {c}, which is not the first of a rotation"
                        )));
                    }
                }
            }
            c = first + 3;
        }
        while c < end {
            let u = r.rice(out.rice[c].k())?;
            out.rice[c].update(u);
            moved |= u != 0;
            let x = out.x[c].wrapping_add(out.v[c]).wrapping_add(unzigzag(u));
            out.v[c] = x.wrapping_sub(out.x[c]);
            out.x[c] = x;
            c += 1;
        }
        out.active[g] = moved;
    }
    Ok(())
}
