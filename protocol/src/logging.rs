//! The binaries' log lines: tracing to stderr at `warn` unless `RUST_LOG`
//! says otherwise. Zenoh retries an endpoint that does not answer every few
//! hundred milliseconds and warns each time, with the source paths of its
//! error chain: a closed port gave 40-100 such lines before leap's own error.
//! Each distinct zenoh warning is said once, without the paths, so a reason
//! worth reading (a certificate refused as expired) still shows.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing::{Event, Subscriber};
use tracing_subscriber::fmt::format::{Format, Writer};
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::layer::{Context, SubscriberExt};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

/// Distinct zenoh warnings remembered; past it, new ones are dropped too.
const MAX_REMEMBERED: usize = 256;

/// Installs the subscriber of `coordinator` and `worker`.
pub fn init() {
    let explicit = std::env::var_os("RUST_LOG").is_some();
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn"));
    let fmt = tracing_subscriber::fmt::layer()
        .without_time()
        // Plain text: the line is rewritten after formatting (no colour codes
        // to cut through).
        .with_ansi(false)
        .with_writer(std::io::stderr)
        // A closed stderr loses log lines; reporting that would panic.
        .log_internal_errors(false)
        .event_format(WithoutLocations(Format::default().without_time()));
    // Whoever set RUST_LOG asked for every line.
    let once = (!explicit).then(OncePerReason::default);
    let _ = tracing_subscriber::registry()
        .with(filter)
        .with(once)
        .with(fmt)
        .try_init();
}

/// `message` without the ` at /path/file.rs:LINE.` locations zenoh's errors
/// append to each cause.
pub fn without_locations(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find(" at /") {
        let tail = &rest[i + 4..];
        let end = tail
            .find(|c: char| c.is_whitespace() || c == ']' || c == ')')
            .unwrap_or(tail.len());
        let location = &tail[..end];
        let is_source_line = location.find(".rs:").is_some_and(|at| {
            let line = location[at + 4..].trim_end_matches('.');
            !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit())
        });
        if is_source_line {
            out.push_str(rest[..i].trim_end());
            rest = &tail[end..];
        } else {
            out.push_str(&rest[..i + 4]);
            rest = tail;
        }
    }
    out.push_str(rest);
    out
}

/// Lets each distinct zenoh warning through once.
#[derive(Default)]
struct OncePerReason {
    seen: Mutex<HashSet<String>>,
}

impl<S: Subscriber> Layer<S> for OncePerReason {
    fn event_enabled(&self, event: &Event<'_>, _: Context<'_, S>) -> bool {
        if !event.metadata().target().starts_with("zenoh") {
            return true;
        }
        let mut text = Message::default();
        event.record(&mut text);
        let reason = without_locations(&text.0);
        let Ok(mut seen) = self.seen.lock() else {
            return true;
        };
        seen.len() < MAX_REMEMBERED && seen.insert(reason)
    }
}

/// An event's fields as text.
#[derive(Default)]
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        let _ = write!(self.0, "{}={value:?} ", field.name());
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        let _ = write!(self.0, "{}={value} ", field.name());
    }
}

/// The default line, without source locations.
struct WithoutLocations<F>(F);

impl<S, N, F> FormatEvent<S, N> for WithoutLocations<F>
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
    F: FormatEvent<S, N>,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> std::fmt::Result {
        let mut line = String::new();
        self.0.format_event(ctx, Writer::new(&mut line), event)?;
        writer.write_str(&without_locations(&line))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_locations_are_dropped_and_the_rest_kept() {
        let zenoh = "Unable to connect to tcp/127.0.0.1:1! Can not create a new TCP link bound to tcp/127.0.0.1:1: [127.0.0.1:1: Connection refused (os error 111) at /root/.cargo/registry/src/zenoh-link-commons-1.10.2/src/tcp.rs:105.] at /root/.cargo/registry/src/zenoh-link-commons-1.10.2/src/tcp.rs:133. at /root/.cargo/registry/src/zenoh-link-tcp-1.10.2/src/unicast.rs:287.";
        assert_eq!(
            without_locations(zenoh),
            "Unable to connect to tcp/127.0.0.1:1! Can not create a new TCP link bound to tcp/127.0.0.1:1: [127.0.0.1:1: Connection refused (os error 111)]"
        );
        // Words that merely look like one stay.
        let plain = "the key is at /etc/leap/key.pem and looked at /x.rs:abc";
        assert_eq!(without_locations(plain), plain);
    }
}
