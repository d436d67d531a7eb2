//! Bit-level reading and writing (least significant bit first within each byte), the Rice
//! and length-prefixed integer codes, and zigzag mapping.
//!
//! Bit `i` of a payload is `(byte[i / 8] >> (i % 8)) & 1`. The Python and TypeScript
//! decoders implement the same four primitives; see `docs/wire-format.md`.

use crate::CodecError;

/// Quotients at or above this are coded as an escape: `RICE_ESCAPE` one bits, then the
/// value in 32 raw bits.
pub const RICE_ESCAPE: u32 = 16;
/// The largest Rice parameter `k` the adaptive coder uses.
pub const MAX_RICE_K: u32 = 24;

/// Appends bits to a byte buffer.
#[derive(Debug)]
pub struct BitWriter<'a> {
    out: &'a mut Vec<u8>,
    acc: u64,
    filled: u32,
}

impl<'a> BitWriter<'a> {
    /// A writer appending to `out`.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        Self {
            out,
            acc: 0,
            filled: 0,
        }
    }

    /// Writes the low `n` bits of `value` (`n` ≤ 32).
    #[inline]
    pub fn write(&mut self, value: u32, n: u32) {
        debug_assert!(n <= 32);
        if n == 0 {
            return;
        }
        let v = u64::from(value) & ((1u64 << n) - 1);
        self.acc |= v << self.filled;
        self.filled += n;
        if self.filled >= 32 {
            self.out.extend_from_slice(&(self.acc as u32).to_le_bytes());
            self.acc >>= 32;
            self.filled -= 32;
        }
    }

    /// Writes one bit.
    #[inline]
    pub fn bit(&mut self, b: bool) {
        self.write(u32::from(b), 1);
    }

    /// Rice code of `u` with parameter `k`: the quotient `u >> k` in unary (ones ended by a
    /// zero), then the low `k` bits; quotients of [`RICE_ESCAPE`] or more are written as
    /// `RICE_ESCAPE` ones and `u` in 32 bits.
    #[inline]
    pub fn rice(&mut self, u: u32, k: u32) {
        let q = u >> k;
        if q < RICE_ESCAPE {
            // q ones then a zero: q + 1 bits.
            self.write((1u32 << q) - 1, q + 1);
            self.write(u, k);
        } else {
            self.write((1u32 << RICE_ESCAPE) - 1, RICE_ESCAPE);
            self.write(u, 32);
        }
    }

    /// Length-prefixed code: 6 bits giving the bit length `L` of `u` (0..=32), then the
    /// low `L - 1` bits of `u` (its top bit is implied).
    pub fn uvar(&mut self, u: u32) {
        let len = 32 - u.leading_zeros();
        self.write(len, 6);
        if len > 1 {
            self.write(u, len - 1);
        }
    }

    /// Flushes the last partial byte (zero padded).
    pub fn finish(self) {
        let bytes = self.filled.div_ceil(8) as usize;
        self.out.extend_from_slice(&self.acc.to_le_bytes()[..bytes]);
    }
}

/// Reads bits written by [`BitWriter`], failing with [`CodecError::Truncated`] past the end.
#[derive(Debug)]
pub struct BitReader<'a> {
    bytes: &'a [u8],
    /// Next byte to load into `buf`.
    next: usize,
    /// Buffered bits, least significant first.
    buf: u64,
    /// How many bits of `buf` are valid.
    avail: u32,
}

impl<'a> BitReader<'a> {
    /// A reader over `bytes`, starting at bit 0.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            next: 0,
            buf: 0,
            avail: 0,
        }
    }

    #[inline]
    fn refill(&mut self) {
        while self.avail <= 56 && self.next < self.bytes.len() {
            self.buf |= u64::from(self.bytes[self.next]) << self.avail;
            self.next += 1;
            self.avail += 8;
        }
    }

    /// Reads `n` bits (`n` ≤ 32).
    #[inline]
    pub fn read(&mut self, n: u32) -> Result<u32, CodecError> {
        if n == 0 {
            return Ok(0);
        }
        if n > self.avail {
            self.refill();
            if n > self.avail {
                return Err(CodecError::Truncated { what: "frame bits" });
            }
        }
        let v = self.buf & ((1u64 << n) - 1);
        self.buf >>= n;
        self.avail -= n;
        Ok(v as u32)
    }

    /// Reads one bit.
    #[inline]
    pub fn bit(&mut self) -> Result<bool, CodecError> {
        Ok(self.read(1)? == 1)
    }

    /// Reads a Rice code with parameter `k` (see [`BitWriter::rice`]).
    #[inline]
    pub fn rice(&mut self, k: u32) -> Result<u32, CodecError> {
        if self.avail <= RICE_ESCAPE {
            self.refill();
        }
        let ones = (!self.buf).trailing_zeros().min(self.avail);
        if ones >= RICE_ESCAPE {
            self.buf >>= RICE_ESCAPE;
            self.avail -= RICE_ESCAPE;
            return self.read(32);
        }
        if ones == self.avail {
            // The unary run reaches the end of the input without its closing zero.
            return Err(CodecError::Truncated { what: "frame bits" });
        }
        self.buf >>= ones + 1;
        self.avail -= ones + 1;
        let low = self.read(k)?;
        let v = (u64::from(ones) << k) | u64::from(low);
        u32::try_from(v).map_err(|_| CodecError::Malformed("Rice value exceeds 32 bits".into()))
    }

    /// Reads a length-prefixed code (see [`BitWriter::uvar`]).
    pub fn uvar(&mut self) -> Result<u32, CodecError> {
        let len = self.read(6)?;
        match len {
            0 => Ok(0),
            1 => Ok(1),
            2..=32 => Ok((1u32 << (len - 1)) | self.read(len - 1)?),
            _ => Err(CodecError::Malformed(format!(
                "integer length {len} is over 32 bits"
            ))),
        }
    }

    /// Checks that only zero padding (fewer than 8 bits) is left.
    pub fn finish(&self) -> Result<(), CodecError> {
        let left = self.avail as usize + 8 * (self.bytes.len() - self.next);
        if left >= 8 {
            return Err(CodecError::Malformed(format!(
                "{} unused bytes after the frame payload",
                left / 8
            )));
        }
        if self.buf != 0 {
            return Err(CodecError::Malformed("non-zero padding bits".into()));
        }
        Ok(())
    }
}

/// Maps a signed value to an unsigned one: 0, -1, 1, -2, 2 … → 0, 1, 2, 3, 4 …
#[inline]
pub fn zigzag(v: i32) -> u32 {
    ((v << 1) ^ (v >> 31)) as u32
}

/// The inverse of [`zigzag`].
#[inline]
pub fn unzigzag(u: u32) -> i32 {
    ((u >> 1) as i32) ^ -((u & 1) as i32)
}

/// Adaptive Rice parameter state of one channel (LOCO-I style): the sum `a` of recent
/// magnitudes and their count `n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RiceState {
    /// Sum of recent coded values (each capped at [`RICE_SAMPLE_CAP`]).
    pub a: u32,
    /// How many values `a` sums (1..=[`RICE_WINDOW`]).
    pub n: u32,
}

/// Each coded value adds at most this much to [`RiceState::a`].
pub const RICE_SAMPLE_CAP: u32 = 1 << 20;
/// When [`RiceState::n`] reaches this, `a` and `n` are halved.
pub const RICE_WINDOW: u32 = 8;

impl RiceState {
    /// The state a fresh chain starts with.
    pub const INITIAL: Self = Self { a: 1, n: 1 };

    /// The Rice parameter: the smallest `k` with `n << k >= a`, at most [`MAX_RICE_K`].
    #[inline]
    pub fn k(self) -> u32 {
        if self.a <= self.n {
            return 0;
        }
        // Shift n so its top bit lines up with a's; one more if that is still short.
        let k = self.n.leading_zeros() - self.a.leading_zeros();
        let k = if (self.n << k) >= self.a { k } else { k + 1 };
        k.min(MAX_RICE_K)
    }

    /// Updates the state after coding `u`.
    #[inline]
    pub fn update(&mut self, u: u32) {
        self.a += u.min(RICE_SAMPLE_CAP);
        self.n += 1;
        if self.n >= RICE_WINDOW {
            self.a >>= 1;
            self.n >>= 1;
        }
    }

    /// Whether a decoded state is one the encoder can produce.
    pub fn is_valid(self) -> bool {
        self.n >= 1 && self.n < RICE_WINDOW && self.a <= RICE_SAMPLE_CAP * RICE_WINDOW
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_of_every_code() {
        let mut buf = Vec::new();
        let mut w = BitWriter::new(&mut buf);
        let values = [0u32, 1, 2, 3, 7, 100, 65_535, 1 << 20, u32::MAX];
        for &v in &values {
            w.write(v & 0x1f, 5);
            w.rice(v, 3);
            w.uvar(v);
            w.bit(v % 2 == 0);
        }
        w.finish();
        let mut r = BitReader::new(&buf);
        for &v in &values {
            assert_eq!(r.read(5).unwrap(), v & 0x1f);
            assert_eq!(r.rice(3).unwrap(), v);
            assert_eq!(r.uvar().unwrap(), v);
            assert_eq!(r.bit().unwrap(), v % 2 == 0);
        }
        r.finish().unwrap();
        assert!(matches!(r.read(9), Err(CodecError::Truncated { .. })));
    }

    #[test]
    fn zigzag_is_a_bijection_at_the_extremes() {
        for v in [0, -1, 1, i32::MIN, i32::MAX, 12345, -12345] {
            assert_eq!(unzigzag(zigzag(v)), v);
        }
        assert_eq!(zigzag(-1), 1);
        assert_eq!(zigzag(1), 2);
    }

    #[test]
    fn closed_form_rice_parameter_is_the_smallest_k() {
        for n in 1..RICE_WINDOW {
            for a in (0..=RICE_SAMPLE_CAP * RICE_WINDOW)
                .step_by(997)
                .chain([0, 1, 2, 15, 16, 17])
            {
                let mut k = 0;
                while k < MAX_RICE_K && (n << k) < a {
                    k += 1;
                }
                assert_eq!(RiceState { a, n }.k(), k, "a={a} n={n}");
            }
        }
    }

    #[test]
    fn rice_parameter_tracks_magnitudes() {
        let mut s = RiceState::INITIAL;
        assert_eq!(s.k(), 0);
        for _ in 0..40 {
            s.update(1000);
        }
        // Mean 1000 → k = 10 (1 << 10 = 1024 ≥ 1000).
        assert_eq!(s.k(), 10);
        assert!(s.is_valid());
    }

    #[test]
    fn padding_and_leftover_bytes_are_rejected() {
        assert!(BitReader::new(&[0, 0]).finish().is_err());
        let mut r = BitReader::new(&[0b1000_0001]);
        r.read(1).unwrap();
        assert!(r.finish().is_err(), "set padding bit");
    }
}
