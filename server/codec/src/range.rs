//! The binary range coder of the range-coded delta frames (versions 2 and 3), and the
//! binarisation of residuals with its static probability tables.
//!
//! The coder is LZMA's (a 32-bit range, 11-bit probabilities of a 0, bytes most significant
//! first, carries propagated by the encoder), with two changes that save bytes on frames of
//! a few dozen bytes: LZMA's leading zero byte is not written, and the end is flushed with
//! the fewest bytes that still decode: the encoder picks, in its final interval, the value
//! with the most trailing zero bits and drops trailing zero bytes, which the decoder reads
//! back as zeros past the end. Probabilities are static (no adaptation), so the chain state
//! a keyframe carries is the same as in version 1; the scale of each channel still comes from
//! its adaptive Rice state `k`. `docs/wire-format.md` §5 specifies every step.

use crate::CodecError;

/// Bits of a probability: `p` in `1..2048` is the chance of a 0 times 2048.
pub const PROB_BITS: u32 = 11;
const TOP: u32 = 1 << 24;

/// Appends range-coded decisions to a byte buffer.
///
/// LZMA's encoder keeps the byte it last shifted out back (its cache, and a count of 0xFF
/// bytes after it) until it knows no carry can reach it. This one writes every byte at once
/// and, when a carry comes, adds it to the bytes already written (turning trailing 0xFF
/// bytes into 0x00): the same bytes, with the common path free of that bookkeeping.
#[derive(Debug)]
pub struct RangeWriter<'a> {
    out: &'a mut Vec<u8>,
    start: usize,
    /// The low end of the interval: 32 bits and a carry in bit 32.
    low: u64,
    range: u32,
}

impl<'a> RangeWriter<'a> {
    /// A writer appending to `out`.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        let start = out.len();
        Self {
            out,
            start,
            low: 0,
            range: u32::MAX,
        }
    }

    /// Shifts the top byte of `low` out while the range is under 2^24.
    #[inline(always)]
    fn normalize(&mut self) {
        while self.range < TOP {
            self.range <<= 8;
            self.shift_low();
        }
    }

    #[inline(always)]
    fn shift_low(&mut self) {
        if self.low >> 32 != 0 {
            self.low &= 0xFFFF_FFFF;
            carry(&mut self.out[self.start..]);
        }
        self.out.push((self.low >> 24) as u8);
        self.low = (self.low << 8) & 0xFFFF_FFFF;
    }

    /// Codes `bit` with `p0` (the chance of a 0, in `1..2048`).
    #[inline(always)]
    pub fn bit(&mut self, p0: u16, bit: bool) {
        let bound = (self.range >> PROB_BITS) * u32::from(p0);
        // Branch-free: the bits of a residual are not predictable.
        let mask = 0u32.wrapping_sub(u32::from(bit));
        self.low += u64::from(bound & mask);
        self.range = ((self.range - bound) & mask) | (bound & !mask);
        self.normalize();
    }

    /// Codes the low `n` bits of `value` (`n` ≤ 32), most significant first, each with
    /// probability one half.
    #[inline(always)]
    pub fn bypass(&mut self, value: u32, n: u32) {
        if n < 8 && (self.range >> n) >= TOP {
            // No renormalisation falls inside: the same halvings and sums without its checks.
            for i in (0..n).rev() {
                self.range >>= 1;
                self.low += u64::from(self.range & 0u32.wrapping_sub((value >> i) & 1));
            }
            return;
        }
        self.bypass_slow(value, n);
    }

    #[inline(always)]
    fn bypass_slow(&mut self, value: u32, n: u32) {
        for i in (0..n).rev() {
            self.range >>= 1;
            self.low += u64::from(self.range & 0u32.wrapping_sub((value >> i) & 1));
            self.normalize();
        }
    }

    /// Ends the payload: on the highest multiple of 2^24 in the final interval (there is
    /// one, as the range is at least 2^24), without its three zero low bytes.
    pub fn finish(mut self) {
        let high = self.low + u64::from(self.range) - 1;
        self.low = high & !(u64::from(TOP) - 1);
        debug_assert!(self.low >= high + 1 - u64::from(self.range));
        // The top byte of `low`; its three low bytes are zero and left out.
        self.shift_low();
    }
}

/// Adds a carry to the bytes of a payload written so far. It never passes the first byte
/// (LZMA's leading byte, which this coder does not write, is always 0: `low + range` starts
/// below 2^32 and no decision raises it). Not a method, so that a writer's state can stay in
/// registers (a writer whose address went to an out-of-line call could not).
#[cold]
#[inline(never)]
fn carry(payload: &mut [u8]) {
    for b in payload.iter_mut().rev() {
        let (v, overflow) = b.overflowing_add(1);
        *b = v;
        if !overflow {
            return;
        }
    }
    debug_assert!(false, "carry past the first byte of the payload");
}

/// Reads decisions written by [`RangeWriter`]; bytes past the end read as zeros.
#[derive(Debug)]
pub struct RangeReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    range: u32,
    code: u32,
}

impl<'a> RangeReader<'a> {
    /// A reader over a payload.
    pub fn new(bytes: &'a [u8]) -> Self {
        let mut r = Self {
            bytes,
            pos: 0,
            range: u32::MAX,
            code: 0,
        };
        for _ in 0..4 {
            r.code = (r.code << 8) | u32::from(r.next());
        }
        r
    }

    #[inline]
    fn next(&mut self) -> u8 {
        let b = self.bytes.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        b
    }

    #[inline]
    fn normalize(&mut self) {
        while self.range < TOP {
            self.range <<= 8;
            self.code = (self.code << 8) | u32::from(self.next());
        }
    }

    /// Reads a decision coded with `p0`.
    #[inline]
    pub fn bit(&mut self, p0: u16) -> bool {
        let bound = (self.range >> PROB_BITS) * u32::from(p0);
        let bit = self.code >= bound;
        let mask = 0u32.wrapping_sub(u32::from(bit));
        self.code -= bound & mask;
        self.range = ((self.range - bound) & mask) | (bound & !mask);
        self.normalize();
        bit
    }

    /// Reads `n` bypass bits (most significant first).
    pub fn bypass(&mut self, n: u32) -> u32 {
        let mut v = 0u32;
        let batch = n < 8 && (self.range >> n) >= TOP;
        for _ in 0..n {
            self.range >>= 1;
            let bit = self.code >= self.range;
            self.code -= self.range & 0u32.wrapping_sub(u32::from(bit));
            v = (v << 1) | u32::from(bit);
            if !batch {
                self.normalize();
            }
        }
        v
    }

    /// Checks the end of the payload: exactly three bytes read past it, and the coder's
    /// value inside its range.
    ///
    /// # Errors
    /// [`CodecError::Truncated`] when more were read (the payload was cut short),
    /// [`CodecError::Malformed`] when fewer (bytes left over) or the value is not a code.
    pub fn finish(&self) -> Result<(), CodecError> {
        let end = self.bytes.len() + 3;
        if self.pos > end {
            return Err(CodecError::Truncated {
                what: "range-coded payload",
            });
        }
        if self.pos < end {
            return Err(CodecError::Malformed(format!(
                "{} unused bytes after the range-coded payload",
                end - self.pos
            )));
        }
        if self.code >= self.range {
            return Err(CodecError::Malformed(
                "range-coded payload is not a valid code (value outside the range)".into(),
            ));
        }
        Ok(())
    }
}

/// Chance (of 2048) that a group with no change in its last coded frame has none now
/// either.
pub const P_UNCHANGED: u16 = 1731;
/// Chance (of 2048) that a moving rotation is not sent exactly (no escape).
pub const P_NO_ESCAPE: u16 = 2032;
/// Chance (of 2048) that a residual is 0, by class (0 rotation, 1 other channels) and the
/// channel's Rice parameter `k` (capped at 16).
pub const P_ZERO: [[u16; 17]; 2] = [
    [
        1193, 602, 394, 233, 130, 71, 42, 25, 21, 16, 20, 41, 78, 89, 512, 1024, 1024,
    ],
    [
        765, 567, 381, 239, 140, 67, 31, 16, 16, 16, 46, 44, 410, 1024, 1024, 1024, 1024,
    ],
];
/// Lowest and highest `j − k` the prefix and mantissa tables tell apart.
pub const SPAN: (i32, i32) = (-6, 8);
const SPAN_LEN: usize = (SPAN.1 - SPAN.0 + 1) as usize;
/// Chance (of 2048) that a magnitude's bit length `c` stops at `j` (`c == j`, knowing
/// `c ≥ j`), by `min(k, 2)` and `j − k` (clamped to [`SPAN`]).
pub const P_STOP: [[u16; SPAN_LEN]; 3] = [
    [
        1024, 1024, 1024, 1024, 1024, 1024, 1024, 1558, 1810, 724, 519, 547, 512, 644, 963,
    ],
    [
        1024, 1024, 1024, 1024, 1024, 1024, 1251, 1879, 1925, 1635, 1024, 731, 1434, 1024, 1024,
    ],
    [
        50, 89, 159, 294, 551, 974, 1544, 1822, 1812, 1604, 1427, 1321, 1365, 819, 1536,
    ],
];
/// Chance (of 2048) that the bit below a magnitude's leading one is 0, by `min(k, 2)` and
/// `c − k` (clamped to [`SPAN`]).
pub const P_MANTISSA_ZERO: [[u16; SPAN_LEN]; 3] = [
    [
        1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024, 1800, 1481, 1275, 1142, 1155, 1245, 1229,
    ],
    [
        1024, 1024, 1024, 1024, 1024, 1024, 1024, 1578, 1802, 1761, 1463, 683, 1536, 683, 1365,
    ],
    [
        1053, 1047, 1052, 1051, 1088, 1177, 1369, 1631, 1712, 1552, 1726, 878, 1593, 683, 1536,
    ],
];

#[inline]
fn span(d: i32) -> usize {
    (d.clamp(SPAN.0, SPAN.1) - SPAN.0) as usize
}

/// Writes residual `r` of a channel of class `class` (0 rotation, 1 other) whose Rice
/// parameter is `k`: zero or not; the sign (bypass); the bit length `c` of `|r|` as stops
/// at j = 1, 2, … (up to 31); the bit below the leading one; the other `c − 2` bits
/// (bypass).
#[inline(always)]
pub fn write_residual(w: &mut RangeWriter<'_>, r: i32, k: u32, class: usize) {
    let k = k as i32;
    let mag = r.unsigned_abs();
    w.bit(P_ZERO[class][k.min(16) as usize], mag != 0);
    if mag == 0 {
        return;
    }
    w.bypass(u32::from(r < 0), 1);
    let c = 32 - mag.leading_zeros() as i32;
    let kc = k.min(2) as usize;
    for j in 1..31 {
        let more = c > j;
        w.bit(P_STOP[kc][span(j - k)], more);
        if !more {
            break;
        }
    }
    if c >= 2 {
        w.bit(P_MANTISSA_ZERO[kc][span(c - k)], (mag >> (c - 2)) & 1 == 1);
        w.bypass(mag, (c - 2) as u32);
    }
}

/// Reads what [`write_residual`] writes.
#[inline]
pub fn read_residual(r: &mut RangeReader<'_>, k: u32, class: usize) -> i32 {
    let k = k as i32;
    if !r.bit(P_ZERO[class][k.min(16) as usize]) {
        return 0;
    }
    let negative = r.bypass(1) == 1;
    let kc = k.min(2) as usize;
    let mut c = 1;
    while c < 31 && r.bit(P_STOP[kc][span(c - k)]) {
        c += 1;
    }
    let mut mag = 1u32;
    if c >= 2 {
        mag = (mag << 1) | u32::from(r.bit(P_MANTISSA_ZERO[kc][span(c - k)]));
        let rest = (c - 2) as u32;
        mag = (mag << rest) | r.bypass(rest);
    }
    // |r| < 2^31, so the negation cannot overflow.
    let m = mag as i32;
    if negative { -m } else { m }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little deterministic generator (splitmix64).
    fn rng(seed: &mut u64) -> u64 {
        *seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    #[test]
    fn decisions_bypass_bits_and_residuals_round_trip() {
        let mut seed = 7;
        let (mut cuts, mut cuts_refused) = (0, 0);
        for case in 0..400 {
            let n = (rng(&mut seed) % 300) as usize;
            let ops: Vec<(u16, bool, i32, u32)> = (0..n)
                .map(|_| {
                    let p = 1 + (rng(&mut seed) % 2047) as u16;
                    let bit = rng(&mut seed) % 2048 >= u64::from(p);
                    let shift = rng(&mut seed) % 31;
                    let r = (rng(&mut seed) >> (33 + shift)) as i32
                        * if rng(&mut seed) & 1 == 1 { -1 } else { 1 };
                    (p, bit, r, (rng(&mut seed) % 25) as u32)
                })
                .collect();
            let mut out = vec![0xAB];
            let mut w = RangeWriter::new(&mut out);
            for &(p, bit, r, k) in &ops {
                w.bit(p, bit);
                write_residual(&mut w, r, k, (k & 1) as usize);
                w.bypass(r as u32, k);
            }
            w.finish();
            assert_eq!(out[0], 0xAB, "case {case}: bytes before the payload kept");
            let payload = &out[1..];
            let mut rd = RangeReader::new(payload);
            for (i, &(p, bit, r, k)) in ops.iter().enumerate() {
                assert_eq!(rd.bit(p), bit, "case {case} op {i}");
                assert_eq!(read_residual(&mut rd, k, (k & 1) as usize), r);
                let mask = if k == 0 { 0 } else { u32::MAX >> (32 - k) };
                assert_eq!(rd.bypass(k), r as u32 & mask);
            }
            rd.finish().unwrap();
            // Cut short or with a byte more: refused.
            if !payload.is_empty() {
                let mut cut = RangeReader::new(&payload[..payload.len() - 1]);
                for &(p, _, _, k) in &ops {
                    cut.bit(p);
                    read_residual(&mut cut, k, (k & 1) as usize);
                    cut.bypass(k);
                }
                cuts += 1;
                cuts_refused += usize::from(cut.finish().is_err());
            }
            let mut longer = payload.to_vec();
            longer.push(1);
            let mut more = RangeReader::new(&longer);
            for &(p, _, _, k) in &ops {
                more.bit(p);
                read_residual(&mut more, k, (k & 1) as usize);
                more.bypass(k);
            }
            assert!(more.finish().is_err(), "case {case}");
        }
        // A payload cut by its last byte decodes other decisions, which usually read a
        // different number of bytes: almost always refused (no end marker makes it certain).
        eprintln!("{cuts_refused} of {cuts} cut payloads refused");
        assert!(cuts_refused * 100 >= cuts * 95, "{cuts_refused} of {cuts}");
    }

    /// LZMA's range encoder in its usual form (a cached byte and a count of pending 0xFF
    /// bytes), the reference the writer's bytes must equal.
    struct Lzma {
        out: Vec<u8>,
        low: u64,
        range: u32,
        cache: u8,
        pending: u64,
        first: bool,
        /// Carries that went into the cached byte or pending 0xFF bytes.
        carries: usize,
    }

    impl Lzma {
        fn new() -> Self {
            Self {
                out: Vec::new(),
                low: 0,
                range: u32::MAX,
                cache: 0,
                pending: 1,
                first: true,
                carries: 0,
            }
        }
        fn shift_low(&mut self) {
            if (self.low as u32) < 0xFF00_0000 || (self.low >> 32) != 0 {
                let carry = (self.low >> 32) as u8;
                self.carries += usize::from(carry);
                let mut byte = self.cache;
                loop {
                    if self.first {
                        self.first = false;
                    } else {
                        self.out.push(byte.wrapping_add(carry));
                    }
                    byte = 0xFF;
                    self.pending -= 1;
                    if self.pending == 0 {
                        break;
                    }
                }
                self.cache = (self.low >> 24) as u8;
            }
            self.pending += 1;
            self.low = (self.low & 0x00FF_FFFF) << 8;
        }
        fn normalize(&mut self) {
            while self.range < TOP {
                self.range <<= 8;
                self.shift_low();
            }
        }
        fn bit(&mut self, p0: u16, bit: bool) {
            let bound = (self.range >> PROB_BITS) * u32::from(p0);
            if bit {
                self.low += u64::from(bound);
                self.range -= bound;
            } else {
                self.range = bound;
            }
            self.normalize();
        }
        fn bypass(&mut self, value: u32, n: u32) {
            for i in (0..n).rev() {
                self.range >>= 1;
                if (value >> i) & 1 == 1 {
                    self.low += u64::from(self.range);
                }
                self.normalize();
            }
        }
        fn finish(mut self) -> (Vec<u8>, usize) {
            let high = self.low + u64::from(self.range) - 1;
            self.low = high & !(u64::from(TOP) - 1);
            for _ in 0..5 {
                self.shift_low();
            }
            let len = self.out.len();
            self.out.truncate(len - 3);
            (self.out, self.carries)
        }
    }

    #[test]
    fn bytes_equal_lzmas_encoder_with_its_carries() {
        let mut seed = 11;
        let mut carries = 0;
        for case in 0..2000 {
            let n = (rng(&mut seed) % 400) as usize;
            // Skewed decisions, so that runs of 0xFF bytes and carries into them happen.
            let skew = 1 + rng(&mut seed) % 64;
            let mut out = vec![0x5A];
            let mut w = RangeWriter::new(&mut out);
            let mut reference = Lzma::new();
            for _ in 0..n {
                let p = if rng(&mut seed).is_multiple_of(4) {
                    1 + (rng(&mut seed) % 2047) as u16
                } else {
                    skew as u16
                };
                let bit = rng(&mut seed) % 2048 >= u64::from(p);
                w.bit(p, bit);
                reference.bit(p, bit);
                if rng(&mut seed).is_multiple_of(8) {
                    let (v, k) = (rng(&mut seed) as u32, (rng(&mut seed) % 25) as u32);
                    w.bypass(v, k);
                    reference.bypass(v, k);
                }
            }
            w.finish();
            let (expected, c) = reference.finish();
            carries += c;
            assert_eq!(out[0], 0x5A);
            assert_eq!(&out[1..], &expected[..], "case {case}");
        }
        assert!(carries > 100, "only {carries} carries exercised");
    }

    #[test]
    fn likely_decisions_cost_a_fraction_of_a_bit() {
        let mut out = Vec::new();
        let mut w = RangeWriter::new(&mut out);
        for _ in 0..8000 {
            w.bit(2017, false);
        }
        w.finish();
        // -log2(2017/2048) = 0.022 bits each: about 22 bytes.
        assert!(out.len() < 30, "{} bytes", out.len());
        let mut empty = Vec::new();
        RangeWriter::new(&mut empty).finish();
        assert_eq!(empty.len(), 1);
        RangeReader::new(&empty).finish().unwrap();
    }

    #[test]
    fn garbage_is_caught_at_the_end_or_decodes_never_panics() {
        assert!(RangeReader::new(&[5, 0]).finish().is_err());
        let mut r = RangeReader::new(&[0xFF; 4]);
        for _ in 0..40 {
            r.bit(2000);
        }
        // Decoding garbage either stays consistent or is caught at the end; never a panic.
        let _ = r.finish();
    }
}
