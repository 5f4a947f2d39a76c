//! Numbers in messages: every f64 a user reads in a log line goes through [`num`], so any
//! finite value prints short and exact (the shortest decimal that reads back to the same
//! bits), in plain notation when that is short and in exponent notation otherwise.

use std::fmt;

/// Plain notation is used for magnitudes in [PLAIN_MIN, PLAIN_MAX): at most 7 digits before
/// the point or 3 zeros after it, which a reader takes in at a glance.
const PLAIN_MIN: f64 = 1e-3;
/// See [`PLAIN_MIN`].
const PLAIN_MAX: f64 = 1e7;

/// An f64 formatted for a message (see the module doc): 5000, 0.25, 1e-300, -3e-8, 2.5e9, NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

/// `x` formatted for a message.
pub fn num(x: f64) -> Num {
    Num(x)
}

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        // Rust's `{}` and `{:e}` both print the shortest round-trip digits; they differ only
        // in where the point goes.
        if x == 0.0 || !x.is_finite() || (PLAIN_MIN..PLAIN_MAX).contains(&x.abs()) {
            write!(f, "{x}")
        } else {
            write!(f, "{x:e}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::num;

    #[test]
    fn every_finite_value_is_short_and_reads_back_exactly() {
        let cases = [
            (1e-300, "1e-300"),
            (5000.0, "5000"),
            (0.25, "0.25"),
            (-3e-8, "-3e-8"),
            (1e-4, "1e-4"),
            (0.001, "0.001"),
            (1e9, "1e9"),
            (2.5e9, "2.5e9"),
            (0.0, "0"),
            (-0.0, "-0"),
            (f64::NAN, "NaN"),
            (f64::INFINITY, "inf"),
            (40.0 / 3.6, "11.11111111111111"),
            (f64::MAX, "1.7976931348623157e308"),
            (f64::MIN_POSITIVE / 4.0, "5.562684646268003e-309"),
        ];
        for (x, text) in cases {
            assert_eq!(num(x).to_string(), text);
        }
        // Round trip and length over a spread of magnitudes, subnormals included: the digits
        // are at most 17 significant plus sign, point and a 4-character exponent.
        let mut x = 5e-324_f64;
        while x < f64::MAX / 3.0 {
            for v in [x, -x * 1.234_567_890_123_4] {
                let s = num(v).to_string();
                assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
                assert!(s.len() <= 24, "{s}");
            }
            x *= 3.7;
        }
    }
}
