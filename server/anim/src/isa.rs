//! Running the plane (structure-of-arrays) loops with the widest vector instructions the CPU
//! has.
//!
//! The loops in [`crate::pose_soa`] and `dense_keys` are written for [`crate::pose_soa`]'s
//! 8-lane chunks: the baseline x86-64 build runs each chunk as two SSE2 vectors, an AVX2 build
//! as one. [`isa_dispatch!`] compiles a function twice and picks at run time. Both versions
//! perform the same IEEE operations in the same order (AVX2 does not contract `a * b + c`
//! into a fused multiply-add; Rust never does), so the results are the same bits on every
//! CPU.

/// Defines `fn $name(args) -> R { body }` twice, once with AVX2 enabled, and calls the AVX2
/// one when the CPU supports it (the check is a cached atomic load).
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
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: `avx2` only needs the CPU to support AVX2, checked on this line.
                #[allow(unsafe_code)]
                return unsafe { avx2($($arg),*) };
            }
            portable($($arg),*)
        }
    };
}

pub(crate) use isa_dispatch;
