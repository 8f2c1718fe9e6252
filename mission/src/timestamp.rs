//! Timestamps as exact integer microseconds.
//!
//! CARMEN logs, TUM trajectories and relations files all write time as decimal seconds with
//! (usually) six fractional digits. Evaluation matches poses to relations by *equal*
//! timestamps, so the text is converted to an integer number of microseconds digit by digit,
//! never through a float: `"976052905.167303"` always becomes `976052905167303`.

use std::fmt;
use std::str::FromStr;

/// A point in time, in integer microseconds.
///
/// Parse one with [`str::parse`] from decimal seconds (see the [`FromStr`] impl for the exact
/// grammar); [`Display`](fmt::Display) prints it back as seconds with exactly six decimals,
/// so parsing what was printed gives the same value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(pub i64);

impl Timestamp {
    /// The time in seconds as a float, for arithmetic such as durations or plotting.
    ///
    /// Exact up to 2⁵³ µs (about 285 years); use the integer for comparisons and matching.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 / 1e6
    }
}

/// Why a text is not a [`Timestamp`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TimestampError {
    /// The text is not a decimal number of seconds.
    #[error("expected a timestamp in decimal seconds (like `976052905.167303`), found `{0}`")]
    Invalid(String),
    /// The text is a decimal number but does not fit in 64-bit microseconds.
    #[error("timestamp `{0}` is out of range (more than about 292000 years)")]
    OutOfRange(String),
}

const MICROS_PER_SEC: u64 = 1_000_000;

impl FromStr for Timestamp {
    type Err = TimestampError;

    /// Parses decimal seconds exactly: an optional sign, ASCII digits, optionally a `.` and
    /// more digits (`"70.18"`, `"-3.5"`, `"12"`, `"12."`, `".5"`). Exponents, `inf`, `nan`,
    /// spaces and anything else are errors.
    ///
    /// Fractional digits past the sixth are rounded half up on the seventh digit, applied
    /// to the magnitude (so `"-x"` always parses to the negation of `"x"`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let invalid = || TimestampError::Invalid(excerpt(s));
        let out_of_range = || TimestampError::OutOfRange(excerpt(s));

        let (negative, body) = if let Some(rest) = s.strip_prefix('-') {
            (true, rest)
        } else if let Some(rest) = s.strip_prefix('+') {
            (false, rest)
        } else {
            (false, s)
        };
        let (int_part, frac_part) = body.split_once('.').unwrap_or((body, ""));
        let all_digits = |t: &str| t.bytes().all(|b| b.is_ascii_digit());
        if (int_part.is_empty() && frac_part.is_empty())
            || !all_digits(int_part)
            || !all_digits(frac_part)
        {
            return Err(invalid());
        }

        let mut seconds: u64 = 0;
        for digit in int_part.bytes() {
            seconds = seconds
                .checked_mul(10)
                .and_then(|v| v.checked_add(u64::from(digit - b'0')))
                .ok_or_else(out_of_range)?;
        }
        let mut fraction: u64 = 0;
        let mut frac_digits = frac_part.bytes();
        for _ in 0..6 {
            let digit = frac_digits.next().map_or(0, |d| u64::from(d - b'0'));
            fraction = fraction * 10 + digit;
        }
        let round_up = frac_digits.next().is_some_and(|d| d >= b'5');

        let magnitude = seconds
            .checked_mul(MICROS_PER_SEC)
            .and_then(|v| v.checked_add(fraction + u64::from(round_up)))
            .ok_or_else(out_of_range)?;
        let micros = if negative {
            0i64.checked_sub_unsigned(magnitude)
        } else {
            i64::try_from(magnitude).ok()
        };
        micros.map(Timestamp).ok_or_else(out_of_range)
    }
}

impl fmt::Display for Timestamp {
    /// Seconds with exactly six decimals, e.g. `976052905.167303` or `-0.000001`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sign = if self.0 < 0 { "-" } else { "" };
        let magnitude = self.0.unsigned_abs();
        write!(
            f,
            "{sign}{}.{:06}",
            magnitude / MICROS_PER_SEC,
            magnitude % MICROS_PER_SEC
        )
    }
}

/// A token as quoted in error messages: the token itself, or its first 40 characters and `…`
/// when it is longer, so a garbage line cannot make a megabyte-long message.
pub(crate) fn excerpt(token: &str) -> String {
    const MAX_CHARS: usize = 40;
    match token.char_indices().nth(MAX_CHARS) {
        None => token.to_owned(),
        Some((end, _)) => format!("{}…", &token[..end]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn parse(s: &str) -> Result<i64, TimestampError> {
        s.parse::<Timestamp>().map(|t| t.0)
    }

    #[test]
    fn parses_log_timestamps_exactly() {
        assert_eq!(parse("976052905.167303"), Ok(976_052_905_167_303));
        assert_eq!(parse("70.18"), Ok(70_180_000));
        assert_eq!(parse("1016.139999"), Ok(1_016_139_999));
        assert_eq!(parse("0"), Ok(0));
        assert_eq!(parse("12."), Ok(12_000_000));
        assert_eq!(parse(".5"), Ok(500_000));
        assert_eq!(parse("+1.000001"), Ok(1_000_001));
        assert_eq!(parse("-2.5"), Ok(-2_500_000));
        assert_eq!(parse("-0.000001"), Ok(-1));
        assert_eq!(parse("0007.000000"), Ok(7_000_000));
    }

    #[test]
    fn rounds_half_up_on_the_seventh_digit() {
        assert_eq!(parse("1.0000004"), Ok(1_000_000));
        assert_eq!(parse("1.0000005"), Ok(1_000_001));
        assert_eq!(parse("1.00000049999"), Ok(1_000_000));
        assert_eq!(parse("1.9999995"), Ok(2_000_000));
        assert_eq!(parse("-1.0000005"), Ok(-1_000_001));
        assert_eq!(parse("0.0000005"), Ok(1));
    }

    #[test]
    fn rejects_garbage() {
        for bad in [
            "", "-", "+", ".", "-.", "abc", "1e9", "1.5e3", "inf", "nan", "1.2.3", "1,5", " 1",
            "1 ", "--1", "0x10", "١٢", "1.-5",
        ] {
            assert!(
                matches!(parse(bad), Err(TimestampError::Invalid(_))),
                "`{bad}` should be rejected, got {:?}",
                parse(bad)
            );
        }
    }

    #[test]
    fn range_limits() {
        assert_eq!(parse("9223372036854.775807"), Ok(i64::MAX));
        assert_eq!(parse("-9223372036854.775808"), Ok(i64::MIN));
        for bad in [
            "9223372036854.775808",
            "9223372036854.7758075",
            "-9223372036854.775809",
            "99999999999999999999999",
        ] {
            assert!(
                matches!(parse(bad), Err(TimestampError::OutOfRange(_))),
                "{bad}"
            );
        }
    }

    #[test]
    fn displays_six_decimals() {
        assert_eq!(
            Timestamp(976_052_905_167_303).to_string(),
            "976052905.167303"
        );
        assert_eq!(Timestamp(70_180_000).to_string(), "70.180000");
        assert_eq!(Timestamp(0).to_string(), "0.000000");
        assert_eq!(Timestamp(-1).to_string(), "-0.000001");
        assert_eq!(Timestamp(-2_500_000).to_string(), "-2.500000");
        assert_eq!(Timestamp(i64::MIN).to_string(), "-9223372036854.775808");
    }

    #[test]
    fn error_message_quotes_a_bounded_excerpt() {
        let long = "x".repeat(10_000);
        let message = long.parse::<Timestamp>().unwrap_err().to_string();
        assert!(message.len() < 200, "{message}");
        assert!(message.contains("xxxx…"), "{message}");
    }

    proptest! {
        #[test]
        fn display_then_parse_round_trips(micros in any::<i64>()) {
            let text = Timestamp(micros).to_string();
            prop_assert_eq!(parse(&text), Ok(micros));
        }

        #[test]
        fn parses_any_six_digit_decimal(secs in 0u64..10_000_000_000, frac in 0u32..1_000_000,
                                        negative in any::<bool>()) {
            let sign = if negative { "-" } else { "" };
            let expected = i64::try_from(secs * 1_000_000 + u64::from(frac)).unwrap();
            let expected = if negative { -expected } else { expected };
            prop_assert_eq!(parse(&format!("{sign}{secs}.{frac:06}")), Ok(expected));
        }

        #[test]
        fn extra_digits_round_half_up(secs in 0u64..1_000_000, frac in 0u32..1_000_000,
                                      extra in "[0-9]{1,12}") {
            let rounded = u64::from(extra.as_bytes()[0] >= b'5');
            let expected = i64::try_from(secs * 1_000_000 + u64::from(frac) + rounded).unwrap();
            prop_assert_eq!(parse(&format!("{secs}.{frac:06}{extra}")), Ok(expected));
        }

        #[test]
        fn never_panics(s in "\\PC{0,30}") {
            let _ = parse(&s);
        }
    }
}
