//! Text from elsewhere (a job's name, a service's event, an error that quotes
//! either) made safe to print on a terminal: control characters, which could
//! retitle the window, clear the screen or hide lines, are shown escaped.

use std::borrow::Cow;

/// `text` with every control character but newline and tab escaped
/// (`ESC` as `\u{1b}`), unchanged where there is none.
pub fn printable(text: &str) -> Cow<'_, str> {
    let unsafe_char = |c: char| c.is_control() && c != '\n' && c != '\t';
    if !text.chars().any(unsafe_char) {
        return Cow::Borrowed(text);
    }
    Cow::Owned(
        text.chars()
            .map(|c| {
                if unsafe_char(c) {
                    c.escape_unicode().to_string()
                } else {
                    c.to_string()
                }
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terminal_controls_are_escaped_and_plain_text_is_kept() {
        assert!(matches!(printable("river v2\n\tok"), Cow::Borrowed(_)));
        assert_eq!(
            printable("a\u{1b}]0;owned\u{7}\u{1b}[2Jb\r\u{9b}"),
            "a\\u{1b}]0;owned\\u{7}\\u{1b}[2Jb\\u{d}\\u{9b}"
        );
    }
}
