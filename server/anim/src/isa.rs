//! Running the plane (structure-of-arrays) loops with the widest vector instructions the CPU
//! has.
//!
//! The loops in [`crate::pose_soa`] and `dense_keys` are written for 8-lane chunks
//! (`dense_keys::LANES`): the baseline x86-64 build runs each chunk as two SSE2 vectors, an
//! AVX2 build as one. [`isa_dispatch!`] compiles a function twice and picks at run time. Both
//! versions perform the same IEEE operations in the same order (AVX2 does not contract
//! `a * b + c` into a fused multiply-add; Rust never does), so the results are the same bits
//! on every CPU.
//!
//! Chunks stay 8 lanes wide with no AVX-512 copy: 16-lane chunks make the 65-joint character
//! tick about 15 % faster but the Fox crowd's blend spaces (24 joints, so 32 lanes instead
//! of 24) 12–16 % slower (docs/benchmarks.md). The batched jobs (`pose_batch`, characters in
//! the lanes) do have an AVX-512 copy, dispatched there with the level [`Isa::Avx512`].

use std::sync::atomic::{AtomicU8, Ordering};

/// The widest instruction set the dispatched functions may use: [`Isa::Avx512`] (whatever
/// the CPU has) unless [`set_max_isa`] lowers it (tests checking the narrower copies
/// against the same reference, benchmarks timing them). Every copy computes the same bits,
/// so lowering it changes speed only.
static MAX_ISA: AtomicU8 = AtomicU8::new(Isa::Avx512 as u8);

/// The instruction-set levels the crate's vector loops are compiled for (`isa_dispatch!`
/// and the batched jobs' copies).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum Isa {
    /// The baseline build (SSE2 on x86-64).
    Portable = 0,
    /// AVX2.
    Avx2 = 1,
    /// AVX-512F (the batched jobs of `pose_batch` only).
    Avx512 = 2,
}

impl Isa {
    /// The widest level, what [`allowed`] permits unless a test lowers it.
    #[cfg(test)]
    pub(crate) const BEST: Isa = Isa::Avx512;
}

/// Whether the dispatched functions may use `isa` (the CPU must also have it).
#[inline]
pub(crate) fn allowed(isa: Isa) -> bool {
    MAX_ISA.load(Ordering::Relaxed) >= isa as u8
}

/// Caps the instruction set every vector loop of the crate uses, process-wide, from the
/// next call on: [`Isa::Portable`] runs the baseline copies, [`Isa::Avx2`] at most the AVX2
/// ones, [`Isa::Avx512`] (the default) whatever the CPU has. Results are the same bits at
/// every level (tested), so this only changes speed: benchmarks use it to time the copies a
/// CPU without AVX-512 would run, and tests to check each copy.
pub fn set_max_isa(isa: Isa) {
    MAX_ISA.store(isa as u8, Ordering::Relaxed);
}

/// The cap [`set_max_isa`] last set ([`Isa::Avx512`] unless lowered).
pub fn max_isa() -> Isa {
    match MAX_ISA.load(Ordering::Relaxed) {
        0 => Isa::Portable,
        1 => Isa::Avx2,
        _ => Isa::Avx512,
    }
}

/// Defines `fn $name(args) -> R { body }` twice (portable, AVX2) and calls the AVX2 one when
/// the CPU supports it and [`allowed`] permits (each check is a cached atomic load).
macro_rules! isa_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn portable($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn avx2($($arg: $ty),*) {
                portable($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            if $crate::isa::allowed($crate::isa::Isa::Avx2)
                && std::arch::is_x86_feature_detected!("avx2")
            {
                // SAFETY: `avx2` only needs the CPU to support AVX2, checked on this line.
                #[allow(unsafe_code)]
                return unsafe { avx2($($arg),*) };
            }
            portable($($arg),*)
        }
    };
}

pub(crate) use isa_dispatch;
