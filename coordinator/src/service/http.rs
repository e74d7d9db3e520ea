//! `serve --http ADDR`: a small read-only status page, rendered on the server
//! (no JavaScript): builds with progress bars, workers, recent failures, links
//! to each version's manifest and contact sheet, and each build's state
//! machine drawn as a graph (`crate::graph`). `/api/status` serves the same
//! data as `coordinator status --json`. The page refreshes itself every few
//! seconds with a meta tag.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use leap_common::smsl::Smsl;
use leap_protocol::build_id::BuildId;
use leap_protocol::control::{BuildState, BuildStatus, ServiceStatus};
use tiny_http::{Header, Response, Server};

use crate::graph::{self, Xml};
use crate::hub::transitions::TransitionStatus;

/// What the page shows, refreshed by the service's loop.
#[derive(Default)]
pub struct PageData {
    /// The status, as `status --json` gives it.
    pub status: ServiceStatus,
    /// Each served build's transitions' states.
    pub transitions: HashMap<BuildId, Vec<TransitionStatus>>,
}

/// Shared between the loop (writer) and the HTTP thread (reader).
pub type Shared = Arc<Mutex<PageData>>;

/// Serves the page on `addr` from a thread of its own; the bound address.
pub fn start(addr: &str, data: Shared) -> anyhow::Result<String> {
    let addr = &bind_address(addr);
    let server =
        Server::http(addr).map_err(|e| anyhow::anyhow!("cannot serve --http {addr}: {e}"))?;
    let ip = server.server_addr().to_ip();
    if let Some(warning) = ip.and_then(exposure_warning) {
        leap_common::note!("warning: {warning}");
        tracing::warn!("{warning}");
    }
    let bound = ip.map_or_else(|| addr.to_string(), |a| a.to_string());
    std::thread::Builder::new()
        .name("leap-http".into())
        .spawn(move || {
            for request in server.incoming_requests() {
                let (code, kind, body) = route(request.url(), &data);
                let header = Header::from_bytes("Content-Type", kind).expect("a valid header");
                let response = Response::from_data(body)
                    .with_status_code(code)
                    .with_header(header);
                if let Err(e) = request.respond(response) {
                    tracing::debug!("cannot answer an HTTP request: {e}");
                }
            }
        })
        .context("cannot start the HTTP thread")?;
    Ok(bound)
}

/// `--http PORT` binds loopback: the page has no authentication, so reaching
/// it from elsewhere takes an address said out loud (`0.0.0.0:PORT`).
fn bind_address(addr: &str) -> String {
    match addr.parse::<u16>() {
        Ok(port) => format!("127.0.0.1:{port}"),
        Err(_) => addr.to_string(),
    }
}

/// What to say when the page is bound beyond loopback, as `--insecure` says
/// of the Zenoh endpoint: said, not refused, since that is what the address asked.
fn exposure_warning(bound: std::net::SocketAddr) -> Option<String> {
    (!bound.ip().is_loopback()).then(|| {
        format!(
            "--http {bound}: the status page has no authentication and reaches beyond this machine: anyone who reaches it reads every build's job file, folders and progress, which over TLS only client identities may; bind loopback (--http PORT) and tunnel to it"
        )
    })
}

const HTML: &str = "text/html; charset=utf-8";

fn route(url: &str, data: &Shared) -> (u16, &'static str, Vec<u8>) {
    let path = url.split('?').next().unwrap_or(url);
    let data = match data.lock() {
        Ok(d) => d,
        Err(poisoned) => poisoned.into_inner(),
    };
    let build = |id: &str| data.status.builds.iter().find(|b| b.id == id);
    match path.trim_end_matches('/') {
        "" => (200, HTML, index(&data).into_bytes()),
        "/api/status" => (
            200,
            "application/json",
            serde_json::to_vec_pretty(&data.status).unwrap_or_default(),
        ),
        p => {
            let Some(rest) = p.strip_prefix("/build/") else {
                return not_found(path);
            };
            let (id, file) = rest.split_once('/').unwrap_or((rest, ""));
            let Some(b) = build(id) else {
                return not_found(path);
            };
            match file {
                "" => (200, HTML, build_page(b, &data).into_bytes()),
                "graph.svg" => match drawing(b, &data) {
                    Some(svg) => (200, "image/svg+xml", svg.into_bytes()),
                    None => not_found(path),
                },
                "manifest.json" => match std::fs::read(Path::new(&b.dir).join("manifest.json")) {
                    Ok(bytes) => (200, "application/json", bytes),
                    Err(_) => not_found(path),
                },
                "contact-sheet.png" => match contact_sheet(&b.dir) {
                    Some(png) => (200, "image/png", png),
                    None => not_found(path),
                },
                _ => not_found(path),
            }
        }
    }
}

/// The most characters of a missing path the 404 page repeats: a 2 MB path
/// asked for must not get a 2 MB answer.
const ECHOED_PATH_CHARS: usize = 120;

fn not_found(path: &str) -> (u16, &'static str, Vec<u8>) {
    let shown: String = path.chars().take(ECHOED_PATH_CHARS).collect();
    let cut = if shown.len() < path.len() { "..." } else { "" };
    let body = page(
        "not found",
        &format!(
            "<p>Nothing at {}{cut}. <a href=\"/\">Back to the builds</a>.</p>",
            Xml(&shown)
        ),
    );
    (404, HTML, body.into_bytes())
}

fn contact_sheet(dir: &str) -> Option<Vec<u8>> {
    let m = leap_dataset::manifest::Manifest::read(Path::new(dir)).ok()??;
    crate::sheet::contact_sheet(Path::new(dir), &m).ok()
}

/// A build's machine with its transitions coloured.
fn drawing(b: &BuildStatus, data: &PageData) -> Option<String> {
    let bytes = std::fs::read(Path::new(&b.dir).join("smsl.json")).ok()?;
    let smsl: Smsl = serde_json::from_slice(&bytes).ok()?;
    let live = data.transitions.get(&b.id);
    let done = b.state == BuildState::Done;
    Some(graph::svg(&smsl, &|t| match live.and_then(|l| l.get(t)) {
        Some(s) => *s,
        None if done => TransitionStatus::Done,
        None => TransitionStatus::Pending,
    }))
}

fn page(title: &str, body: &str) -> String {
    format!(
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta http-equiv="refresh" content="5">
<title>{title} - leap</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; }}
table {{ border-collapse: collapse; margin-bottom: 1.5em; }}
td, th {{ padding: 0.3em 0.8em; border-bottom: 1px solid #ddd; text-align: left; }}
.bar {{ width: 12em; height: 0.9em; background: #eee; display: inline-block; }}
.bar span {{ display: block; height: 100%; background: #3a7; }}
.failed {{ color: #b22; }}
</style></head>
<body><h1>{title}</h1>
{body}
</body></html>
"#,
        title = Xml(title)
    )
}

fn percent(done: u64, all: u64) -> f64 {
    if all == 0 {
        100.0
    } else {
        100.0 * done as f64 / all as f64
    }
}

fn build_row(out: &mut String, b: &BuildStatus) {
    let p = percent(b.demos_done, b.demos);
    let _ = write!(
        out,
        r#"<tr class="build" data-build="{id}"><td><a href="/build/{id}">{id}</a></td><td class="state {state}">{state}</td><td><span class="bar"><span style="width: {p:.0}%"></span></span> {done}/{all} demos</td><td>{jd}/{jobs} jobs ({reused} reused)</td><td>{rate:.1} demos/s</td><td>{workers}</td><td>{links}</td></tr>"#,
        id = Xml(&b.id),
        state = Xml(b.state.name()),
        done = b.demos_done,
        all = b.demos,
        jd = b.jobs_done,
        jobs = b.jobs,
        reused = b.jobs_reused,
        rate = b.demos_per_s,
        workers = b.workers,
        links = if b.state == BuildState::Done {
            format!(
                r#"<a href="/build/{id}/manifest.json">manifest</a> <a href="/build/{id}/contact-sheet.png">contact sheet</a>"#,
                id = Xml(&b.id)
            )
        } else {
            String::new()
        }
    );
}

fn index(data: &PageData) -> String {
    let s = &data.status;
    let mut body = String::from("<h2>Builds</h2>");
    if s.builds.is_empty() {
        body.push_str("<p>No builds yet: <code>coordinator submit JOB.toml --to ...</code></p>");
    } else {
        body.push_str("<table><tr><th>build</th><th>state</th><th>progress</th><th>jobs</th><th>rate</th><th>workers</th><th></th></tr>");
        for b in &s.builds {
            build_row(&mut body, b);
        }
        body.push_str("</table>");
    }
    body.push_str("<h2>Workers</h2>");
    if s.workers.is_empty() {
        body.push_str("<p>None seen yet: <code>worker --connect ENDPOINT --stay</code></p>");
    } else {
        body.push_str("<table><tr><th>name</th><th>host</th><th>slots</th><th>build</th><th>running</th><th>jobs</th><th>demos/s</th><th></th></tr>");
        for w in &s.workers {
            let _ = write!(
                body,
                r#"<tr class="worker"><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td></tr>"#,
                Xml(&w.name),
                Xml(&w.host),
                w.slots,
                Xml(w.build.as_deref().unwrap_or("-")),
                w.running,
                w.jobs_done,
                w.demos_per_s,
                if w.connected { "connected" } else { "gone" }
            );
        }
        body.push_str("</table>");
    }
    let failures: Vec<_> = s
        .builds
        .iter()
        .flat_map(|b| b.failures.iter().map(move |f| (b, f)))
        .take(20)
        .collect();
    if !failures.is_empty() {
        body.push_str("<h2>Recent failures</h2><ul>");
        for (b, f) in failures {
            let _ = write!(
                body,
                r#"<li class="failed">{}: job {} ({}) after {} tries: {}</li>"#,
                Xml(&b.id),
                Xml(&f.job),
                Xml(&f.output),
                f.tries,
                Xml(&f.error)
            );
        }
        body.push_str("</ul>");
    }
    page("leap builds", &body)
}

fn build_page(b: &BuildStatus, data: &PageData) -> String {
    let mut body = String::from(
        "<p><a href=\"/\">All builds</a></p><table><tr><th>build</th><th>state</th><th>progress</th><th>jobs</th><th>rate</th><th>workers</th><th></th></tr>",
    );
    build_row(&mut body, b);
    body.push_str("</table>");
    if let Some(e) = &b.error {
        let _ = write!(body, r#"<p class="failed">{}</p>"#, Xml(e));
    }
    if let Some(m) = b.mean_success {
        let _ = write!(
            body,
            "<p>Trained policy: mean success {m:.3} (<code>model/eval.json</code>)</p>"
        );
    }
    let _ = write!(
        body,
        "<p>Version folder: <code>{}</code>; origin: {}</p><h2>State machine</h2>",
        Xml(&b.dir),
        Xml(&b.origin)
    );
    match drawing(b, data) {
        Some(svg) => body.push_str(&svg),
        None => body.push_str("<p>The machine is not planned yet.</p>"),
    }
    page(&b.id, &body)
}

#[cfg(test)]
mod tests {
    use super::{bind_address, exposure_warning, not_found};

    #[test]
    fn a_page_beyond_loopback_is_warned_of() {
        let open = exposure_warning("0.0.0.0:8080".parse().expect("addr")).expect("warned");
        assert!(open.contains("no authentication"), "{open}");
        assert_eq!(
            exposure_warning("127.0.0.1:8080".parse().expect("addr")),
            None
        );
        assert_eq!(exposure_warning("[::1]:8080".parse().expect("addr")), None);
    }

    #[test]
    fn a_missing_page_repeats_only_the_start_of_a_long_path() {
        let (code, _, body) = not_found(&format!("/build/{}", "a".repeat(2 << 20)));
        assert_eq!(code, 404);
        let body = String::from_utf8(body).expect("utf-8");
        assert!(
            body.len() < 4096 && body.contains("aaa..."),
            "{} bytes",
            body.len()
        );
        let (_, _, short) = not_found("/nope<");
        assert!(
            String::from_utf8(short)
                .expect("utf-8")
                .contains("/nope&lt;.")
        );
    }

    #[test]
    fn a_bare_port_binds_loopback() {
        assert_eq!(bind_address("8080"), "127.0.0.1:8080");
        assert_eq!(bind_address("0.0.0.0:8080"), "0.0.0.0:8080");
    }
}
