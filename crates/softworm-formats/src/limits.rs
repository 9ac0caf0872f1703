//! Size limits on what crosses the boundary, shared by every shell (`wormctl`, `wormd`).
//!
//! A file read is capped before it is parsed, so `--actuator /dev/zero` or a runaway log
//! is refused with the limit instead of reading until memory runs out; a rig-data file is
//! capped in rows, so what a comparison holds in memory is bounded. The reader here works
//! on any [`std::io::Read`]; opening files stays with the caller.

use std::io::Read;

/// Largest configuration or actuator file read (bytes): 1 MiB, far above any real one.
pub const MAX_TEXT_INPUT_BYTES: u64 = 1 << 20;
/// Largest `samples.csv` read (bytes): 64 MiB.
pub const MAX_SAMPLES_BYTES: u64 = 64 << 20;
/// Most samples in one `samples.csv`: 500,000 rows (a rig at 100 Hz for about 80 minutes).
pub const MAX_RIG_SAMPLES: usize = 500_000;
/// Standard atmosphere (Pa): a gauge pressure below `-ATMOSPHERE_PA` is below vacuum,
/// which no pressure sensor can report.
pub const ATMOSPHERE_PA: f64 = 101_325.0;

/// A number for a message: rounded to 4 decimals in the everyday range, 4 significant
/// digits in exponent form outside it (`1e308` is `1.000e308`, not 309 digits).
pub fn short_num(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-3..1e6).contains(&x.abs()) {
        let s = format!("{x:.4}");
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            s
        };
        if s == "-0" { "0".to_owned() } else { s }
    } else {
        format!("{x:.3e}")
    }
}

/// `message` with every number of more than 16 characters (a library's rendering of
/// `1e308` as 309 digits) rounded by [`short_num`]. Digits that belong to a word (a file
/// name such as `run-12345678901234567890123.toml`, an id) are left as they are: a number
/// stands alone, with no letter, `_`, `/` or word-joining `-` touching it.
pub fn shorten_numbers(message: &str) -> String {
    let word = |c: char| c.is_alphanumeric() || matches!(c, '_' | '/' | '\\');
    let mut out = String::with_capacity(message.len());
    let mut run = String::new();
    // Whether the run began inside a word (known when it starts).
    let mut in_word = false;
    let flush = |run: &mut String, out: &mut String, in_word: bool, next: Option<char>| {
        let touches = in_word || next.is_some_and(|c| word(c) || c == '-');
        match run.parse::<f64>() {
            Ok(x) if run.len() > 16 && !touches => out.push_str(&short_num(x)),
            _ => out.push_str(run),
        }
        run.clear();
    };
    let chars: Vec<char> = message.chars().collect();
    for (i, &c) in chars.iter().enumerate() {
        if c.is_ascii_digit() || (c == '.' && !run.is_empty()) {
            if run.is_empty() {
                let before = i.checked_sub(1).map(|j| chars[j]);
                let before2 = i.checked_sub(2).map(|j| chars[j]);
                // `-` joins a word (`run-123`) after a letter or digit, else it is a sign.
                in_word =
                    before.is_some_and(word) || (before == Some('-') && before2.is_some_and(word));
            }
            run.push(c);
        } else {
            flush(&mut run, &mut out, in_word, Some(c));
            out.push(c);
        }
    }
    flush(&mut run, &mut out, in_word, None);
    out
}

/// Characters that must not reach a terminal from a file: control characters (escape
/// codes, line breaks) and the invisible format characters that reorder or hide text
/// (U+202E RIGHT-TO-LEFT OVERRIDE and the other bidirectional controls, zero-width
/// characters, the byte-order mark).
pub fn is_unprintable(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{061C}'
                | '\u{180E}'
                | '\u{200B}'..='\u{200F}'
                | '\u{2028}'..='\u{202E}'
                | '\u{2060}'..='\u{2069}'
                | '\u{FEFF}'
        )
}

/// A name from a file made safe to print: unprintable characters ([`is_unprintable`])
/// become `?`, and it is cut to 64 characters.
pub fn printable(name: &str) -> String {
    let mut s: String = name
        .chars()
        .take(64)
        .map(|c| if is_unprintable(c) { '?' } else { c })
        .collect();
    if name.chars().count() > 64 {
        s.push_str("...");
    }
    s
}

/// An input larger than its cap, or unreadable.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// Over the cap.
    #[error("is larger than the limit of {limit} bytes ({} MiB); is it the right file?", limit / (1 << 20))]
    TooLarge {
        /// The cap (bytes).
        limit: u64,
    },
    /// Not UTF-8 text.
    #[error("is not UTF-8 text (a binary file?)")]
    NotText,
    /// An I/O error while reading.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Reads all of `r` as UTF-8 text, refusing more than `limit` bytes (reading stops at
/// `limit + 1`, so an endless source ends too).
pub fn read_text_capped(r: impl Read, limit: u64) -> Result<String, ReadError> {
    let mut bytes = Vec::new();
    r.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(ReadError::TooLarge { limit });
    }
    String::from_utf8(bytes).map_err(|_| ReadError::NotText)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_names_for_messages() {
        assert_eq!(short_num(1e308), "1.000e308");
        assert_eq!(short_num(1e-300), "1.000e-300");
        assert_eq!(short_num(2.5), "2.5");
        assert_eq!(short_num(0.0025), "0.0025");
        assert_eq!(short_num(-3.0), "-3");
        assert_eq!(short_num(f64::NAN), "NaN");
        let long = format!("got `1{}.0`, expected usize", "0".repeat(308));
        assert_eq!(shorten_numbers(&long), "got `1.000e308`, expected usize");
        assert_eq!(
            shorten_numbers("line 3, column 12: 2.5"),
            "line 3, column 12: 2.5"
        );
        // Digits inside a name are the user's, not a number to round.
        let name = "cannot read run-12345678901234567890123.toml: gone";
        assert_eq!(shorten_numbers(name), name);
        assert_eq!(
            shorten_numbers("id_123456789012345678901"),
            "id_123456789012345678901"
        );
        assert_eq!(
            shorten_numbers("got -100000000000000000000 Pa"),
            "got -1.000e20 Pa"
        );
        assert_eq!(printable("a\u{1b}[31mb\n"), "a?[31mb?");
        assert_eq!(printable(&"x".repeat(70)), format!("{}...", "x".repeat(64)));
        assert_eq!(printable("rear\u{202e}rohcna"), "rear?rohcna");
        assert_eq!(printable("a\u{200b}b\u{feff}"), "a?b?");
    }

    #[test]
    fn endless_input_stops_at_the_cap() {
        let e = read_text_capped(std::io::repeat(0), 1000).unwrap_err();
        assert!(matches!(e, ReadError::TooLarge { limit: 1000 }), "{e}");
        assert_eq!(read_text_capped(&b"abc"[..], 3).unwrap(), "abc");
        assert!(matches!(
            read_text_capped(&[0xff_u8, 0xfe][..], 10),
            Err(ReadError::NotText)
        ));
    }
}
