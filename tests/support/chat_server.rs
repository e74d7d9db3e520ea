//! A scripted stand-in for an OpenAI-compatible chat-completions server (no
//! model can run here): it answers `POST /v1/chat/completions` with the replies
//! it was given, in order (the last one again once they run out), and records
//! every request, so a test sees what the real `coordinator draft` client sent
//! and how it took each answer. Only the model is stood in for.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{Value, json};

/// One scripted answer.
#[derive(Clone, Debug)]
pub enum Reply {
    /// A chat completion with this content.
    Says(String),
    /// A completion cut off by the length limit (`finish_reason: length`).
    CutOff(String),
    /// An HTTP error status, with `Retry-After: 0`.
    Status(u16),
    /// A 200 whose body is not a chat completion (a proxy's page, a cut body).
    Garbage(String),
    /// Holds the request this long before answering (past the client's timeout).
    Stall(Duration),
}

/// A request as the server saw it.
#[derive(Clone, Debug)]
pub struct Seen {
    /// The JSON body.
    pub body: Value,
    /// The `Authorization` header.
    pub authorization: Option<String>,
}

impl Seen {
    /// The text of the conversation's last message (the feedback, after round 1).
    pub fn last_message(&self) -> String {
        let messages = self.body["messages"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        messages
            .last()
            .and_then(|m| m["content"].as_str())
            .unwrap_or_default()
            .to_string()
    }
}

/// A running server; it stops when dropped.
pub struct ChatServer {
    /// The API's base URL (`http://127.0.0.1:PORT/v1`).
    pub url: String,
    seen: Arc<Mutex<Vec<Seen>>>,
    server: Arc<tiny_http::Server>,
}

impl ChatServer {
    /// Serves `script` on a free loopback port.
    pub fn start(script: Vec<Reply>) -> ChatServer {
        assert!(!script.is_empty(), "a script of at least one reply");
        let server = Arc::new(tiny_http::Server::http("127.0.0.1:0").expect("a loopback port"));
        let port = server.server_addr().to_ip().expect("an IP address").port();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let (serving, log) = (server.clone(), seen.clone());
        std::thread::Builder::new()
            .name("chat-server".into())
            .spawn(move || {
                for (next, mut request) in serving.incoming_requests().enumerate() {
                    let mut body = String::new();
                    let _ = request.as_reader().read_to_string(&mut body);
                    let authorization = request
                        .headers()
                        .iter()
                        .find(|h| h.field.equiv("Authorization"))
                        .map(|h| h.value.as_str().to_string());
                    log.lock().expect("log").push(Seen {
                        body: serde_json::from_str(&body).unwrap_or(Value::Null),
                        authorization,
                    });
                    let reply = script[next.min(script.len() - 1)].clone();
                    let _ = request.respond(respond(reply));
                }
            })
            .expect("server thread");
        ChatServer {
            url: format!("http://127.0.0.1:{port}/v1"),
            seen,
            server,
        }
    }

    /// The requests so far.
    pub fn seen(&self) -> Vec<Seen> {
        self.seen.lock().expect("log").clone()
    }
}

impl Drop for ChatServer {
    fn drop(&mut self) {
        self.server.unblock();
    }
}

fn completion(content: &str, finish: &str) -> String {
    json!({
        "id": "chatcmpl-scripted",
        "object": "chat.completion",
        "model": "scripted",
        "choices": [{
            "index": 0,
            "message": {"role": "assistant", "content": content},
            "finish_reason": finish,
        }],
    })
    .to_string()
}

fn respond(reply: Reply) -> tiny_http::Response<std::io::Cursor<Vec<u8>>> {
    let json_type =
        tiny_http::Header::from_bytes("Content-Type", "application/json").expect("header");
    let (status, body) = match reply {
        Reply::Says(text) => (200, completion(&text, "stop")),
        Reply::CutOff(text) => (200, completion(&text, "length")),
        Reply::Status(code) => (code, json!({"error": {"message": "scripted"}}).to_string()),
        Reply::Garbage(text) => (200, text),
        Reply::Stall(hold) => {
            // The client gives up first; this only keeps the request open.
            std::thread::sleep(hold);
            (200, completion("", "stop"))
        }
    };
    let retry = tiny_http::Header::from_bytes("Retry-After", "0").expect("header");
    tiny_http::Response::from_string(body)
        .with_status_code(status)
        .with_header(json_type)
        .with_header(retry)
}
