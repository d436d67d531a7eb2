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

use crate::bits::{RICE_ESCAPE, zigzag};
use crate::quant::FINE_BITS;
use crate::state::{Quantised, REINDEX, State, predict};

/// A bit writer without a branch per write: the payload's bytes are reserved up front (a
/// bound on the frame), every write stores the whole 64-bit accumulator at the current byte
/// and moves on by the bytes it completed. The same bits as [`crate::bits::BitWriter`] (least
/// significant first, the last byte zero padded).
struct FastBits<'a> {
    buf: &'a mut Vec<u8>,
    /// Where the payload starts in `buf`.
    start: usize,
    /// The byte the accumulator's bit 0 belongs to.
    pos: usize,
    acc: u64,
    /// Valid bits in `acc` (< 8 between writes).
    filled: u32,
}

impl<'a> FastBits<'a> {
    /// A writer appending at most `max_bytes` to `buf`.
    fn new(buf: &'a mut Vec<u8>, max_bytes: usize) -> Self {
        let start = buf.len();
        buf.resize(start + max_bytes + 8, 0);
        Self {
            buf,
            start,
            pos: start,
            acc: 0,
            filled: 0,
        }
    }

    /// Writes the low `n` bits of `v` (`n` ≤ 32, `v < 2^n`).
    #[inline(always)]
    fn put(&mut self, v: u64, n: u32) {
        self.acc |= v << self.filled;
        self.filled += n;
        self.buf[self.pos..self.pos + 8].copy_from_slice(&self.acc.to_le_bytes());
        let bytes = self.filled >> 3;
        self.pos += bytes as usize;
        self.acc = self.acc.checked_shr(8 * bytes).unwrap_or(0);
        self.filled &= 7;
    }

    /// The Rice code of `u` with parameter `k` ([`crate::bits::BitWriter::rice`]'s bits): the quotient's
    /// ones, its closing zero and the low bits in one write when they fit in 32 bits.
    #[inline(always)]
    fn rice(&mut self, u: u32, k: u32) {
        let q = u >> k;
        if q < RICE_ESCAPE && q + 1 + k <= 32 {
            let low = u64::from(u) & ((1u64 << k) - 1);
            self.put(((1u64 << q) - 1) | (low << (q + 1)), q + 1 + k);
        } else if q < RICE_ESCAPE {
            self.put((1u64 << q) - 1, q + 1);
            self.put(u64::from(u) & ((1u64 << k) - 1), k);
        } else {
            self.put((1u64 << RICE_ESCAPE) - 1, RICE_ESCAPE);
            self.put(u64::from(u), 32);
        }
    }

    /// Ends the payload: the partial byte kept (zero padded), the reserve given back.
    fn finish(self) {
        let end = self.pos + usize::from(self.filled > 0);
        debug_assert!(end >= self.start);
        self.buf.truncate(end);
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
    // At most: a changed bit per group, 48 bits per Rice code (an escaped value), 122 per
    // escaped rotation.
    let max_bits = groups.len() * 123 + x_new.len() * 48;
    let mut w = FastBits::new(out, max_bits.div_ceil(8));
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
            w.put(u64::from(moved), 1);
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
                w.put(u64::from(idx_new[node]), 2);
                let same = idx_new[node] == s.idx[node];
                for c in first..first + 3 {
                    w.put(u64::from(x_new[c] as u32), u32::from(FINE_BITS));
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
                    code(&mut w, s, pred, c, x_new[c], zigzag(rot_res[c]));
                }
            }
        }
        for c in lin_first..end {
            code(
                &mut w,
                s,
                pred,
                c,
                x_new[c],
                zigzag(x_new[c].wrapping_sub(pred[c])),
            );
        }
    }
    w.finish();
}

/// Codes channel `c`'s residual `u` (zigzag) and takes the channel to `x`: its Rice code
/// with the parameter before the update, the update, the last change, the next
/// prediction. (The Rice state is kept in a local between the two parameters it gives.)
#[inline(always)]
fn code(w: &mut FastBits<'_>, s: &mut State, pred: &mut [i32], c: usize, x: i32, u: u32) {
    let mut r = s.rice[c];
    w.rice(u, r.k());
    r.update(u);
    s.rice[c] = r;
    let v = x.wrapping_sub(s.x[c]);
    s.v[c] = v;
    s.x[c] = x;
    pred[c] = predict(x, v, r.k(), true);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bits::{BitReader, BitWriter};

    #[test]
    fn fast_bits_are_the_bits_of_the_bit_writer() {
        let cases = [
            (0u32, 0u32),
            (1, 0),
            (5, 2),
            (300, 4),
            (65_535, 12),
            (1 << 23, 24),
            (u32::MAX, 3),
            (40, 0),
            (7, 1),
        ];
        let (mut fast, mut plain) = (vec![0xaa], vec![0xaa]);
        let mut a = FastBits::new(&mut fast, 64);
        let mut b = BitWriter::new(&mut plain);
        for &(u, k) in &cases {
            a.rice(u, k);
            b.rice(u, k);
            a.put(u64::from(u & 3), 2);
            b.write(u & 3, 2);
        }
        a.finish();
        b.finish();
        assert_eq!(fast, plain);
        let mut r = BitReader::new(&fast[1..]);
        for &(u, k) in &cases {
            assert_eq!(r.rice(k).unwrap(), u);
            assert_eq!(r.read(2).unwrap(), u & 3);
        }
    }
}
