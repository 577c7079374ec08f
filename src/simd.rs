//! Run-time CPU feature checks for the hand-dispatched kernels (the point-mass
//! filter's CPU backend, the Lucas–Kanade tracker). The committed build targets plain
//! x86_64; kernels written as fixed-width lane loops are compiled a second time with
//! `#[target_feature(enable = "avx2")]` and chosen here, once per process. AVX2 without
//! FMA changes the vector width only, never the arithmetic: both builds give the same
//! bits.

/// Whether the CPU supports AVX2 (checked once; always false off x86_64).
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static AVX2: OnceLock<bool> = OnceLock::new();
        *AVX2.get_or_init(|| std::arch::is_x86_feature_detected!("avx2"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Defines `fn $name(args) -> R` that runs `$body(args)` compiled for AVX2 when
/// [`has_avx2`] says the CPU has it, else the plain build of the same body. `$body`
/// should be `#[inline(always)]` so that it is compiled into both; its arguments should
/// be distinct slices (their `noalias` lets the compiler vectorise without run-time
/// overlap checks).
macro_rules! avx2_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),* $(,)?) $(-> $r:ty)? = $body:ident;) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name($($a: $t),*) $(-> $r)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                fn avx2($($a: $t),*) $(-> $r)? {
                    $body($($a),*)
                }
                if $crate::simd::has_avx2() {
                    // SAFETY: the CPU supports AVX2 (checked at run time just above).
                    return unsafe { avx2($($a),*) };
                }
            }
            $body($($a),*)
        }
    };
}
pub(crate) use avx2_dispatch;
