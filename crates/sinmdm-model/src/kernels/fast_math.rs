//! Branch-free `exp`, sigmoid and SiLU that the compiler can vectorise (no libm call per element).
//! `exp` is the Cephes single-precision polynomial after a range reduction by ln 2; its relative
//! error is about 2 ulp on the clamped domain [−87, 88].

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// Adding and subtracting 1.5·2^23 rounds an f32 of magnitude < 2^22 to the nearest integer.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// e^x for x in about [−87, 88] (clamped outside, so never inf or NaN for finite input).
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // `shifted` holds round(x·log2 e) in its low mantissa bits (two's complement around the
    // magic constant); reading them as an integer avoids a float→int conversion.
    let shifted = x * LOG2E + ROUND_MAGIC;
    let k = shifted - ROUND_MAGIC;
    let r = x - k * LN2_HI - k * LN2_LO;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    // 2^k through the exponent bits; k ∈ [−126, 127] after the clamp.
    let k_bits = shifted.to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
    let scale = f32::from_bits(k_bits.wrapping_add(127) << 23);
    e * scale
}

/// σ(x) = 1 / (1 + e^−x).
#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// SiLU(x) = x·σ(x).
#[inline(always)]
pub(crate) fn silu(x: f32) -> f32 {
    x * sigmoid(x)
}

/// d SiLU / dx = σ(x)·(1 + x·(1 − σ(x))).
#[inline(always)]
pub(crate) fn silu_grad(x: f32) -> f32 {
    let s = sigmoid(x);
    s * (1.0 + x * (1.0 - s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_accurate_to_a_few_ulp() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let want = (x as f64).exp();
            let rel = ((exp(x) as f64 - want) / want).abs();
            worst = worst.max(rel);
            x += 0.0137;
        }
        println!("fast exp worst relative error {worst:.3e}");
        assert!(worst < 4.0 * f32::EPSILON as f64, "{worst:e}");
        assert!(exp(-1000.0) > 0.0 && exp(1000.0).is_finite());
        assert_eq!(exp(0.0), 1.0);
    }

    #[test]
    fn silu_and_its_gradient() {
        for &x in &[-30.0f32, -3.0, -0.5, 0.0, 0.25, 2.0, 40.0] {
            let xd = x as f64;
            let s = 1.0 / (1.0 + (-xd).exp());
            assert!((silu(x) as f64 - xd * s).abs() < 1e-6 * (1.0 + xd.abs()));
            let g = s * (1.0 + xd * (1.0 - s));
            assert!((silu_grad(x) as f64 - g).abs() < 1e-6, "x={x}");
        }
        assert!(silu(-200.0).abs() < 1e-30 && silu(-200.0) <= 0.0);
    }
}
