//! An OpenAI-compatible chat-completions client: one POST to
//! `ENDPOINT/chat/completions` per request, what hosted APIs, vLLM, llama.cpp's
//! server and Ollama all serve. Blocking (ureq): drafting waits on the model
//! anyway. Rate limits (429) and server errors (5xx), timeouts and answers that
//! are not a chat completion are retried with backoff; each ends in a clear
//! error once the tries are spent.

use std::sync::Arc;
use std::time::Duration;

use serde_json::{Value, json};

/// One message of the conversation.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Message {
    /// `system`, `user` or `assistant`.
    pub role: &'static str,
    /// The text.
    pub content: String,
}

impl Message {
    /// A message of `role`.
    pub fn new(role: &'static str, content: impl Into<String>) -> Message {
        Message {
            role,
            content: content.into(),
        }
    }
}

/// What the model answered.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Answer {
    /// The text of the first choice (empty when the model sent none).
    pub content: String,
    /// Why it stopped: `stop`, or `length` when the answer was cut off.
    pub finish_reason: Option<String>,
}

/// One try of a request, for the transcript.
#[derive(Debug)]
pub struct Exchange {
    /// The request body.
    pub request: Value,
    /// The HTTP status, when one came.
    pub status: Option<u16>,
    /// The response body (or the transport error).
    pub response: String,
}

/// Why a request gave no answer.
#[derive(Debug, thiserror::Error)]
pub enum ChatError {
    /// The endpoint refused the request for good (a 4xx other than 429).
    #[error("{endpoint} answered {status}: {body}")]
    Refused {
        /// The URL posted to.
        endpoint: String,
        /// The HTTP status.
        status: u16,
        /// The start of its body.
        body: String,
    },
    /// Every try failed (timeouts, 429, 5xx, broken answers).
    #[error("{endpoint}: no answer after {tries} tries; the last: {last}")]
    GaveUp {
        /// The URL posted to.
        endpoint: String,
        /// How many requests were sent.
        tries: u32,
        /// What went wrong the last time.
        last: String,
    },
}

/// A configured client.
pub struct Chat {
    agent: ureq::Agent,
    url: String,
    model: String,
    key: Option<String>,
    retries: u32,
    /// The first backoff; it doubles per try (a `Retry-After` header wins).
    backoff: Duration,
}

/// Server-sent waits are obeyed up to this.
const MAX_WAIT: Duration = Duration::from_secs(60);

impl Chat {
    /// A client for `endpoint` (the API's base URL, e.g. `http://host:8000/v1`).
    pub fn new(
        endpoint: &str,
        model: &str,
        key: Option<String>,
        timeout: Duration,
        retries: u32,
    ) -> Chat {
        // rustls on ring, as zenoh's: one TLS stack in the program. (rustls
        // deprecates ring's provider for lacking post-quantum key exchange;
        // aws-lc-rs would add a second crypto library and a C build.)
        #[allow(deprecated)]
        let provider = rustls::crypto::ring::default_provider();
        let tls = ureq::tls::TlsConfig::builder()
            .provider(ureq::tls::TlsProvider::Rustls)
            .unversioned_rustls_crypto_provider(Arc::new(provider))
            .build();
        let agent = ureq::Agent::config_builder()
            .timeout_global(Some(timeout))
            .http_status_as_error(false)
            .tls_config(tls)
            .build()
            .new_agent();
        Chat {
            agent,
            url: format!("{}/chat/completions", endpoint.trim_end_matches('/')),
            model: model.to_string(),
            key,
            retries,
            backoff: Duration::from_secs(1),
        }
    }

    /// The same client with another first backoff (tests).
    pub fn with_backoff(mut self, backoff: Duration) -> Chat {
        self.backoff = backoff;
        self
    }

    /// The URL requests go to.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Sends the conversation; `log` sees every try.
    pub fn complete(
        &self,
        messages: &[Message],
        log: &mut dyn FnMut(&Exchange),
    ) -> Result<Answer, ChatError> {
        let request = json!({
            "model": self.model,
            "messages": messages,
            // The checks, not chance, decide: the same draft for the same feedback.
            "temperature": 0,
        });
        let mut last = String::new();
        for attempt in 0..=self.retries {
            let (exchange, outcome) = self.try_once(&request);
            log(&exchange);
            match outcome {
                Try::Answer(answer) => return Ok(answer),
                Try::Refused(status) => {
                    return Err(ChatError::Refused {
                        endpoint: self.url.clone(),
                        status,
                        body: excerpt(&exchange.response),
                    });
                }
                Try::Again { why, wait } => {
                    last = why;
                    if attempt < self.retries {
                        let wait = wait.unwrap_or(self.backoff * 2u32.pow(attempt.min(5)));
                        std::thread::sleep(wait.min(MAX_WAIT));
                    }
                }
            }
        }
        Err(ChatError::GaveUp {
            endpoint: self.url.clone(),
            tries: self.retries + 1,
            last,
        })
    }

    fn try_once(&self, request: &Value) -> (Exchange, Try) {
        let mut post = self.agent.post(&self.url);
        if let Some(key) = &self.key {
            post = post.header("Authorization", &format!("Bearer {key}"));
        }
        let mut exchange = Exchange {
            request: request.clone(),
            status: None,
            response: String::new(),
        };
        let mut response = match post.send_json(request) {
            Ok(r) => r,
            Err(e) => {
                exchange.response = format!("error: {e}");
                let why = match e {
                    ureq::Error::Timeout(_) => "the request timed out (--timeout)".to_string(),
                    e => format!("cannot reach it: {e}"),
                };
                return (exchange, Try::Again { why, wait: None });
            }
        };
        let status = response.status().as_u16();
        exchange.status = Some(status);
        let wait = response
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<u64>().ok())
            .map(Duration::from_secs);
        let body = match response.body_mut().read_to_string() {
            Ok(b) => b,
            Err(e) => {
                exchange.response = format!("error reading the body: {e}");
                return (
                    exchange,
                    Try::Again {
                        why: format!("the answer broke off: {e}"),
                        wait: None,
                    },
                );
            }
        };
        exchange.response = body;
        let outcome = match status {
            200..=299 => match parse_answer(&exchange.response) {
                Ok(answer) => Try::Answer(answer),
                Err(why) => Try::Again { why, wait: None },
            },
            429 => Try::Again {
                why: format!("429, rate limited: {}", excerpt(&exchange.response)),
                wait,
            },
            500..=599 => Try::Again {
                why: format!("{status}: {}", excerpt(&exchange.response)),
                wait,
            },
            _ => Try::Refused(status),
        };
        (exchange, outcome)
    }
}

enum Try {
    Answer(Answer),
    Refused(u16),
    Again { why: String, wait: Option<Duration> },
}

/// The first choice of a chat completion body.
fn parse_answer(body: &str) -> Result<Answer, String> {
    let value: Value = serde_json::from_str(body)
        .map_err(|e| format!("the answer is not JSON ({e}); it starts: {}", excerpt(body)))?;
    let choice = value["choices"]
        .get(0)
        .ok_or_else(|| format!("the answer has no choices: {}", excerpt(body)))?;
    Ok(Answer {
        content: choice["message"]["content"]
            .as_str()
            .unwrap_or_default()
            .to_string(),
        finish_reason: choice["finish_reason"].as_str().map(str::to_string),
    })
}

/// The start of a body, on one line, for a message.
fn excerpt(body: &str) -> String {
    let one_line: String = body.split_whitespace().collect::<Vec<_>>().join(" ");
    match one_line.char_indices().nth(200) {
        Some((i, _)) => format!("{}...", &one_line[..i]),
        None => one_line,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_choice_is_the_answer() {
        let body = r#"{"choices":[{"message":{"role":"assistant","content":"[task]"},"finish_reason":"length"}]}"#;
        assert_eq!(
            parse_answer(body),
            Ok(Answer {
                content: "[task]".into(),
                finish_reason: Some("length".into())
            })
        );
    }

    #[test]
    fn a_body_that_is_not_a_completion_says_what_it_was() {
        let cut = r#"{"choices":[{"message":{"content":"[ta"#;
        let why = parse_answer(cut).expect_err("truncated");
        assert!(why.contains("not JSON") && why.contains("choices"), "{why}");
        let why = parse_answer(r#"{"error":"overloaded"}"#).expect_err("no choices");
        assert!(
            why.contains("no choices") && why.contains("overloaded"),
            "{why}"
        );
    }

    #[test]
    fn excerpts_are_one_short_line() {
        assert_eq!(excerpt("a\n  b\tc"), "a b c");
        let long = "x".repeat(500);
        assert_eq!(excerpt(&long).len(), 203);
    }
}
