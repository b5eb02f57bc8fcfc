//! The fast engine's kernel ([`Engine::Fast`](crate::Engine::Fast)): the repulsion weight
//! `½(1 − tanh(x))` evaluated as the algebraically identical logistic `1/(1 + e^{2x})`, with the
//! crate's own `exp` (Cody–Waite range reduction and a degree-13 Taylor polynomial, separate
//! multiplies and adds only), and the herder sum vectorised across targets.
//!
//! Every variant ([`Isa`]) performs the same IEEE operations in the same order on each lane (no
//! FMA, no reassociation; `sqrt` and `/` are correctly rounded everywhere), so the portable,
//! AVX2 and AVX-512F kernels give the same bits on every x86-64, and so does the scalar
//! [`pair_coef`] used by the cell list.
//!
//! Accuracy: [`kernel_weight_fast`] is within `1e-15` (absolute) of `½(1 − tanh(x))` for every
//! `x` (`tests/fast.rs` checks a dense grid); the reasoning is at [`pair_coef`].
//!
//! ```
//! use shepherd_sim::fast::kernel_weight_fast;
//! use shepherd_sim::kernel::kernel_weight;
//! for d in [0.0, 1.0, 2.5, 3.0, 10.0, 1e6] {
//!     assert!((kernel_weight_fast(d, 5.0, 2.5) - kernel_weight(d, 5.0, 2.5)).abs() < 1e-15);
//! }
//! assert_eq!(kernel_weight_fast(1e300, 5.0, 2.5), 0.0); // far away: exactly zero
//! ```

use crate::Vec2;

/// The instruction set the fast kernel is compiled for, chosen once per process from what the
/// CPU has. Every variant gives bit-identical results; only the vector width differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// Plain Rust, whatever the target's baseline vectorises to (SSE2 on x86-64: 2 lanes).
    Portable,
    /// AVX2: 4 lanes.
    Avx2,
    /// AVX-512F: 8 lanes.
    Avx512,
}

impl Isa {
    /// The widest variant this CPU runs (checked once; [`Isa::Portable`] off x86-64).
    /// `SHEPHERD_SIM_ISA=portable|avx2|avx512` caps it (for benchmarks and tests); a value the
    /// CPU cannot run, or an unknown one, is ignored.
    pub fn detected() -> Isa {
        use std::sync::OnceLock;
        static ISA: OnceLock<Isa> = OnceLock::new();
        *ISA.get_or_init(|| {
            let avail = Isa::available();
            let best = avail.last().copied().unwrap_or(Isa::Portable);
            match std::env::var("SHEPHERD_SIM_ISA").as_deref() {
                Ok("portable") => Isa::Portable,
                Ok("avx2") if avail.contains(&Isa::Avx2) => Isa::Avx2,
                _ => best,
            }
        })
    }

    /// Every variant this CPU can run, narrowest first (always starts with [`Isa::Portable`]).
    pub fn available() -> Vec<Isa> {
        #[allow(unused_mut)]
        let mut v = vec![Isa::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                v.push(Isa::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                v.push(Isa::Avx512);
            }
        }
        v
    }

    /// Whether this CPU runs `self`.
    pub fn is_available(self) -> bool {
        Isa::available().contains(&self)
    }
}

/// `y` is clamped to `±Y_MAX` before the range reduction, so that `2^k` stays a normal number;
/// at `y ≥ Y_MAX` (`e^y > 1e307`) the weight is set to exactly 0 (it is below `1e-307`).
const Y_MAX: f64 = 708.0;

/// From `y ≥ Y_ZERO` on the weight is set to exactly 0: it is below `e^{-40}` ≈ 4.2e-18 there,
/// far inside the engine's `1e-15` bound, and the exact engine's weight `½(1 − tanh x)` is already
/// exactly 0 from `y = 2x ≈ 38.1` on (`tanh` rounds to 1). A vector whose lanes are all that far
/// skips the `exp` (most pairs of a spread layout), with the same result as computing it.
const Y_ZERO: f64 = 40.0;
/// `1.5·2^52`: adding it rounds a number of magnitude `< 2^51` to an integer (ties to even),
/// and leaves that integer in the low mantissa bits.
const MAGIC: f64 = 6_755_399_441_055_744.0;
const INV_LN2: f64 = std::f64::consts::LOG2_E;
/// `ln 2` split in two (fdlibm's `ln2_hi`, `ln2_lo`): `ln2_hi` has 21 trailing zero bits, so
/// `k·ln2_hi` is exact for `|k| < 2^21` and `y − k·ln2_hi` is exact (Sterbenz).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// `1/k!`, `k = 13, 12, …, 2` (`C[13 − k]`; the coefficients of `ρ⁰` and `ρ¹`, 1 and 1, are
/// inline).
const C: [f64; 12] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    1.0 / 2.0,
];

/// The force coefficient of one pair: `w(r)/r` with `w = 1/(1 + e^y)`, `y = (r − λ)·s`,
/// `s = 2β/λ`, `r = √(dx² + dy²)`; the pair's force is `(dx, dy)·coef`. Zero when `r = 0` (a
/// herder on the target: zero force, as in the exact kernel) and when `y ≥ 40` (weight below
/// 4.2e-18; the exact kernel's `tanh` has rounded to 1 from `y ≈ 38.1` on). Never NaN for finite input.
///
/// The operations, in this order, are those of every vectorised variant.
///
/// Accuracy of the weight (what `tests/fast.rs` checks): `e^y = 2^k·e^ρ` with `k = round(y/ln 2)`
/// and `ρ = y − k·ln 2 ∈ [−0.347, 0.347]`, computed as `(y − k·ln2_hi) − k·ln2_lo` (first step
/// exact, error of the second ≤ ½ ulp(ρ) ≈ 3e-17, `ln2_hi + ln2_lo` is `ln 2` to 1e-27
/// relative). The degree-13 Taylor polynomial truncates at `ρ¹⁴/14! ≤ 4.2e-18`, and its
/// Estrin evaluation adds a few ulps (≤ 4.4e-16 relative); scaling by `2^k` is exact. So `e^y`
/// carries a relative error `ε ≤ 5e-16`, and since `|∂w/∂ ln e^y| = w(1 − w) ≤ ¼` the weight
/// has an absolute error ≤ `ε/4 + ½ ulp(w)` ≈ 2.4e-16. The exact kernel `½(1 − tanh x)` itself
/// carries up to `½ ulp(1 − tanh x) + ½·ulp(tanh)` ≈ 2.2e-16 near `x → −∞`, so the two differ
/// by less than `1e-15` everywhere (the rounding of `x` resp. `y` enters both alike: `|∂w/∂x| ≤ ½`,
/// the ulp of `x` times `w(1 − w)` is below 1e-16 at every `x`).
#[inline(always)]
pub fn pair_coef(dx: f64, dy: f64, lambda: f64, s: f64) -> f64 {
    // SAFETY: the `f64` lanes use no instruction-set extension.
    unsafe { coef_v(dx, dy, lambda, s) }
}

/// `e^y` for `y` clamped to `[−708, 708]` (so never inf or 0), by the steps of [`pair_coef`].
#[inline(always)]
fn exp_clamped(y: f64) -> f64 {
    // SAFETY: the `f64` lanes use no instruction-set extension.
    unsafe { exp_v(y) }
}

/// Lane-wise IEEE operations, implemented for `f64` (one lane), AVX2's `__m256d` and AVX-512F's
/// `__m512d`, each a single correctly rounded instruction per lane, so every implementation
/// gives the same bits. Unsafe: the vector ones need their CPU feature. (Also used by
/// [`crate::batch`], whose extra operations below are exact bit manipulations or selections.)
pub(crate) trait Lanes: Copy {
    /// Lanes per value.
    const N: usize;
    unsafe fn splat(x: f64) -> Self;
    unsafe fn load(p: *const f64) -> Self;
    unsafe fn store(self, p: *mut f64);
    unsafe fn add(self, b: Self) -> Self;
    unsafe fn sub(self, b: Self) -> Self;
    unsafe fn mul(self, b: Self) -> Self;
    unsafe fn div(self, b: Self) -> Self;
    unsafe fn sqrt(self) -> Self;
    /// `if self < b { self } else { b }` (so `b` for NaN).
    unsafe fn min(self, b: Self) -> Self;
    /// `if self > b { self } else { b }` (so `b` for NaN).
    unsafe fn max(self, b: Self) -> Self;
    /// `f64::from_bits((self.to_bits() + 1023) << 52)` (wrapping).
    unsafe fn exp2_bits(self) -> Self;
    /// `if r > 0 && y < y_max { self } else { 0 }`.
    unsafe fn keep(self, r: Self, y: Self, y_max: Self) -> Self;
    /// Whether every lane has `self ≥ b` (false for a NaN lane).
    unsafe fn all_ge(self, b: Self) -> bool;
    /// `if self < b { x } else { y }` lane-wise.
    unsafe fn select_lt(self, b: Self, x: Self, y: Self) -> Self;
    /// The lane's bits `w` as a `u64`: `f64::from_bits((w >> 12) | 1.0f64.to_bits())`, a
    /// number in `[1, 2)` whose 52 mantissa bits are the top 52 bits of `w`.
    unsafe fn one_to_two_from_bits(self) -> Self;
    /// For a positive normal `x`: its binary exponent as an `f64` (`⌊log2 x⌋`, exact) and its
    /// mantissa `x·2^−e ∈ [1, 2)` (exact).
    unsafe fn exponent_mantissa(self) -> (Self, Self);
}

/// `1.0f64.to_bits()`, and the mask of the 52 mantissa bits.
const ONE_BITS: u64 = 0x3ff0_0000_0000_0000;
const MANT_MASK: u64 = 0x000f_ffff_ffff_ffff;
/// `2^52` as bits: or-ing a 12-bit integer `i` into its mantissa gives `2^52 + i` exactly.
const TWO52_BITS: u64 = 0x4330_0000_0000_0000;
/// `2^52 + 1023`: subtracted from `2^52 + biased exponent` gives the exponent exactly.
const TWO52_PLUS_BIAS: f64 = 4_503_599_627_371_519.0;

impl Lanes for f64 {
    const N: usize = 1;
    #[inline(always)]
    unsafe fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self {
        // SAFETY: the caller passes a valid pointer.
        unsafe { *p }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f64) {
        // SAFETY: the caller passes a valid pointer.
        unsafe { *p = self }
    }
    #[inline(always)]
    unsafe fn add(self, b: Self) -> Self {
        self + b
    }
    #[inline(always)]
    unsafe fn sub(self, b: Self) -> Self {
        self - b
    }
    #[inline(always)]
    unsafe fn mul(self, b: Self) -> Self {
        self * b
    }
    #[inline(always)]
    unsafe fn div(self, b: Self) -> Self {
        self / b
    }
    #[inline(always)]
    unsafe fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    unsafe fn min(self, b: Self) -> Self {
        if self < b { self } else { b }
    }
    #[inline(always)]
    unsafe fn max(self, b: Self) -> Self {
        if self > b { self } else { b }
    }
    #[inline(always)]
    unsafe fn exp2_bits(self) -> Self {
        f64::from_bits(self.to_bits().wrapping_add(1023) << 52)
    }
    #[inline(always)]
    unsafe fn keep(self, r: Self, y: Self, y_max: Self) -> Self {
        if r > 0.0 && y < y_max { self } else { 0.0 }
    }
    #[inline(always)]
    unsafe fn all_ge(self, b: Self) -> bool {
        self >= b
    }
    #[inline(always)]
    unsafe fn select_lt(self, b: Self, x: Self, y: Self) -> Self {
        if self < b { x } else { y }
    }
    #[inline(always)]
    unsafe fn one_to_two_from_bits(self) -> Self {
        f64::from_bits((self.to_bits() >> 12) | ONE_BITS)
    }
    #[inline(always)]
    unsafe fn exponent_mantissa(self) -> (Self, Self) {
        let b = self.to_bits();
        let e = f64::from_bits((b >> 52) | TWO52_BITS) - TWO52_PLUS_BIAS;
        (e, f64::from_bits((b & MANT_MASK) | ONE_BITS))
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Lanes, MANT_MASK, ONE_BITS, TWO52_BITS, TWO52_PLUS_BIAS};
    use std::arch::x86_64::*;

    // SAFETY (every method): callers run these only where the CPU has AVX2 resp. AVX-512F, and
    // pass pointers valid for `N` `f64`s.
    impl Lanes for __m256d {
        const N: usize = 4;
        #[inline(always)]
        unsafe fn splat(x: f64) -> Self {
            unsafe { _mm256_set1_pd(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            unsafe { _mm256_loadu_pd(p) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            unsafe { _mm256_storeu_pd(p, self) }
        }
        #[inline(always)]
        unsafe fn add(self, b: Self) -> Self {
            unsafe { _mm256_add_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn sub(self, b: Self) -> Self {
            unsafe { _mm256_sub_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn mul(self, b: Self) -> Self {
            unsafe { _mm256_mul_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn div(self, b: Self) -> Self {
            unsafe { _mm256_div_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn sqrt(self) -> Self {
            unsafe { _mm256_sqrt_pd(self) }
        }
        #[inline(always)]
        unsafe fn min(self, b: Self) -> Self {
            // vminpd: `a < b ? a : b`, the second operand for NaN.
            unsafe { _mm256_min_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn max(self, b: Self) -> Self {
            unsafe { _mm256_max_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn exp2_bits(self) -> Self {
            unsafe {
                let i = _mm256_add_epi64(_mm256_castpd_si256(self), _mm256_set1_epi64x(1023));
                _mm256_castsi256_pd(_mm256_slli_epi64::<52>(i))
            }
        }
        #[inline(always)]
        unsafe fn keep(self, r: Self, y: Self, y_max: Self) -> Self {
            unsafe {
                let pos = _mm256_cmp_pd::<_CMP_GT_OQ>(r, _mm256_setzero_pd());
                let below = _mm256_cmp_pd::<_CMP_LT_OQ>(y, y_max);
                _mm256_and_pd(self, _mm256_and_pd(pos, below))
            }
        }
        #[inline(always)]
        unsafe fn all_ge(self, b: Self) -> bool {
            unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(self, b)) == 0xF }
        }
        #[inline(always)]
        unsafe fn select_lt(self, b: Self, x: Self, y: Self) -> Self {
            unsafe { _mm256_blendv_pd(y, x, _mm256_cmp_pd::<_CMP_LT_OQ>(self, b)) }
        }
        #[inline(always)]
        unsafe fn one_to_two_from_bits(self) -> Self {
            unsafe {
                let w = _mm256_srli_epi64::<12>(_mm256_castpd_si256(self));
                _mm256_castsi256_pd(_mm256_or_si256(w, _mm256_set1_epi64x(ONE_BITS as i64)))
            }
        }
        #[inline(always)]
        unsafe fn exponent_mantissa(self) -> (Self, Self) {
            unsafe {
                let b = _mm256_castpd_si256(self);
                let eb = _mm256_or_si256(
                    _mm256_srli_epi64::<52>(b),
                    _mm256_set1_epi64x(TWO52_BITS as i64),
                );
                let e = _mm256_sub_pd(_mm256_castsi256_pd(eb), _mm256_set1_pd(TWO52_PLUS_BIAS));
                let m = _mm256_or_si256(
                    _mm256_and_si256(b, _mm256_set1_epi64x(MANT_MASK as i64)),
                    _mm256_set1_epi64x(ONE_BITS as i64),
                );
                (e, _mm256_castsi256_pd(m))
            }
        }
    }

    impl Lanes for __m512d {
        const N: usize = 8;
        #[inline(always)]
        unsafe fn splat(x: f64) -> Self {
            unsafe { _mm512_set1_pd(x) }
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self {
            unsafe { _mm512_loadu_pd(p) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            unsafe { _mm512_storeu_pd(p, self) }
        }
        #[inline(always)]
        unsafe fn add(self, b: Self) -> Self {
            unsafe { _mm512_add_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn sub(self, b: Self) -> Self {
            unsafe { _mm512_sub_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn mul(self, b: Self) -> Self {
            unsafe { _mm512_mul_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn div(self, b: Self) -> Self {
            unsafe { _mm512_div_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn sqrt(self) -> Self {
            unsafe { _mm512_sqrt_pd(self) }
        }
        #[inline(always)]
        unsafe fn min(self, b: Self) -> Self {
            unsafe { _mm512_min_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn max(self, b: Self) -> Self {
            unsafe { _mm512_max_pd(self, b) }
        }
        #[inline(always)]
        unsafe fn exp2_bits(self) -> Self {
            unsafe {
                let i = _mm512_add_epi64(_mm512_castpd_si512(self), _mm512_set1_epi64(1023));
                _mm512_castsi512_pd(_mm512_slli_epi64::<52>(i))
            }
        }
        #[inline(always)]
        unsafe fn keep(self, r: Self, y: Self, y_max: Self) -> Self {
            unsafe {
                let pos = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(r, _mm512_setzero_pd());
                let below = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(y, y_max);
                _mm512_maskz_mov_pd(pos & below, self)
            }
        }
        #[inline(always)]
        unsafe fn all_ge(self, b: Self) -> bool {
            unsafe { _mm512_cmp_pd_mask::<_CMP_GE_OQ>(self, b) == 0xFF }
        }
        #[inline(always)]
        unsafe fn select_lt(self, b: Self, x: Self, y: Self) -> Self {
            // `mask_blend(k, a, b)` takes `b` where `k` is set.
            unsafe { _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(self, b), y, x) }
        }
        #[inline(always)]
        unsafe fn one_to_two_from_bits(self) -> Self {
            unsafe {
                let w = _mm512_srli_epi64::<12>(_mm512_castpd_si512(self));
                _mm512_castsi512_pd(_mm512_or_si512(w, _mm512_set1_epi64(ONE_BITS as i64)))
            }
        }
        #[inline(always)]
        unsafe fn exponent_mantissa(self) -> (Self, Self) {
            unsafe {
                let b = _mm512_castpd_si512(self);
                let eb = _mm512_or_si512(
                    _mm512_srli_epi64::<52>(b),
                    _mm512_set1_epi64(TWO52_BITS as i64),
                );
                let e = _mm512_sub_pd(_mm512_castsi512_pd(eb), _mm512_set1_pd(TWO52_PLUS_BIAS));
                let m = _mm512_or_si512(
                    _mm512_and_si512(b, _mm512_set1_epi64(MANT_MASK as i64)),
                    _mm512_set1_epi64(ONE_BITS as i64),
                );
                (e, _mm512_castsi512_pd(m))
            }
        }
    }
}

/// [`exp_clamped`] on every lane.
#[inline(always)]
unsafe fn exp_v<V: Lanes>(y: V) -> V {
    unsafe {
        let yc = y.min(V::splat(Y_MAX)).max(V::splat(-Y_MAX));
        let magic = V::splat(MAGIC);
        let t = yc.mul(V::splat(INV_LN2)).add(magic);
        let kf = t.sub(magic);
        let hi = yc.sub(kf.mul(V::splat(LN2_HI)));
        let rho = hi.sub(kf.mul(V::splat(LN2_LO)));
        // Σ_{k=0}^{13} ρ^k/k! by Estrin's scheme (pairs, then powers ρ², ρ⁴, ρ⁸): four levels
        // of dependent multiply-adds instead of Horner's thirteen, so the scalar lane (small
        // episodes) is not latency-bound.
        let a = |k: usize| V::splat(C[13 - k]);
        let one = V::splat(1.0);
        let r2 = rho.mul(rho);
        let r4 = r2.mul(r2);
        let r8 = r4.mul(r4);
        let q0 = one.add(rho);
        let q1 = a(2).add(a(3).mul(rho));
        let q2 = a(4).add(a(5).mul(rho));
        let q3 = a(6).add(a(7).mul(rho));
        let q4 = a(8).add(a(9).mul(rho));
        let q5 = a(10).add(a(11).mul(rho));
        let q6 = a(12).add(a(13).mul(rho));
        let s0 = q0.add(q1.mul(r2)).add(q2.add(q3.mul(r2)).mul(r4));
        let s1 = q4.add(q5.mul(r2)).add(q6.mul(r4));
        let p = s0.add(s1.mul(r8));
        // `t`'s low bits hold `k` (two's complement); `k + 1023 ∈ [2, 2044]` is the exponent.
        p.mul(t.exp2_bits())
    }
}

/// [`pair_coef`] on every lane.
#[inline(always)]
pub(crate) unsafe fn coef_v<V: Lanes>(dx: V, dy: V, lambda: V, s: V) -> V {
    unsafe { coef_r2_v(dx.mul(dx).add(dy.mul(dy)), lambda, s) }
}

/// [`coef_v`] from the squared distance `r2 = dx·dx + dy·dy` (computed in that order by the
/// caller, so the same bits), for callers that already have it.
#[inline(always)]
pub(crate) unsafe fn coef_r2_v<V: Lanes>(r2: V, lambda: V, s: V) -> V {
    unsafe {
        let r = r2.sqrt();
        let y = r.sub(lambda).mul(s);
        let y_zero = V::splat(Y_ZERO);
        if y.all_ge(y_zero) {
            return V::splat(0.0);
        }
        let e = exp_v(y);
        let one = V::splat(1.0);
        let coef = one.div(one.add(e).mul(r));
        coef.keep(r, y, y_zero)
    }
}

/// The logistic `1/(1 + e^{2x}) = ½(1 − tanh x)` with the fast engine's `exp`: in `[0, 1]`,
/// exactly 0 for `2x ≥ 40`, within `1e-15` of `½(1 − tanh x)` for every `x` (see [`pair_coef`]).
#[inline]
pub fn logistic_weight(x: f64) -> f64 {
    weight_at(2.0 * x)
}

/// `1/(1 + e^y)`, 0 for `y ≥ 40`.
#[inline(always)]
fn weight_at(y: f64) -> f64 {
    // Same steps as `coef_v` with `r` folded out: `1/(1 + e^y)`.
    let w = 1.0 / (1.0 + exp_clamped(y));
    if y < Y_ZERO { w } else { 0.0 }
}

/// The fast engine's kernel weight at distance `d`: `1/(1 + e^{2β(d − λ)/λ})`, with the argument
/// rounded as the fast step rounds it (`(d − λ)·(2β/λ)`); equal to
/// [`kernel_weight`](crate::kernel::kernel_weight) within `1e-15` up to the argument's rounding;
/// in `[0, 1]`, non-increasing, exactly 0 far away.
pub fn kernel_weight_fast(d: f64, beta: f64, lambda: f64) -> f64 {
    weight_at((d - lambda) * (2.0 * beta / lambda))
}

/// The fast repulsion of one herder on one target (the fast engine's [`pair_repulsion`]):
/// `(T − H)·coef`, zero force when `T = H`.
///
/// [`pair_repulsion`]: crate::kernel::pair_repulsion
#[inline(always)]
pub fn pair_repulsion_fast(target: Vec2, herder: Vec2, lambda: f64, s: f64) -> Vec2 {
    let d = target - herder;
    let c = pair_coef(d.x, d.y, lambda, s);
    Vec2::new(d.x * c, d.y * c)
}

/// Lanes per block of the vectorised kernels (one AVX-512 register of `f64`, two AVX2 ones).
pub(crate) const LANES: usize = 8;

/// Where the kernel finds herder `j` of lane `i`.
pub(crate) enum Herders<'a> {
    /// The same herders for every lane (one episode).
    Shared(&'a [Vec2]),
    /// `x[j·stride + i]`, `y[j·stride + i]`: `n` herders per lane (many episodes).
    PerLane {
        x: &'a [f64],
        y: &'a [f64],
        n: usize,
        stride: usize,
    },
}

/// `fx[i], fy[i] = Σ_j (T_i − H_ij)·coef_ij`, summed in herder order from `+0`, for every lane
/// `i < tx.len()` (a multiple of [`LANES`]).
///
/// # Safety
/// The CPU runs `V`'s instructions.
#[inline(always)]
unsafe fn forces_body<V: Lanes>(
    tx: &[f64],
    ty: &[f64],
    h: &Herders,
    lambda: f64,
    s: f64,
    fx: &mut [f64],
    fy: &mut [f64],
) {
    let len = tx.len();
    assert!(len.is_multiple_of(LANES) && ty.len() == len && fx.len() == len && fy.len() == len);
    if let Herders::PerLane { x, y, n, stride } = *h {
        assert!(stride == len && x.len() >= n * len && y.len() >= n * len);
    }
    // SAFETY: every access below is at `b + V::N ≤ len` within the asserted lengths.
    unsafe {
        let (lv, sv) = (V::splat(lambda), V::splat(s));
        for b in (0..len).step_by(V::N) {
            let tx = V::load(tx.as_ptr().add(b));
            let ty = V::load(ty.as_ptr().add(b));
            let mut ax = V::splat(0.0);
            let mut ay = V::splat(0.0);
            match *h {
                Herders::Shared(hs) => {
                    for hj in hs {
                        let dx = tx.sub(V::splat(hj.x));
                        let dy = ty.sub(V::splat(hj.y));
                        let c = coef_v(dx, dy, lv, sv);
                        ax = ax.add(dx.mul(c));
                        ay = ay.add(dy.mul(c));
                    }
                }
                Herders::PerLane { x, y, n, stride } => {
                    for j in 0..n {
                        let o = j * stride + b;
                        let dx = tx.sub(V::load(x.as_ptr().add(o)));
                        let dy = ty.sub(V::load(y.as_ptr().add(o)));
                        let c = coef_v(dx, dy, lv, sv);
                        ax = ax.add(dx.mul(c));
                        ay = ay.add(dy.mul(c));
                    }
                }
            }
            ax.store(fx.as_mut_ptr().add(b));
            ay.store(fy.as_mut_ptr().add(b));
        }
    }
}

fn forces_portable(
    tx: &[f64],
    ty: &[f64],
    h: &Herders,
    lambda: f64,
    s: f64,
    fx: &mut [f64],
    fy: &mut [f64],
) {
    // SAFETY: `f64` lanes need no extension.
    unsafe { forces_body::<f64>(tx, ty, h, lambda, s, fx, fy) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn forces_avx2(
    tx: &[f64],
    ty: &[f64],
    h: &Herders,
    lambda: f64,
    s: f64,
    fx: &mut [f64],
    fy: &mut [f64],
) {
    use std::arch::x86_64::__m256d;
    // SAFETY: this function runs only with AVX2.
    unsafe { forces_body::<__m256d>(tx, ty, h, lambda, s, fx, fy) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn forces_avx512(
    tx: &[f64],
    ty: &[f64],
    h: &Herders,
    lambda: f64,
    s: f64,
    fx: &mut [f64],
    fy: &mut [f64],
) {
    use std::arch::x86_64::__m512d;
    // SAFETY: this function runs only with AVX-512F.
    unsafe { forces_body::<__m512d>(tx, ty, h, lambda, s, fx, fy) }
}

/// The vectorised force on every lane, with `isa` (an ISA the CPU lacks runs as
/// [`Isa::Portable`], never as undefined behaviour).
#[allow(clippy::too_many_arguments)]
pub(crate) fn forces(
    isa: Isa,
    tx: &[f64],
    ty: &[f64],
    h: &Herders,
    lambda: f64,
    s: f64,
    fx: &mut [f64],
    fy: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if isa == Isa::Avx512 && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { forces_avx512(tx, ty, h, lambda, s, fx, fy) };
        }
        if isa == Isa::Avx2 && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { forces_avx2(tx, ty, h, lambda, s, fx, fy) };
        }
    }
    let _ = isa;
    forces_portable(tx, ty, h, lambda, s, fx, fy)
}

/// The fast engine's repulsion on every target from all `herders` (exact sum, no cutoff),
/// computed with `isa`, written to `out` (resized to `targets.len()`). The same bits for every
/// [`Isa`], and the same as the force inside a fast [`Simulator::step`](crate::Simulator::step)
/// that sums exactly.
pub fn interaction_field_fast(
    isa: Isa,
    herders: &[Vec2],
    targets: &[Vec2],
    beta: f64,
    lambda: f64,
    out: &mut Vec<Vec2>,
) {
    let mut sc = FastScratch::default();
    sc.load_targets(targets.iter().copied());
    sc.run_shared(isa, herders, lambda, 2.0 * beta / lambda);
    out.clear();
    out.extend((0..targets.len()).map(|i| Vec2::new(sc.fx[i], sc.fy[i])));
}

/// The constants of the per-target update with per-component speed bounds, in the order
/// `update_target` (simulator.rs) uses them.
#[derive(Debug, Clone, Copy)]
pub(crate) struct UpdateConsts {
    pub(crate) c: f64,
    pub(crate) zeta: f64,
    pub(crate) dt: f64,
    /// `σ·√Δt`.
    pub(crate) noise: f64,
    pub(crate) v_max: f64,
    /// The box half-width, `None` on the unbounded plane.
    pub(crate) l: Option<f64>,
    /// Semi-implicit: positions move with the new velocity.
    pub(crate) semi: bool,
}

/// `v ← bound(v + (c·f − ζv)·Δt + N·σ√Δt)`, `t ← box(t + v_pos·Δt)` lane-wise, with the
/// per-component bound `clamp(x, −a, a) = min(max(x, −a), a)` (equal bits for non-NaN `x`).
///
/// # Safety
/// The CPU runs `V`'s instructions.
#[inline(always)]
unsafe fn update_body<V: Lanes>(u: UpdateConsts, sc: &mut FastScratch) {
    let len = sc.tx.len();
    assert!(len.is_multiple_of(LANES));
    for a in [&sc.ty, &sc.vx, &sc.vy, &sc.fx, &sc.fy, &sc.nx, &sc.ny] {
        assert!(a.len() == len);
    }
    // SAFETY: every access is at `b + V::N ≤ len` in arrays of length `len`.
    unsafe {
        for b in (0..len).step_by(V::N) {
            update_comp::<V>(
                u,
                sc.tx.as_mut_ptr().add(b),
                sc.vx.as_mut_ptr().add(b),
                sc.fx.as_ptr().add(b),
                sc.nx.as_ptr().add(b),
            );
            update_comp::<V>(
                u,
                sc.ty.as_mut_ptr().add(b),
                sc.vy.as_mut_ptr().add(b),
                sc.fy.as_ptr().add(b),
                sc.ny.as_ptr().add(b),
            );
        }
    }
}

/// One coordinate of [`update_body`] on one block: `t`, `v` updated in place from `f`, `n`.
///
/// # Safety
/// The CPU runs `V`'s instructions; the pointers are valid for `V::N` values.
#[inline(always)]
unsafe fn update_comp<V: Lanes>(
    u: UpdateConsts,
    t: *mut f64,
    v: *mut f64,
    f: *const f64,
    n: *const f64,
) {
    // SAFETY: as the caller promises.
    unsafe {
        let (c, z, dt, ns) = (
            V::splat(u.c),
            V::splat(u.zeta),
            V::splat(u.dt),
            V::splat(u.noise),
        );
        let (vlo, vhi) = (V::splat(-u.v_max), V::splat(u.v_max));
        let (t0, v0, f0, n0) = (V::load(t), V::load(v), V::load(f), V::load(n));
        let a = f0.mul(c).sub(v0.mul(z)).mul(dt);
        let w = v0.add(a).add(n0.mul(ns)).max(vlo).min(vhi);
        let vp = if u.semi { w } else { v0 };
        let mut t1 = t0.add(vp.mul(dt));
        if let Some(l) = u.l {
            t1 = t1.max(V::splat(-l)).min(V::splat(l));
        }
        t1.store(t);
        w.store(v);
    }
}

fn update_portable(u: UpdateConsts, sc: &mut FastScratch) {
    // SAFETY: `f64` lanes need no extension.
    unsafe { update_body::<f64>(u, sc) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn update_avx2(u: UpdateConsts, sc: &mut FastScratch) {
    // SAFETY: this function runs only with AVX2.
    unsafe { update_body::<std::arch::x86_64::__m256d>(u, sc) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn update_avx512(u: UpdateConsts, sc: &mut FastScratch) {
    // SAFETY: this function runs only with AVX-512F.
    unsafe { update_body::<std::arch::x86_64::__m512d>(u, sc) }
}

/// The lane-wise update of [`update_body`] with `isa` (unavailable ⇒ portable).
pub(crate) fn update(isa: Isa, u: UpdateConsts, sc: &mut FastScratch) {
    #[cfg(target_arch = "x86_64")]
    {
        if isa == Isa::Avx512 && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { update_avx512(u, sc) };
        }
        if isa == Isa::Avx2 && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { update_avx2(u, sc) };
        }
    }
    let _ = isa;
    update_portable(u, sc)
}

/// Structure-of-arrays scratch for the vectorised kernel (reused across steps).
#[derive(Debug, Clone, Default)]
pub(crate) struct FastScratch {
    pub(crate) vx: Vec<f64>,
    pub(crate) vy: Vec<f64>,
    pub(crate) nx: Vec<f64>,
    pub(crate) ny: Vec<f64>,
    pub(crate) tx: Vec<f64>,
    pub(crate) ty: Vec<f64>,
    pub(crate) hx: Vec<f64>,
    pub(crate) hy: Vec<f64>,
    pub(crate) fx: Vec<f64>,
    pub(crate) fy: Vec<f64>,
}

impl FastScratch {
    /// Loads the targets into `tx`, `ty`, padded with zeros to a multiple of [`LANES`].
    pub(crate) fn load_targets(&mut self, targets: impl Iterator<Item = Vec2>) {
        self.tx.clear();
        self.ty.clear();
        for t in targets {
            self.tx.push(t.x);
            self.ty.push(t.y);
        }
        let len = self.tx.len().next_multiple_of(LANES);
        self.tx.resize(len, 0.0);
        self.ty.resize(len, 0.0);
    }

    /// The force on the loaded targets from the same `herders` for all.
    pub(crate) fn run_shared(&mut self, isa: Isa, herders: &[Vec2], lambda: f64, s: f64) {
        let len = self.tx.len();
        self.fx.resize(len, 0.0);
        self.fy.resize(len, 0.0);
        forces(
            isa,
            &self.tx,
            &self.ty,
            &Herders::Shared(herders),
            lambda,
            s,
            &mut self.fx,
            &mut self.fy,
        );
    }

    /// The force on the loaded targets from `n` herders per lane in `hx`, `hy`
    /// (`hx[j·len + i]`, `len = tx.len()`).
    pub(crate) fn run_per_lane(&mut self, isa: Isa, n: usize, lambda: f64, s: f64) {
        let len = self.tx.len();
        self.fx.resize(len, 0.0);
        self.fy.resize(len, 0.0);
        let h = Herders::PerLane {
            x: &self.hx,
            y: &self.hy,
            n,
            stride: len,
        };
        forces(
            isa,
            &self.tx,
            &self.ty,
            &h,
            lambda,
            s,
            &mut self.fx,
            &mut self.fy,
        );
    }
}
