//! Every request and answer of a draft, one JSON object per line, written as
//! it happens (a killed draft keeps what was said), the API key redacted
//! wherever it would appear.

use std::fs::File;
use std::io::Write;
use std::path::Path;

use serde_json::{Value, json};

use super::chat::Exchange;

/// What replaces the key.
pub const REDACTED: &str = "[redacted]";

/// The most characters of one response body kept: an endpoint that answers
/// megabytes (an error page, a runaway model) must not fill the disk.
pub const MAX_RESPONSE_CHARS: usize = 256 * 1024;

/// An exchange as the transcript keeps it: the request's messages not
/// logged before (`logged` counts them; a retry sends none that are new)
/// and the start of the response.
pub fn exchange(exchange: &Exchange, logged: &mut usize) -> Value {
    let messages = exchange.request["messages"]
        .as_array()
        .map_or(&[][..], Vec::as_slice);
    let new = messages.get(*logged..).unwrap_or_default().to_vec();
    *logged = (*logged).max(messages.len());
    let response = &exchange.response;
    let kept: String = response.chars().take(MAX_RESPONSE_CHARS).collect();
    let mut line = json!({
        "request": {
            "model": exchange.request["model"],
            "temperature": exchange.request["temperature"],
            "messages": messages.len(),
            "new_messages": new,
        },
        "status": exchange.status,
        "response": kept,
    });
    if kept.len() < response.len() {
        line["response_bytes"] = json!(response.len());
    }
    line
}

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

    /// A tester's bad answer and its retry made a 20 MB transcript: every
    /// request's whole conversation and every whole body were kept.
    #[test]
    fn messages_are_kept_once_and_long_responses_cut() {
        let request = |n: usize| {
            json!({"model": "m", "temperature": 0,
                   "messages": (0..n).map(|i| json!({"role": "user", "content": i})).collect::<Vec<_>>()})
        };
        let mut logged = 0;
        let first = Exchange {
            request: request(2),
            status: Some(500),
            response: "x".repeat(MAX_RESPONSE_CHARS + 10),
        };
        let line = exchange(&first, &mut logged);
        assert_eq!(
            line["request"]["new_messages"].as_array().map(Vec::len),
            Some(2)
        );
        assert_eq!(
            line["response"].as_str().map(str::len),
            Some(MAX_RESPONSE_CHARS)
        );
        assert_eq!(line["response_bytes"], MAX_RESPONSE_CHARS + 10);
        let retry = exchange(&first, &mut logged);
        assert_eq!(
            retry["request"]["new_messages"],
            json!([]),
            "a retry repeats them"
        );
        assert_eq!(retry["request"]["messages"], 2);
        let next = Exchange {
            request: request(4),
            status: Some(200),
            response: "ok".into(),
        };
        let line = exchange(&next, &mut logged);
        assert_eq!(line["request"]["new_messages"][0]["content"], 2);
        assert!(line.get("response_bytes").is_none());
    }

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
