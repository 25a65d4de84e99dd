//! [`Real`]: the floating-point operations that the gravity laws use, so that each law is written
//! once for the f64 paths (direct sum, the tree's f64 loops) and the f32 loops of the tree.
//!
//! A law written over `R: Real` performs, for each precision, exactly the operations of a copy
//! written for that precision: `R::lit(c)` is the constant `c` rounded to `R` (for f32: the f64
//! literal rounded once more, which equals the f32 literal for every constant used here — checked
//! in the tests), and a quotient of constants such as `R::lit(4.0) / R::lit(3.0)` is the IEEE
//! quotient in `R`, as the literal `4.0 / 3.0` is (the compiler folds it; debug builds divide at
//! run time, with the same result). No fused multiply–add is formed (Rust does not contract).

use std::ops::{Add, Mul, Neg, Sub};

/// f32 or f64, for the laws of [`super::softening`] and [`super::interact`].
pub(crate) trait Real:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + Neg<Output = Self>
{
    /// The constant `c` in this precision.
    fn lit(c: f64) -> Self;
    /// The smaller of two numbers (IEEE minNum, as `f64::min`).
    fn min(self, other: Self) -> Self;
    /// The correctly rounded square root.
    fn sqrt(self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn lit(c: f64) -> Self {
        c
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
}

impl Real for f32 {
    #[inline(always)]
    fn lit(c: f64) -> Self {
        c as f32
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f32::min(self, other)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every constant of the laws that is not a small integer or a dyadic fraction, rounded from
    /// f64 to f32, equals its f32 literal (no double-rounding difference), so `R::lit` for f32 is
    /// the f32 literal.
    #[test]
    fn f32_constants_equal_their_literals() {
        let pairs = [
            (1.2f64, 1.2f32),
            (-1.2, -1.2),
            (1.4, 1.4),
            (0.3, 0.3),
            (-0.3, -0.3),
            (0.1, 0.1),
            (1.6, 1.6),
            (0.5, 0.5),
            (2.5, 2.5),
        ];
        for (c64, c32) in pairs {
            assert_eq!(<f32 as Real>::lit(c64).to_bits(), c32.to_bits(), "{c64}");
        }
        // Quotients of constants are formed in the target precision, as a literal quotient is.
        let q = <f32 as Real>::lit(4.0) / <f32 as Real>::lit(3.0);
        assert_eq!(q.to_bits(), (4.0f32 / 3.0f32).to_bits());
    }
}
