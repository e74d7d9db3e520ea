//! XML nesting bounded before any parser sees a file.
//!
//! urdf-rs (serde over quick-xml), roxmltree and mesh-loader's COLLADA reader
//! all descend one stack frame or more per nested element: a few thousand
//! levels of `<node>` in a valid file overflow a thread's stack, and a stack
//! overflow aborts the whole process (a service with its running builds),
//! which no `catch_unwind` can stop. So the nesting is counted first by a
//! scan of the text that keeps no stack at all: tags opened and closed,
//! skipping comments, CDATA, processing instructions, declarations and
//! quoted attribute values.

/// The deepest element nesting leap reads. Real URDFs nest a handful of
/// levels and COLLADA files exported by modelling tools a few dozen; a
/// thread's stack holds far more than this in every parser we use.
pub const MAX_XML_DEPTH: usize = 256;

/// Refuses XML nested deeper than [`MAX_XML_DEPTH`]: `Err((line, message))`,
/// the line of the first element too deep. Text that is not well-formed XML
/// is not judged here (the parsers after this say what is wrong with it).
pub fn check(text: &str) -> Result<(), (u32, String)> {
    let bytes = text.as_bytes();
    let mut depth = 0usize;
    let mut line = 1u32;
    let mut i = 0;
    // Moves `i` past the next `end`, counting lines; false at the end of text.
    let skip_past = |i: &mut usize, line: &mut u32, end: &[u8]| -> bool {
        while *i < bytes.len() {
            if bytes[*i..].starts_with(end) {
                *i += end.len();
                return true;
            }
            *line += u32::from(bytes[*i] == b'\n');
            *i += 1;
        }
        false
    };
    while i < bytes.len() {
        match bytes[i] {
            b'\n' => {
                line += 1;
                i += 1;
            }
            b'<' => {
                let rest = &bytes[i..];
                let tag_line = line;
                let (end, closing): (&[u8], Option<bool>) = if rest.starts_with(b"<!--") {
                    (b"-->", None)
                } else if rest.starts_with(b"<![CDATA[") {
                    (b"]]>", None)
                } else if rest.starts_with(b"<?") {
                    (b"?>", None)
                } else if rest.starts_with(b"<!") {
                    (b">", None)
                } else {
                    (b">", Some(rest.starts_with(b"</")))
                };
                i += 1;
                let Some(closing) = closing else {
                    if !skip_past(&mut i, &mut line, end) {
                        break;
                    }
                    continue;
                };
                // A tag: to its `>`, over quoted values that may hold one.
                let mut quote = None;
                let mut last = 0u8;
                while i < bytes.len() {
                    let b = bytes[i];
                    i += 1;
                    line += u32::from(b == b'\n');
                    match quote {
                        Some(q) if b == q => quote = None,
                        Some(_) => {}
                        None if b == b'"' || b == b'\'' => quote = Some(b),
                        None if b == b'>' => break,
                        None => {}
                    }
                    if !b.is_ascii_whitespace() {
                        last = b;
                    }
                }
                if closing {
                    depth = depth.saturating_sub(1);
                } else if last != b'/' {
                    depth += 1;
                    if depth > MAX_XML_DEPTH {
                        return Err((
                            tag_line,
                            format!(
                                "elements nest more than {MAX_XML_DEPTH} levels deep; leap refuses such files before parsing them: flatten the hierarchy (a modelling tool's export usually nests a few levels)"
                            ),
                        ));
                    }
                }
            }
            _ => i += 1,
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nested(levels: usize) -> String {
        let mut s = String::from("<?xml version=\"1.0\"?>\n<robot name=\"r\">\n");
        for _ in 0..levels {
            s.push_str("<a>\n");
        }
        for _ in 0..levels {
            s.push_str("</a>");
        }
        s.push_str("</robot>\n");
        s
    }

    #[test]
    fn deep_nesting_is_refused_at_its_line_and_shallow_passes() {
        assert!(check(&nested(MAX_XML_DEPTH - 1)).is_ok());
        let (line, message) = check(&nested(MAX_XML_DEPTH)).expect_err("too deep");
        // The robot element is level 1, on line 2; the deepest `<a>` that
        // fits is on line MAX + 1, the first one too deep on the next.
        assert_eq!(line as usize, MAX_XML_DEPTH + 2);
        assert!(message.contains("nest more than 256"), "{message}");
        // Far deeper than any stack: refused, not crashed.
        assert!(check(&nested(100_000)).is_err());
        assert!(check("not xml <<<").is_ok());
        // What opens no element: self-closing tags, comments, CDATA,
        // declarations, and a `>` inside a quoted value.
        let flat = format!(
            "<?xml version=\"1.0\"?><!DOCTYPE r><r>{}</r>",
            "<a b=\"x>y\"/><!-- <c> --><![CDATA[<d>]]><e />".repeat(MAX_XML_DEPTH * 2)
        );
        assert!(check(&flat).is_ok());
    }
}
