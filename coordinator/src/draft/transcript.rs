//! Every request and answer of a draft, one JSON object per line, written as
//! it happens (a killed draft keeps what was said), the API key redacted
//! wherever it would appear.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use serde_json::{Value, json};

/// What replaces the key.
pub const REDACTED: &str = "[redacted]";

/// An open transcript.
pub struct Transcript {
    file: File,
    key: Option<String>,
}

impl Transcript {
    /// Creates (or empties) `path`.
    pub fn create(path: &Path, key: Option<String>) -> anyhow::Result<Transcript> {
        let file = File::create(path).map_err(|e| {
            anyhow::anyhow!("--transcript {}: cannot write it: {e}", path.display())
        })?;
        Ok(Transcript { file, key })
    }

    /// Appends one event.
    pub fn write(&mut self, event: &str, round: u32, body: Value) -> anyhow::Result<()> {
        let mut line = json!({ "event": event, "round": round });
        if let (Value::Object(line), Value::Object(body)) = (&mut line, body) {
            line.extend(body);
        }
        let mut text = serde_json::to_string(&line)?;
        text = redact(&text, self.key.as_deref());
        text.push('\n');
        self.file.write_all(text.as_bytes())?;
        self.file.flush()?;
        Ok(())
    }
}

/// `text` with every occurrence of `key` replaced.
pub fn redact(text: &str, key: Option<&str>) -> String {
    match key {
        // A key too short to be one would redact ordinary words.
        Some(key) if key.len() >= 8 => text.replace(key, REDACTED),
        _ => text.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_never_reaches_the_file() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("t.jsonl");
        let mut t = Transcript::create(&path, Some("sk-secret-123".into())).expect("create");
        t.write(
            "request",
            1,
            json!({"headers": {"authorization": "Bearer sk-secret-123"}, "echo": "sk-secret-123"}),
        )
        .expect("write");
        let text = std::fs::read_to_string(&path).expect("read");
        assert!(!text.contains("sk-secret-123"), "{text}");
        let line: Value = serde_json::from_str(text.trim()).expect("one JSON line");
        assert_eq!(line["headers"]["authorization"], "Bearer [redacted]");
        assert_eq!(
            (line["event"].as_str(), line["round"].as_u64()),
            (Some("request"), Some(1))
        );
    }
}
