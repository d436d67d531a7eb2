//! The comparison point for the codec's figures: plain smallest-three packing of every
//! coded rotation at 12 bits per component (2 + 36 bits) and coded translations as three
//! f32, with no prediction, no entropy coding and no error compensation.

use rigstream_anim::Transform;

use crate::bits::BitWriter;
use crate::layout::Layout;
use crate::quant::{dequantise_rotation, quantise_rotation};

/// Bits per component of the baseline.
pub const BASELINE_BITS: u8 = 12;

/// Packs `local` (one transform per joint of `layout`) into `out`; returns the pose the
/// baseline decodes to.
pub fn pack_plain(layout: &Layout, local: &[Transform], out: &mut Vec<u8>) -> Vec<Transform> {
    let mut decoded = local.to_vec();
    pack_plain_into(layout, local, out, &mut decoded);
    decoded
}

/// [`pack_plain`] into a caller's buffer: `decoded` (as long as `local`) gets the decoded
/// rotations of the coded joints; its other values are left as they are. What the encode
/// figures time, so that the baseline is not charged an allocation per frame.
pub fn pack_plain_into(
    layout: &Layout,
    local: &[Transform],
    out: &mut Vec<u8>,
    decoded: &mut [Transform],
) {
    let mut w = BitWriter::new(out);
    for ((t, node), d) in local.iter().zip(&layout.nodes[1..]).zip(decoded.iter_mut()) {
        if node.channels.rotation {
            let (idx, ints) = quantise_rotation(t.rotation.normalize(), None, BASELINE_BITS);
            w.write(u32::from(idx), 2);
            for i in ints {
                w.write(i as u32, u32::from(BASELINE_BITS));
            }
            d.rotation = dequantise_rotation(idx, ints, BASELINE_BITS);
        }
        if node.channels.translation {
            for v in t.translation.to_array() {
                w.write(v.to_bits(), 32);
            }
        }
    }
    w.finish();
}
