//! Exactly rounded sums of f64 terms, independent of the order of the terms.
//!
//! [`ExactSum`] is a long fixed-point accumulator in the manner of Kulisch's long accumulator:
//! every finite f64 is an integer multiple of 2⁻¹⁰⁷⁴ below 2¹⁰²⁴, so a signed integer of a little
//! over 2098 bits, counted in units of 2⁻¹⁰⁷⁴, holds any finite f64 and any sum of them without
//! rounding. The integer is kept as 67 digits of 32 bits, each stored in an `i64`, in the way of
//! the "large superaccumulator" of Neal (2015, *Fast exact summation using small and large
//! superaccumulators*, arXiv:1505.05571): a term is split by bit operations into its 53-bit
//! integer mantissa and its exponent, the mantissa is shifted into place and added to (or
//! subtracted from) the two or three digits it overlaps. Carries between digits are not
//! propagated on each addition; each digit has 31 spare bits, so carries are propagated
//! ([`ExactSum::normalise`]) only once every 2³⁰ additions and when a result is read.
//!
//! The accumulated integer is exact, so it does not depend on the order in which terms were
//! added or accumulators merged; [`ExactSum::value`] rounds it once, to nearest with ties to
//! even. The same terms summed in any order, on any number of ranks whose accumulators are
//! exchanged as words ([`ExactSum::to_words`], [`ExactSum::from_words`]) and merged in any order,
//! give the same bits.
//!
//! Terms that are not finite do not enter the integer; they are recorded as flags (a +∞ term, a
//! −∞ term, a NaN term), and [`ExactSum::value`] returns what a plain floating-point sum would give
//! in kind: NaN if a term was NaN or both infinities occurred, otherwise the infinity that
//! occurred.

use crate::error::{Error, Result};

/// Digits of 32 bits: 2098 bits cover the exponents of every finite f64 (the lowest subnormal
/// bit 2⁻¹⁰⁷⁴ up to the top bit 2¹⁰²³, digits 0 to 65); digit 66 only takes carries, so that sums
/// far beyond the f64 range stay exact.
const DIGITS: usize = 67;
/// Bits per digit.
const DIGIT_BITS: u32 = 32;
/// Mask of one digit.
const DIGIT_MASK: i64 = (1 << DIGIT_BITS) - 1;
/// Additions between carry propagations. Each addition changes a digit by less than 2³², so a
/// digit stays below 2³² (1 + 2³⁰) < 2⁶³ in magnitude.
const NORMALISE_EVERY: u32 = 1 << 30;

/// Flag: a +∞ term was added.
const POS_INF: u64 = 1;
/// Flag: a −∞ term was added.
const NEG_INF: u64 = 2;
/// Flag: a NaN term was added.
const NAN: u64 = 4;

/// Number of `u64` words of [`ExactSum::to_words`]: the 67 digits, then one word of flags for the
/// terms that were not finite.
pub const WORDS: usize = DIGITS + 1;

/// An exact sum of f64 terms (see the module docs): [`add`](Self::add) terms,
/// [`merge`](Self::merge) other accumulators, read the correctly rounded [`value`](Self::value).
///
/// Two accumulators are equal when they hold the same exact sum and the same record of terms that
/// were not finite, however the terms were added.
#[derive(Clone, Debug)]
pub struct ExactSum {
    /// The sum in units of 2⁻¹⁰⁷⁴: Σ digits\[k\] 2³²ᵏ. Normalised, digits 0..66 lie in [0, 2³²)
    /// and digit 66 carries the sign.
    digits: [i64; DIGITS],
    /// Additions since the last carry propagation.
    pending: u32,
    /// The terms that were not finite (`POS_INF`, `NEG_INF`, `NAN`).
    flags: u64,
}

impl Default for ExactSum {
    fn default() -> Self {
        ExactSum::new()
    }
}

impl PartialEq for ExactSum {
    fn eq(&self, other: &Self) -> bool {
        let (mut a, mut b) = (self.clone(), other.clone());
        a.normalise();
        b.normalise();
        a.flags == b.flags && a.digits == b.digits
    }
}

impl ExactSum {
    /// The empty sum (value +0.0).
    pub fn new() -> Self {
        ExactSum {
            digits: [0; DIGITS],
            pending: 0,
            flags: 0,
        }
    }

    /// Adds the term `x` exactly (a term that is not finite is recorded, see the module docs).
    #[inline]
    pub fn add(&mut self, x: f64) {
        let bits = x.to_bits();
        let biased = ((bits >> 52) & 0x7ff) as u32;
        if biased == 0x7ff {
            self.flags |= if x.is_nan() {
                NAN
            } else if x > 0.0 {
                POS_INF
            } else {
                NEG_INF
            };
            return;
        }
        let fraction = bits & ((1 << 52) - 1);
        // x = mantissa · 2^(position − 1074): normal numbers carry the hidden bit and have
        // position = biased exponent − 1; subnormals have position 0.
        let (mantissa, position) = if biased == 0 {
            (fraction, 0)
        } else {
            (fraction | (1 << 52), biased - 1)
        };
        let k = (position / DIGIT_BITS) as usize;
        let shifted = (mantissa as u128) << (position % DIGIT_BITS);
        // All ones for a negative term: (c ^ sign) − sign is −c, without a branch.
        let sign = (bits as i64) >> 63;
        let lo = (shifted as i64) & DIGIT_MASK;
        let mid = ((shifted >> 32) as i64) & DIGIT_MASK;
        let hi = (shifted >> 64) as i64;
        // position ≤ 2045, so k + 2 ≤ 65 < DIGITS.
        if let Some(d) = self.digits.get_mut(k..k + 3) {
            d[0] += (lo ^ sign) - sign;
            d[1] += (mid ^ sign) - sign;
            d[2] += (hi ^ sign) - sign;
        }
        self.pending += 1;
        if self.pending >= NORMALISE_EVERY {
            self.normalise();
        }
    }

    /// Adds every accumulated term of `other` (exact).
    pub fn merge(&mut self, other: &ExactSum) {
        let mut o = other.clone();
        o.normalise();
        self.normalise();
        for (d, e) in self.digits.iter_mut().zip(o.digits) {
            *d += e;
        }
        // Each digit now lies in [0, 2³³), as after one addition; the top digits add exactly.
        self.pending = 1;
        self.flags |= o.flags;
    }

    /// Propagates the carries: digits 0..66 into [0, 2³²), the rest into the signed top digit.
    /// The sum it stands for does not change.
    pub fn normalise(&mut self) {
        let mut carry = 0i64;
        for d in self.digits.iter_mut().take(DIGITS - 1) {
            let v = *d + carry;
            carry = v >> DIGIT_BITS;
            *d = v & DIGIT_MASK;
        }
        self.digits[DIGITS - 1] += carry;
        self.pending = 0;
    }

    /// Whether no finite term other than zeros has been added (or they cancelled exactly) and no
    /// term was not finite.
    pub fn is_zero(&self) -> bool {
        let mut a = self.clone();
        a.normalise();
        a.flags == 0 && a.digits.iter().all(|&d| d == 0)
    }

    /// The exact sum rounded once to the nearest f64, ties to even; ±∞ where the rounded sum is
    /// beyond the f64 range. An exact sum of zero gives +0.0, also when every term was −0.0 (a
    /// plain floating-point sum of only −0.0 terms gives −0.0). Terms that were not finite: NaN
    /// if a term was NaN or both +∞ and −∞ occurred, otherwise the infinity that occurred.
    pub fn value(&self) -> f64 {
        if self.flags != 0 {
            return if self.flags & NAN != 0 || self.flags == POS_INF | NEG_INF {
                f64::NAN
            } else if self.flags == POS_INF {
                f64::INFINITY
            } else {
                f64::NEG_INFINITY
            };
        }
        let mut a = self.clone();
        a.normalise();
        let negative = a.digits[DIGITS - 1] < 0;
        if negative {
            for d in a.digits.iter_mut() {
                *d = -*d;
            }
            a.normalise();
        }
        // Every digit is now ≥ 0: the magnitude. Its highest non-zero digit:
        let Some(top) = a.digits.iter().rposition(|&d| d != 0) else {
            return 0.0;
        };
        let d = |i: usize| a.digits[i] as u64 as u128;
        // The three digits from `top` down (at least 65 significant bits when top ≥ 2), whose
        // lowest bit has the position `base` (in units of 2⁻¹⁰⁷⁴); lower digits only count as
        // sticky bits for the rounding.
        let top = top.max(2);
        let window = (d(top) << 64) | (d(top - 1) << 32) | d(top - 2);
        let base = (top as u64 - 2) * DIGIT_BITS as u64;
        let sticky = a.digits[..top - 2].iter().any(|&d| d != 0);
        let length = 128 - window.leading_zeros() as u64;
        let highest = base + length - 1;
        // The lowest bit the result keeps: 53 bits for a normal result, the subnormal grid
        // 2⁻¹⁰⁷⁴ below 2⁻¹⁰²².
        let lowest = highest.saturating_sub(52);
        let shift = lowest - base;
        let mut mantissa = window >> shift;
        if shift > 0 {
            let rest = window & ((1u128 << shift) - 1);
            let half = 1u128 << (shift - 1);
            if rest > half || (rest == half && (sticky || mantissa & 1 == 1)) {
                mantissa += 1;
            }
        }
        // mantissa · 2^(lowest − 1074) has the bits (lowest << 52) + mantissa: for a normal
        // result the biased exponent is lowest + 1 and the hidden bit adds one to it, a subnormal
        // has lowest = 0, and a mantissa rounded up to 2⁵³ moves into the next binade.
        let bits = ((lowest as u128) << 52) + mantissa;
        let magnitude = if bits >= 0x7ff << 52 {
            f64::INFINITY
        } else {
            f64::from_bits(bits as u64)
        };
        if negative {
            -magnitude
        } else {
            magnitude
        }
    }

    /// The accumulator as [`WORDS`] words (normalised digits, then the flags), to be sent to
    /// another rank and read back with [`from_words`](Self::from_words).
    pub fn to_words(&self) -> Vec<u64> {
        let mut a = self.clone();
        a.normalise();
        let mut words: Vec<u64> = a.digits.iter().map(|&d| d as u64).collect();
        words.push(a.flags);
        words
    }

    /// The accumulator of [`to_words`](Self::to_words). Errors: [`Error::LengthMismatch`] when
    /// `words` does not hold [`WORDS`] words; [`Error::Communication`] naming the word when a digit
    /// is not normalised (a word of digits 0..66 at or above 2³²) or the flags word has other
    /// bits than those of the three kinds of terms that are not finite.
    pub fn from_words(words: &[u64]) -> Result<ExactSum> {
        if words.len() != WORDS {
            return Err(Error::LengthMismatch {
                what: "exact sum words",
                found: words.len(),
                expected: WORDS,
            });
        }
        let mut a = ExactSum::new();
        for (i, (d, &w)) in a.digits.iter_mut().zip(words).enumerate() {
            if i < DIGITS - 1 && w > DIGIT_MASK as u64 {
                return Err(Error::Communication {
                    message: format!(
                        "exact sum word {i} of {WORDS} is {w:#x}, not a digit below 2^32"
                    ),
                });
            }
            *d = w as i64;
        }
        let flags = words[DIGITS];
        if flags & !(POS_INF | NEG_INF | NAN) != 0 {
            return Err(Error::Communication {
                message: format!(
                    "exact sum word {DIGITS} of {WORDS} (the non-finite flags) is {flags:#x}, \
                     not a combination of 1, 2 and 4"
                ),
            });
        }
        a.flags = flags;
        Ok(a)
    }
}

impl Extend<f64> for ExactSum {
    fn extend<I: IntoIterator<Item = f64>>(&mut self, iter: I) {
        for x in iter {
            self.add(x);
        }
    }
}

impl FromIterator<f64> for ExactSum {
    fn from_iter<I: IntoIterator<Item = f64>>(iter: I) -> Self {
        let mut s = ExactSum::new();
        s.extend(iter);
        s
    }
}

/// The exactly rounded sum of `values` ([`ExactSum::value`]), the same for any order of them.
pub fn exact_sum(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().collect::<ExactSum>().value()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// xorshift64*: a small deterministic generator for the tests.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }

        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }

        /// A finite f64 with a random sign, mantissa and biased exponent in [lo, hi] (0 gives a
        /// subnormal, 2046 the binade of f64::MAX).
        fn float(&mut self, lo: u64, hi: u64) -> f64 {
            let exponent = lo + self.below(hi - lo + 1);
            let bits = (self.next() & (1 << 63)) | (exponent << 52) | (self.next() >> 12);
            f64::from_bits(bits)
        }

        /// A finite f64 of any exponent, with extra weight on subnormals, tiny normals and the
        /// top of the range.
        fn any_float(&mut self) -> f64 {
            match self.below(4) {
                0 => self.float(0, 2),
                1 => self.float(2040, 2046),
                _ => self.float(0, 2046),
            }
        }

        fn shuffle<T>(&mut self, v: &mut [T]) {
            for i in (1..v.len()).rev() {
                let j = self.below(i as u64 + 1) as usize;
                v.swap(i, j);
            }
        }
    }

    /// Bitwise equality, with every NaN equal.
    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// 2^e for −1074 ≤ e ≤ 1023.
    fn pow2(e: i32) -> f64 {
        if e >= -1022 {
            f64::from_bits(((e + 1023) as u64) << 52)
        } else {
            f64::from_bits(1 << (e + 1074))
        }
    }

    #[test]
    fn two_terms_round_as_ieee_addition() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for i in 0..20_000 {
            let a = rng.any_float();
            // Partners of nearby exponents (where rounding matters most) and of any exponent.
            let b = if i % 2 == 0 {
                let e = ((a.to_bits() >> 52) & 0x7ff) as i64;
                let lo = (e - 60).max(0) as u64;
                let hi = (e + 3).min(2046) as u64;
                rng.float(lo, hi)
            } else {
                rng.any_float()
            };
            let expected = if a + b == 0.0 { 0.0 } else { a + b };
            let got = exact_sum([a, b]);
            assert!(
                same(got, expected),
                "{a:e} + {b:e}: {got:e}, not {expected:e}"
            );
            assert!(same(exact_sum([b, a]), expected));
        }
    }

    #[test]
    fn three_and_four_terms_against_two_sum() {
        // TwoSum: a + b = s + e exactly, so [a, b, −s] sums to e exactly and [a, b, c, −s] to
        // the correctly rounded e + c.
        let mut rng = Rng(12345);
        for _ in 0..20_000 {
            let (a, b) = (rng.float(0, 2040), rng.float(0, 2040));
            let s = a + b;
            let bv = s - a;
            let e = (a - (s - bv)) + (b - bv);
            assert!(same(exact_sum([a, b, -s]), e + 0.0), "{a:e} {b:e}");
            let c = if rng.below(2) == 0 {
                rng.float(0, 2040)
            } else {
                e * f64::from_bits(rng.next() >> 12 | 0x3ff0_0000_0000_0000)
            };
            let expected = if e + c == 0.0 { 0.0 } else { e + c };
            assert!(
                same(exact_sum([a, c, b, -s]), expected),
                "{a:e} {b:e} {c:e}"
            );
        }
    }

    #[test]
    fn cancellation_without_intermediate_overflow() {
        assert_eq!(exact_sum([1e16, 1.0, -1e16]), 1.0);
        assert_eq!(exact_sum([1e308, 1e308, -1e308]), 1e308);
        assert_eq!(exact_sum([f64::MAX, f64::MAX, -f64::MAX]), f64::MAX);
        assert_eq!(exact_sum([f64::MAX, f64::MAX]), f64::INFINITY);
        assert_eq!(exact_sum([-f64::MAX, -f64::MAX]), f64::NEG_INFINITY);
        assert_eq!(exact_sum([1e-300, 1e300, -1e300]), 1e-300);
        let tiny = f64::from_bits(1);
        assert_eq!(exact_sum([tiny, f64::MAX, -f64::MAX, tiny]), 2.0 * tiny);
        // Far beyond the range, and back.
        let mut s: ExactSum = std::iter::repeat_n(f64::MAX, 100_000).collect();
        assert_eq!(s.value(), f64::INFINITY);
        s.extend(std::iter::repeat_n(-f64::MAX, 99_999));
        assert_eq!(s.value(), f64::MAX);
        s.add(-f64::MAX);
        assert!(s.is_zero());
        assert_eq!(s.value().to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn ties_to_even() {
        let u = pow2(-53);
        assert_eq!(exact_sum([1.0, u]), 1.0);
        assert_eq!(exact_sum([1.0, u, pow2(-105)]), 1.0 + pow2(-52));
        assert_eq!(exact_sum([1.0, u, -pow2(-105)]), 1.0);
        assert_eq!(exact_sum([1.0 + pow2(-52), u]), 1.0 + pow2(-51));
        assert_eq!(exact_sum([-1.0, -u]), -1.0);
        // A sticky bit far below (the lowest subnormal) breaks the tie.
        assert_eq!(exact_sum([1.0, u, pow2(-1074)]), 1.0 + pow2(-52));
        // Rounding up across a binade and into the overflow.
        assert_eq!(exact_sum([2.0 - pow2(-52), pow2(-53)]), 2.0);
        let half_ulp_of_max = pow2(970);
        assert_eq!(exact_sum([f64::MAX, half_ulp_of_max]), f64::INFINITY);
        assert_eq!(
            exact_sum([f64::MAX, half_ulp_of_max, -pow2(-1074)]),
            f64::MAX
        );
        // Subnormal results are exact; the smallest normal is reached from below.
        assert_eq!(
            exact_sum([pow2(-1022), -pow2(-1074)]),
            f64::from_bits((1 << 52) - 1)
        );
        assert_eq!(
            exact_sum([f64::from_bits((1 << 52) - 1), pow2(-1074)]),
            pow2(-1022)
        );
    }

    /// Terms k · 2^e with |k| < 2^53 and e in [base, base + 40], and their exact sum in units
    /// of 2^base as an i128.
    fn integer_terms(rng: &mut Rng, n: usize, base: i32) -> (Vec<f64>, i128) {
        let mut terms = Vec::with_capacity(n);
        let mut total = 0i128;
        for _ in 0..n {
            let k = (rng.next() >> (11 + rng.below(50))) as i64;
            let k = if rng.below(2) == 0 { k } else { -k };
            let shift = rng.below(41) as i32;
            terms.push(k as f64 * pow2(base + shift));
            total += (k as i128) << shift;
        }
        (terms, total)
    }

    #[test]
    fn agrees_with_an_integer_reference() {
        let mut rng = Rng(777);
        for round in 0..40 {
            // The bottom of the subnormals, and bases where every result is normal.
            let base = if round % 4 == 0 {
                -1074
            } else {
                -1000 + rng.below(1900) as i32
            };
            let n = 1 + rng.below(2000) as usize;
            let (terms, total) = integer_terms(&mut rng, n, base);
            // i128 → f64 rounds to nearest, ties to even; the scaling by 2^base is exact here.
            let expected = if base == -1074 {
                total as f64 * pow2(-1074)
            } else {
                total as f64 * pow2(base)
            };
            let expected = expected + 0.0;
            assert!(
                same(exact_sum(terms.iter().copied()), expected),
                "round {round}: base {base}"
            );
        }
        // A near-cancelling set: the reference has few bits left.
        let (mut terms, total) = integer_terms(&mut rng, 999, -40);
        let t = total as f64 * pow2(-40);
        terms.push(-t);
        let rest = total - (t / pow2(-40)) as i128;
        assert!(same(
            exact_sum(terms.iter().copied()),
            rest as f64 * pow2(-40) + 0.0
        ));
    }

    #[test]
    fn order_and_splits_do_not_change_the_bits() {
        let mut rng = Rng(2024);
        let mut terms: Vec<f64> = (0..10_000)
            .map(|i| match i % 3 {
                0 => rng.float(1000, 1050),
                1 => rng.float(900, 1100),
                _ => rng.any_float() * if rng.below(2) == 0 { 1e-300 } else { 1.0 },
            })
            .collect();
        // Keep the total finite: drop the terms near the top of the range.
        terms.retain(|x| x.abs() < 1e300);
        let reference: ExactSum = terms.iter().copied().collect();
        let value = reference.value();
        assert!(value.is_finite());
        for _ in 0..20 {
            rng.shuffle(&mut terms);
            assert!(same(exact_sum(terms.iter().copied()), value));
            // Random cuts into partial sums, merged in a random order.
            let mut cuts: Vec<usize> = (0..rng.below(30))
                .map(|_| rng.below(terms.len() as u64) as usize)
                .collect();
            cuts.push(0);
            cuts.push(terms.len());
            cuts.sort_unstable();
            let mut parts: Vec<ExactSum> = cuts
                .windows(2)
                .map(|w| terms[w[0]..w[1]].iter().copied().collect())
                .collect();
            rng.shuffle(&mut parts);
            let mut merged = ExactSum::new();
            for p in &parts {
                if rng.below(2) == 0 {
                    merged.merge(p);
                } else {
                    // Through words, as between ranks.
                    merged.merge(&ExactSum::from_words(&p.to_words()).unwrap());
                }
            }
            assert!(same(merged.value(), value));
            assert_eq!(merged, reference);
            assert_eq!(merged.to_words(), reference.to_words());
        }
        // Carry propagation at any point does not change the sum.
        let mut s = ExactSum::new();
        for (i, &x) in terms.iter().enumerate() {
            s.add(x);
            if i % 97 == 0 {
                s.normalise();
            }
        }
        assert_eq!(s, reference);
    }

    #[test]
    fn sorted_compensated_sum_agrees_to_an_ulp() {
        // Kahan–Babuška–Neumaier summation in order of magnitude carries the rounding errors in
        // c; s + c agrees with the exact sum to within an ulp.
        let mut rng = Rng(99);
        let mut terms: Vec<f64> = (0..5000)
            .map(|_| {
                let k = (rng.next() >> 11) as i64 - (1 << 52);
                k as f64 * pow2(-60 + rng.below(40) as i32)
            })
            .collect();
        terms.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
        let (mut s, mut c) = (0.0f64, 0.0f64);
        for &x in &terms {
            let t = s + x;
            c += if s.abs() >= x.abs() {
                (s - t) + x
            } else {
                (x - t) + s
            };
            s = t;
        }
        let got = exact_sum(terms.iter().copied());
        assert!((got - (s + c)).abs() <= f64::EPSILON * got.abs());
    }

    #[test]
    fn words_round_trip_and_bad_words() {
        let mut rng = Rng(5);
        for _ in 0..50 {
            let mut s: ExactSum = (0..rng.below(100)).map(|_| rng.any_float()).collect();
            if rng.below(5) == 0 {
                s.add(f64::INFINITY);
            }
            let words = s.to_words();
            assert_eq!(words.len(), WORDS);
            let back = ExactSum::from_words(&words).unwrap();
            assert_eq!(back, s);
            assert!(same(back.value(), s.value()));
        }
        let words = ExactSum::new().to_words();
        match ExactSum::from_words(&words[1..]) {
            Err(Error::LengthMismatch {
                found, expected, ..
            }) => assert_eq!((found, expected), (WORDS - 1, WORDS)),
            other => panic!("{other:?}"),
        }
        let mut bad = words.clone();
        bad[3] = 1 << 32;
        let e = ExactSum::from_words(&bad).unwrap_err();
        assert!(matches!(e, Error::Communication { .. }));
        assert!(e.to_string().contains("word 3 "), "{e}");
        let mut bad = words.clone();
        bad[WORDS - 1] = 8;
        let e = ExactSum::from_words(&bad).unwrap_err();
        assert!(
            e.to_string().contains(&format!("word {}", WORDS - 1)),
            "{e}"
        );
        // The signed top digit takes any word.
        let mut top = words;
        top[WORDS - 2] = u64::MAX;
        let negative = ExactSum::from_words(&top).unwrap();
        assert_eq!(negative.value(), f64::NEG_INFINITY);
    }

    #[test]
    fn terms_that_are_not_finite() {
        let inf = f64::INFINITY;
        assert_eq!(exact_sum([1.0, inf, -3.0]), inf);
        assert_eq!(exact_sum([inf, inf]), inf);
        assert_eq!(exact_sum([-inf, 1e308, 1e308]), -inf);
        assert!(exact_sum([inf, -inf]).is_nan());
        assert!(exact_sum([f64::NAN, 1.0]).is_nan());
        assert!(exact_sum([f64::NAN, inf]).is_nan());
        let (a, b): (ExactSum, ExactSum) =
            ([inf].into_iter().collect(), [-inf].into_iter().collect());
        let mut m = a.clone();
        m.merge(&b);
        assert!(m.value().is_nan());
        assert_ne!(a, b);
        // The finite part is kept beside the flags.
        let mut s: ExactSum = [2.0, inf].into_iter().collect();
        assert_eq!(s.value(), inf);
        assert_ne!(s, [2.0].into_iter().collect::<ExactSum>());
        s.add(1.0);
        assert_eq!(ExactSum::from_words(&s.to_words()).unwrap().value(), inf);
    }

    #[test]
    fn carries_are_propagated_at_the_limit_of_deferred_additions() {
        // Every digit at the largest magnitude 2^30 additions can give it (each below 2^32):
        // no digit overflows, and the next addition propagates the carries.
        let limit = (NORMALISE_EVERY as i64) * DIGIT_MASK;
        let mut s = ExactSum::new();
        s.digits[..DIGITS - 1].fill(limit);
        s.pending = NORMALISE_EVERY - 1;
        let mut reference = ExactSum::new();
        reference.digits[..DIGITS - 1].fill(limit);
        reference.normalise();
        reference.add(-1.5);
        s.add(-1.5);
        assert_eq!(s.pending, 0);
        assert!(s.digits[..DIGITS - 1]
            .iter()
            .all(|&d| (0..=DIGIT_MASK).contains(&d)));
        assert_eq!(s, reference);
        assert_eq!(s.value(), f64::INFINITY);
        for d in s.digits.iter_mut() {
            *d = -*d;
        }
        assert_eq!(s.value(), f64::NEG_INFINITY);
    }

    #[test]
    fn zeros() {
        assert_eq!(exact_sum([]).to_bits(), 0.0f64.to_bits());
        assert_eq!(exact_sum([-0.0, -0.0]).to_bits(), 0.0f64.to_bits());
        assert_eq!(exact_sum([1.5, -1.5]).to_bits(), 0.0f64.to_bits());
        assert_eq!(ExactSum::default(), ExactSum::new());
        assert!(ExactSum::new().is_zero());
    }
}
