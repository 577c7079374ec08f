//! Run-time CPU feature checks for the hand-dispatched kernels (the point-mass
//! filter's CPU backend, the Lucas–Kanade tracker). The committed build targets plain
//! x86_64; kernels written as fixed-width lane loops are compiled a second time with
//! `#[target_feature(enable = "avx2")]` and chosen here, once per process. AVX2 without
//! FMA changes the vector width only, never the arithmetic: both builds give the same
//! bits.

/// Whether the CPU supports AVX2 (checked once; always false off x86_64).
pub fn has_avx2() -> bool {
    #[cfg(test)]
    if PLAIN.with(|p| p.get()) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static AVX2: OnceLock<bool> = OnceLock::new();
        *AVX2.get_or_init(|| std::arch::is_x86_feature_detected!("avx2"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Defines the function written inside it so that its body runs compiled for AVX2
/// when [`has_avx2`] says the CPU has it, else as the plain build of the same body.
/// Its arguments should be distinct slices: their `noalias` lets the compiler
/// vectorise the body's elementwise loops without run-time overlap checks.
macro_rules! avx2_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),* $(,)?) $(-> $r:ty)? $body:block) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($a: $t),*) $(-> $r)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body($($a: $t),*) $(-> $r)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                fn avx2($($a: $t),*) $(-> $r)? {
                    body($($a),*)
                }
                if $crate::simd::has_avx2() {
                    // SAFETY: the CPU supports AVX2 (checked at run time just above).
                    return unsafe { avx2($($a),*) };
                }
            }
            body($($a),*)
        }
    };
}
pub(crate) use avx2_dispatch;

#[cfg(test)]
thread_local! {
    static PLAIN: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with [`has_avx2`] false on this thread (tests: the plain build of a
/// dispatched kernel, to compare with the AVX2 one).
#[cfg(test)]
pub(crate) fn plain<R>(f: impl FnOnce() -> R) -> R {
    PLAIN.with(|p| p.set(true));
    let r = f();
    PLAIN.with(|p| p.set(false));
    r
}
