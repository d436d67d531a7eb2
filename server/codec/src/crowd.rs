//! The crowd profile's delta coding: version 1's Rice codes over version 3's damped
//! prediction, written as frame kinds 5 (`RICE_DELTA`, gap varint) and 6
//! (`RICE_DELTA_NEXT`). A range coder spends most of an encode on its renormalisations;
//! a Rice code is a shift, a mask and one bit-buffer write per residual, so a crowd stream
//! costs about as many bits as a preview stream and a fraction of the time.
//!
//! The quantisation is the other profiles' (error compensation against the decoded
//! parent, DPCM on the 24-bit fine grid in units of the joint's step, the per-frame bound
//! check with refinement) without error diffusion; [`crate::crowd_batch`] runs it on
//! sixteen lanes. Keyframes are the other profiles' (kinds 0 and 4). Decoders read the
//! payload with version 1's delta reader and version 3's prediction
//! (`docs/wire-format.md` §5b).

use crate::bits::{BitWriter, RICE_ESCAPE, zigzag};
use crate::quant::FINE_BITS;
use crate::state::{Quantised, REINDEX, State, predict};

/// Appends the Rice code of `u` with parameter `k` to `w`: [`BitWriter::rice`], with the
/// quotient's ones, its closing zero and the low bits joined into one write when they fit
/// in 32 bits (the same bits, one buffer update).
#[inline(always)]
fn rice(w: &mut BitWriter<'_>, u: u32, k: u32) {
    let q = u >> k;
    if q < RICE_ESCAPE && q + 1 + k <= 32 {
        let low = u64::from(u) & ((1u64 << k) - 1);
        let code = ((1u64 << q) - 1) | (low << (q + 1));
        w.write(code as u32, q + 1 + k);
    } else {
        w.rice(u, k);
    }
}

/// Writes a crowd delta payload (Rice codes, damped prediction) to `out` taking `s` to the
/// frame `q`, and updates `s`; `pred` as in [`crate::state::write_delta`], whose group
/// structure this follows symbol for symbol: an inactive group's changed bit (1: changed),
/// a rotation's escape as the first residual [`REINDEX`] then the dropped component (2
/// bits) and the three fine-grid indices (24 bits each), every other residual
/// `rice(zigzag(r), k)` with `k` the channel's adaptive Rice parameter before the update.
#[allow(clippy::needless_range_loop)] // parallel per-channel arrays
pub(crate) fn write_rice_delta(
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
    let mut w = BitWriter::new(out);
    for (g, &(first, count, rot)) in groups.iter().enumerate() {
        let first = first as usize;
        let end = first + count as usize;
        let esc = rot.is_some_and(|n| escape[n as usize]);
        let lin_first = if rot.is_some() { first + 3 } else { first };
        let mut off = 0i32;
        if rot.is_some() {
            off = rot_res[first] | rot_res[first + 1] | rot_res[first + 2];
        }
        for c in lin_first..end {
            off |= x_new[c] ^ pred[c];
        }
        let moved = esc || off != 0;
        if !s.active[g] {
            w.bit(moved);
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
                    pred[c] = predict(s.x[c], s.v[c], s.rice[c].k(), true);
                }
                s.idx[node] = idx_new[node];
            } else {
                for c in first..first + 3 {
                    let u = zigzag(rot_res[c]);
                    rice(&mut w, u, s.rice[c].k());
                    s.rice[c].update(u);
                    s.v[c] = x_new[c].wrapping_sub(s.x[c]);
                    s.x[c] = x_new[c];
                    pred[c] = predict(s.x[c], s.v[c], s.rice[c].k(), true);
                }
            }
        }
        for c in lin_first..end {
            let u = zigzag(x_new[c].wrapping_sub(pred[c]));
            rice(&mut w, u, s.rice[c].k());
            s.rice[c].update(u);
            s.v[c] = x_new[c].wrapping_sub(s.x[c]);
            s.x[c] = x_new[c];
            pred[c] = predict(s.x[c], s.v[c], s.rice[c].k(), true);
        }
    }
    w.finish();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bits::BitReader;

    #[test]
    fn joined_rice_codes_are_the_bits_of_the_plain_ones() {
        let cases = [
            (0u32, 0u32),
            (1, 0),
            (5, 2),
            (300, 4),
            (65_535, 12),
            (1 << 23, 24),
        ];
        let (mut joined, mut plain) = (Vec::new(), Vec::new());
        let (mut a, mut b) = (BitWriter::new(&mut joined), BitWriter::new(&mut plain));
        for &(u, k) in &cases {
            rice(&mut a, u, k);
            b.rice(u, k);
        }
        a.finish();
        b.finish();
        assert_eq!(joined, plain);
        let mut r = BitReader::new(&joined);
        for &(u, k) in &cases {
            assert_eq!(r.rice(k).unwrap(), u);
        }
    }
}
