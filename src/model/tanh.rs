//! The hyperbolic tangent of the `tanh` branch weight, as an inlinable kernel.
//!
//! The step loop takes four tanh per step (one per damper) on the path from the end-of-step
//! acceleration to the next step's current. A libm call is opaque: it cannot be inlined, makes
//! the caller spill its vector registers, and runs the four dampers one after another. This
//! kernel is plain IEEE-754 arithmetic written with selects rather than branches, so the
//! compiler can interleave the four dampers (it may still emit a branch for the one select
//! between the two forms), and its bits depend on nothing but the input (no platform libm,
//! no build flags: Rust never fuses `a * b + c`).
//!
//! Method, on |x| with the sign restored at the end: below 0.625 Cephes' rational form
//! `x + x z P(z)/Q(z)`; above it `1 − 2e/(1 + e)` with `e = exp(−2|x|)`, from the Cody–Waite
//! reduction `−2|x| = k ln2 + r`, |r| ≤ ln2/2, and a degree-14 Taylor polynomial for expm1 r
//! (truncation below 2⁻⁵⁶ relative) in Estrin form. Both forms are computed and one is
//! selected, with a single division. |x| is capped at 20, where tanh already rounds to 1.
//!
//! Accuracy, measured once against a 200-bit mpmath reference on 73 000 points over
//! [−25, 25] and 2⁻³⁶ … 16 (a grid plus every point where the kernel and glibc differ): largest
//! error 1.35 ulp, where glibc 2.36's `tanh` measured 1.99 ulp on the same points. The module
//! test keeps the kernel within 2 ulp of the platform tanh on a denser grid.

/// Above this |x| the result is ±1 in double precision (tanh 20 = 1 − 8.5·10⁻¹⁸).
const CAP: f64 = 20.0;
/// ln 2 split in a high part with trailing zero bits (so k·LN2_HI is exact for |k| < 2¹¹)
/// and the rest: fdlibm's bits 0x3fe62e42fee00000 and 0x3dea39ef35793c76 (a test checks).
const LN2_HI: f64 = 0.693_147_180_369_123_8;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
const INV_LN2: f64 = std::f64::consts::LOG2_E;

/// 1/n! for n = 2..=14 (the expm1 Taylor coefficients after r).
const C: [f64; 13] = [
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
    1.0 / 87_178_291_200.0,
];

/// Cephes' rational approximation on |x| < 0.625: tanh x = x + x z P(z)/Q(z), z = x²
/// (S. L. Moshier, Cephes Math Library, `tanh.c`), P from the constant term up. The digits
/// are kept as published.
#[allow(clippy::excessive_precision)]
const P: [f64; 3] = [
    -1.614_687_684_417_084_479_52e3,
    -9.928_772_310_019_185_865_64e1,
    -9.643_991_794_250_522_386_28e-1,
];
/// Q(z) = z³ + q2 z² + q1 z + q0, from the constant term up (leading 1 implied).
#[allow(clippy::excessive_precision)]
const Q: [f64; 3] = [
    4.844_063_053_251_254_860_48e3,
    2.235_488_390_601_004_485_83e3,
    1.128_116_784_916_329_314_02e2,
];
/// Where the rational form hands over to the exponential one.
const SMALL: f64 = 0.625;

/// Shifter of [`two_to`]: 2⁵² + 1023, so that k + SHIFT holds k + 1023 in its low mantissa bits.
const SHIFT: f64 = 4_503_599_627_371_519.0;

/// 2ᵏ for an integral k in [−58, 0], from its exponent bits (a normal number). The biased
/// exponent k + 1023 is formed in floating point (exact: it is an integer below 2⁵²) and read
/// from the low mantissa bits, which the shift moves into the exponent field; unlike a
/// float-to-integer cast this packs on AVX2 as well as AVX-512. Equal, bit for bit, to
/// `f64::from_bits(((k as i64 + 1023) as u64) << 52)` on that range (a test checks every k).
#[inline(always)]
fn two_to(kf: f64) -> f64 {
    f64::from_bits((kf + SHIFT).to_bits() << 52)
}

/// `t.round()` (half away from zero) from `trunc` and selects: `f64::round` has no x86
/// instruction and compiles to a libm call, which kept the lane loop's [`tanh`] scalar and
/// out of line; `trunc` is one instruction (`vroundpd`/`vrndscalepd`) and packs. `t − trunc t`
/// is exact (Sterbenz, or `trunc t = ±0`), so the result equals `t.round()` for every
/// double, ±0, infinities and NaN included (a test checks halves, their neighbours and
/// random values).
#[inline(always)]
fn round_away(t: f64) -> f64 {
    let r = t.trunc();
    let f = t - r;
    if f >= 0.5 {
        r + 1.0
    } else if f <= -0.5 {
        r - 1.0
    } else {
        r
    }
}

/// The rational form alone, for |x| = `ax` below [`SMALL`]: [`tanh`]'s operations on that
/// branch, so its bits there.
#[inline(always)]
fn tanh_small(x: f64) -> f64 {
    let ax = x.abs();
    let z = ax * ax;
    let pz = (P[0] + P[1] * z) + z * z * P[2];
    let qz = (Q[0] + Q[1] * z) + z * z * (Q[2] + z);
    let q = (ax * z * pz) / qz;
    (ax + q).copysign(x)
}

/// [`tanh`] of every lane. Where every |x| is below the hand-over point (a mount's
/// acceleration under 1.25 m/s² at the default a_s, the common case on the tuning path), only
/// the rational form is computed; otherwise both forms in every lane, as [`tanh`] does. Each
/// lane gets [`tanh`]'s bits either way (a test checks both paths).
#[inline(always)]
pub fn tanh_lanes<const L: usize>(x: &[f64; L]) -> [f64; L] {
    // NaN fails the test, so a NaN lane takes the full kernel
    let mut small = true;
    for &v in x {
        small &= v.abs() < SMALL;
    }
    // plain loops, not `array::from_fn`: its closure was compiled out of line, without the
    // caller's target features, and so one lane at a time
    let mut t = [0.0; L];
    if small {
        for l in 0..L {
            t[l] = tanh_small(x[l]);
        }
    } else {
        for l in 0..L {
            t[l] = tanh(x[l]);
        }
    }
    t
}

/// tanh x (NaN in, NaN out); the module test bounds its distance to the platform tanh.
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let ax = x.abs();
    // a select, not `min`: NaN must pass through
    let ax = if ax > CAP { CAP } else { ax };
    // large |x|: tanh = 1 − 2e/(1 + e), e = exp(−2|x|) = 2ᵏ (1 + expm1 r)
    let y = -2.0 * ax;
    // k = round(y / ln2) in [−58, 0]; the float-to-int cast saturates NaN to 0
    let kf = round_away(y * INV_LN2);
    let r = (y - kf * LN2_HI) - kf * LN2_LO;
    // expm1 r = r + r²·(c2 + c3 r + … + c14 r¹²), Estrin's scheme
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = C[0] + C[1] * r;
    let p23 = C[2] + C[3] * r;
    let p45 = C[4] + C[5] * r;
    let p67 = C[6] + C[7] * r;
    let p89 = C[8] + C[9] * r;
    let p1011 = C[10] + C[11] * r;
    let q0 = p01 + r2 * p23;
    let q1 = p45 + r2 * p67;
    let q2 = p89 + r2 * p1011;
    let poly = (q0 + r4 * q1) + r8 * (q2 + r4 * C[12]);
    let em_r = r + r2 * poly;
    let two_k = two_to(kf);
    let e = two_k * (1.0 + em_r);
    // small |x|: the rational form
    let z = ax * ax;
    let pz = (P[0] + P[1] * z) + z * z * P[2];
    let qz = (Q[0] + Q[1] * z) + z * z * (Q[2] + z);
    // one division for both forms
    let small = ax < SMALL;
    let (num, den) = if small {
        (ax * z * pz, qz)
    } else {
        (2.0 * e, 1.0 + e)
    };
    let q = num / den;
    let t = if small { ax + q } else { 1.0 - q };
    t.copysign(x)
}

#[cfg(test)]
// the platform tanh is the reference
#[allow(clippy::disallowed_methods)]
mod tests {
    use super::*;

    /// Both paths of the lane form give the scalar kernel's bits: lanes all below the
    /// hand-over point (the rational form alone), and lanes mixing small, large, signed
    /// zeros, infinities and NaN (both forms).
    #[test]
    fn the_lane_form_has_the_kernels_bits_on_both_paths() {
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let specials = [
            0.0,
            -0.0,
            SMALL,
            -SMALL,
            1e-300,
            f64::INFINITY,
            f64::NAN,
            25.0,
        ];
        for round in 0..20_000 {
            let all_small = round % 2 == 0;
            let x: [f64; 16] = std::array::from_fn(|l| {
                let u = 2.0 * next() - 1.0;
                if all_small {
                    u * SMALL * (1.0 - 1e-12)
                } else if l % 5 == 0 {
                    specials[(round / 2 + l) % specials.len()]
                } else {
                    u * 8.0
                }
            });
            let got = tanh_lanes(&x);
            for l in 0..16 {
                assert_eq!(got[l].to_bits(), tanh(x[l]).to_bits(), "tanh({})", x[l]);
            }
        }
    }

    /// The shifter form of 2ᵏ equals the integer-cast form on every k the kernel can reach
    /// (k = round(−2|x|/ln 2) with |x| ≤ 20, so −58 ≤ k ≤ 0).
    #[test]
    fn two_to_the_k_equals_the_cast_form_on_its_whole_range() {
        assert_eq!(SHIFT, 2f64.powi(52) + 1023.0);
        for k in -58..=0 {
            let kf = k as f64;
            let cast = f64::from_bits(((kf as i64 + 1023) as u64) << 52);
            assert_eq!(two_to(kf).to_bits(), cast.to_bits(), "k = {k}");
            assert_eq!(cast, 2f64.powi(k));
        }
        let kmin = (-2.0 * CAP * INV_LN2).round();
        assert!(kmin >= -58.0, "{kmin}");
    }

    /// The trunc-based round is `f64::round`, bit for bit: at every half and its two
    /// neighbours on the kernel's range and beyond, at ±0, infinities, NaN, huge values and
    /// a million random ones.
    #[test]
    fn round_away_is_round() {
        let same = |t: f64| {
            let (a, b) = (round_away(t), t.round());
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{t:e}: {a} {b}"
            );
        };
        for k in -200..=200 {
            let h = k as f64 + 0.5;
            for t in [
                h,
                h.next_up(),
                h.next_down(),
                k as f64,
                (k as f64).next_up(),
            ] {
                same(t);
                same(-t);
            }
        }
        let specials = [
            0.0,
            -0.0,
            0.5f64.next_down(),
            2f64.powi(52),
            2f64.powi(52) + 1.0,
        ];
        for t in specials
            .into_iter()
            .chain([1e300, f64::INFINITY, f64::NAN, f64::MIN_POSITIVE])
        {
            same(t);
            same(-t);
        }
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..1_000_000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let t = f64::from_bits(seed);
            same(t);
            same((seed >> 11) as f64 / (1u64 << 53) as f64 * -120.0);
        }
    }

    /// Distance in units in the last place between two finite doubles of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    /// Against the platform tanh on 4·10⁶ points over [−25, 25] and 2⁻³⁶ … 16, where relative
    /// accuracy is hardest: at most 2 ulp apart. (Against a 200-bit mpmath reference, on the
    /// 73 000 points of a sparser grid plus every point where the two differ, the kernel's
    /// largest error measured 1.35 ulp and glibc's 1.99 ulp; see the module notes.)
    #[test]
    fn agrees_with_libm_tanh_to_two_ulp() {
        let mut worst = (0, 0.0);
        let n = 1_000_000;
        for i in 0..=n {
            let u = i as f64 / n as f64;
            for x in [25.0 * (2.0 * u - 1.0), (u * 40.0 - 36.0).exp2()] {
                for x in [x, -x] {
                    let d = ulps(tanh(x), x.tanh());
                    if d > worst.0 {
                        worst = (d, x);
                    }
                }
            }
        }
        assert!(worst.0 <= 2, "{} ulp at x = {:e}", worst.0, worst.1);
    }

    #[test]
    fn split_ln2_is_fdlibm_s() {
        assert_eq!(LN2_HI.to_bits(), 0x3fe6_2e42_fee0_0000);
        assert_eq!(LN2_LO.to_bits(), 0x3dea_39ef_3579_3c76);
    }

    #[test]
    fn exact_values_and_specials() {
        assert_eq!(tanh(0.0).to_bits(), 0.0_f64.to_bits());
        assert_eq!(tanh(-0.0).to_bits(), (-0.0_f64).to_bits());
        assert_eq!(tanh(20.0), 1.0);
        assert_eq!(tanh(1e300), 1.0);
        assert_eq!(tanh(f64::INFINITY), 1.0);
        assert_eq!(tanh(f64::NEG_INFINITY), -1.0);
        assert!(tanh(f64::NAN).is_nan());
        // odd
        for x in [1e-300, 1e-9, 0.3, 0.55, 1.0, 7.5] {
            assert_eq!(tanh(-x), -tanh(x));
        }
    }
}
