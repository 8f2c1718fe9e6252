//! The scenario's text output, written and read without `core::fmt`: formatting machinery is a
//! large body of code with panic paths of its own, and the firmware must link none of it. The
//! firmware prints these lines; the host test parses them back with [`parse_checksums`].

use crate::Checksums;

/// Where finished lines go (semihosting on the target, a `Vec<u8>` on the host).
pub trait Sink {
    /// Writes one finished line, newline included.
    fn write_line(&mut self, line: &[u8]);
}

/// Longest line, newline included; longer content is cut, and the cut line ends in `~` (see
/// [`Line::truncated`]).
pub const LINE_CAPACITY: usize = 160;

/// A line under construction, in a fixed buffer.
#[derive(Clone, Copy, Debug)]
pub struct Line {
    buf: [u8; LINE_CAPACITY],
    len: usize,
    truncated: bool,
}

impl Default for Line {
    fn default() -> Self {
        Self::new()
    }
}

impl Line {
    /// An empty line.
    #[must_use]
    pub const fn new() -> Self {
        Line {
            buf: [0; LINE_CAPACITY],
            len: 0,
            truncated: false,
        }
    }

    /// True when content was cut because the buffer was full.
    #[must_use]
    pub fn truncated(&self) -> bool {
        self.truncated
    }

    fn byte(&mut self, b: u8) {
        // One byte is kept for the newline.
        if self.len.saturating_add(1) < LINE_CAPACITY
            && let Some(slot) = self.buf.get_mut(self.len)
        {
            *slot = b;
            self.len = self.len.saturating_add(1);
        } else {
            self.truncated = true;
        }
    }

    /// Appends a string.
    #[must_use]
    pub fn str(mut self, s: &str) -> Self {
        for &b in s.as_bytes() {
            self.byte(b);
        }
        self
    }

    /// Appends a space and a string.
    #[must_use]
    pub fn word(self, s: &str) -> Self {
        self.str(" ").str(s)
    }

    /// Appends a space and `v` as 16 lower-case hex digits.
    #[must_use]
    pub fn hex64(mut self, v: u64) -> Self {
        self.byte(b' ');
        // Bound: 16 nibbles, most significant first.
        for k in (0..16u32).rev() {
            let nibble = (v >> k.saturating_mul(4)) & 0xf;
            self.byte(HEX_DIGITS.get(nibble as usize).copied().unwrap_or(b'?'));
        }
        self
    }

    /// Appends a space and `v` as `0x` and 8 hex digits.
    #[must_use]
    pub fn hex32(mut self, v: u32) -> Self {
        self.byte(b' ');
        self.byte(b'0');
        self.byte(b'x');
        for k in (0..8u32).rev() {
            let nibble = (v >> k.saturating_mul(4)) & 0xf;
            self.byte(HEX_DIGITS.get(nibble as usize).copied().unwrap_or(b'?'));
        }
        self
    }

    /// Appends a space and `v` in decimal.
    #[must_use]
    pub fn dec(mut self, v: u64) -> Self {
        self.byte(b' ');
        self.digits(v);
        self
    }

    /// Appends a space and `v` in decimal, with a sign when negative.
    #[must_use]
    pub fn signed(mut self, v: i64) -> Self {
        self.byte(b' ');
        if v < 0 {
            self.byte(b'-');
        }
        self.digits(v.unsigned_abs());
        self
    }

    /// Appends a space and `v` as a fixed-point decimal with `decimals` digits (at most 6) after
    /// the point; non-finite values as `nan`, `inf`, `-inf`. The product with `10^decimals` is
    /// exact in f64 (24 + 20 bits of mantissa at most), so this is `format!`'s `{:.N}` except
    /// at exact ties, which round away from zero here and to even there.
    #[must_use]
    pub fn fixed(mut self, v: f32, decimals: u32) -> Self {
        self.byte(b' ');
        if v.is_nan() {
            return self.str("nan");
        }
        if v.is_infinite() {
            return self.str(if v > 0.0 { "inf" } else { "-inf" });
        }
        let decimals = decimals.min(6);
        let scale = 10u64.saturating_pow(decimals);
        // f64 holds every f32 exactly; values beyond u64 saturate (far outside this
        // scenario's figures, which are metres and ratios).
        let scaled = libm::round(f64::from(libm::fabsf(v)) * scale as f64) as u64;
        // As `format!` does: a negative value that rounds to zero keeps its sign.
        if v.is_sign_negative() {
            self.byte(b'-');
        }
        self.digits(scaled.checked_div(scale).unwrap_or(0));
        if decimals > 0 {
            self.byte(b'.');
            let frac = scaled.checked_rem(scale).unwrap_or(0);
            // Leading zeros of the fraction: bound `decimals` ≤ 6.
            for k in (0..decimals).rev() {
                let d = frac.checked_div(10u64.saturating_pow(k)).unwrap_or(0) % 10;
                self.byte(b'0'.saturating_add(d as u8));
            }
        }
        self
    }

    fn digits(&mut self, v: u64) {
        let mut tmp = [0u8; 20];
        let mut n = 0usize;
        let mut rest = v;
        // Bound: a u64 has at most 20 decimal digits.
        loop {
            if let Some(slot) = tmp.get_mut(n) {
                *slot = b'0'.saturating_add((rest % 10) as u8);
                n = n.saturating_add(1);
            }
            rest /= 10;
            if rest == 0 || n >= tmp.len() {
                break;
            }
        }
        for &d in tmp.iter().take(n).rev() {
            self.byte(d);
        }
    }

    /// Finishes the line (a newline is always room for) and hands it to `sink`.
    pub fn emit(mut self, sink: &mut impl Sink) {
        let end = self.len.min(LINE_CAPACITY.saturating_sub(1));
        if self.truncated
            && let Some(last) = end.checked_sub(1).and_then(|i| self.buf.get_mut(i))
        {
            *last = b'~';
        }
        if let Some(slot) = self.buf.get_mut(end) {
            *slot = b'\n';
        }
        sink.write_line(self.buf.get(..=end).unwrap_or(&[]));
    }
}

const HEX_DIGITS: [u8; 16] = *b"0123456789abcdef";

/// Why firmware output could not be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParseError {
    /// A line that must be present is missing (names it).
    Missing(&'static str),
    /// A line appears more than once (names it).
    Duplicate(&'static str),
    /// A checksum is not 16 hex digits (names the line).
    BadHex(&'static str),
}

fn parse_hex64(s: &str) -> Option<u64> {
    if s.len() != 16 {
        return None;
    }
    u64::from_str_radix(s, 16).ok()
}

/// Reads the `phase <name> <hex>` and `checksum <hex>` lines of a scenario output (other lines
/// are ignored). Each must appear exactly once.
pub fn parse_checksums(output: &str) -> Result<Checksums, ParseError> {
    let mut found: [Option<u64>; Checksums::PHASES + 1] = [None; Checksums::PHASES + 1];
    for line in output.lines() {
        let mut words = line.split_whitespace();
        let (key, slot) = match (words.next(), words.next()) {
            (Some("checksum"), Some(hex)) => (("checksum", Checksums::PHASES), hex),
            (Some("phase"), Some(name)) => match Checksums::PHASE_NAMES
                .iter()
                .position(|&p| p == name)
                .and_then(|i| Checksums::PHASE_NAMES.get(i).map(|&p| (p, i)))
            {
                Some(found_phase) => match words.next() {
                    Some(hex) => (found_phase, hex),
                    None => return Err(ParseError::BadHex(found_phase.0)),
                },
                None => continue,
            },
            _ => continue,
        };
        let (name, index) = key;
        let value = parse_hex64(slot).ok_or(ParseError::BadHex(name))?;
        match found.get_mut(index) {
            Some(Some(_)) => return Err(ParseError::Duplicate(name)),
            Some(entry) => *entry = Some(value),
            None => return Err(ParseError::Missing(name)),
        }
    }
    let get = |i: usize, name: &'static str| -> Result<u64, ParseError> {
        found
            .get(i)
            .copied()
            .flatten()
            .ok_or(ParseError::Missing(name))
    };
    let phase = |i: usize| -> Result<u64, ParseError> {
        let name = Checksums::PHASE_NAMES.get(i).copied().unwrap_or("phase");
        get(i, name)
    };
    Ok(Checksums {
        inputs: phase(0)?,
        filter: phase(1)?,
        map: phase(2)?,
        deliberation: phase(3)?,
        gate: phase(4)?,
        total: get(Checksums::PHASES, "checksum")?,
    })
}
