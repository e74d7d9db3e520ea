//! Helpers shared by the integration tests.

#![allow(dead_code)] // each test binary uses its own subset

/// A shipped job file's text.
pub fn job_text(name: &str) -> String {
    std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../jobs")
            .join(name),
    )
    .expect("shipped job file")
}

/// The 1-based line of the first line of `text` that contains `needle`.
pub fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .expect("needle in text")
        + 1
}
