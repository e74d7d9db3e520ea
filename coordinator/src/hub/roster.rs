//! Every worker the hub has seen, across builds and reconnections: what
//! `status` shows and a service stores. One type owns the records; the hub's
//! handlers tell it what happened, and the service takes what changed since
//! it last stored them.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use leap_protocol::build_id::BuildId;

/// A worker as the hub knows it, across builds (what `status` shows).
#[derive(Clone, Debug)]
pub struct WorkerSeen {
    /// Its name.
    pub name: String,
    /// Its host.
    pub host: String,
    /// Its slots.
    pub slots: u32,
    /// The build it serves and its id there.
    pub serving: Option<(BuildId, u64)>,
    /// Jobs it finished.
    pub jobs_done: u64,
    /// Demos it recorded.
    pub demos_done: u64,
    /// Milliseconds since the Unix epoch.
    pub first_seen_ms: u64,
    /// Its last message.
    pub last_seen_ms: u64,
    /// Since when it is connected, and the demos it recorded since.
    pub connected: Option<(Instant, u64)>,
}

/// Workers by (name, host), with which changed since [`Roster::take_changed`].
#[derive(Debug, Default)]
pub struct Roster {
    workers: BTreeMap<(String, String), WorkerSeen>,
    changed: BTreeSet<(String, String)>,
}

impl Roster {
    /// A worker was welcomed into `build` as `serving.1` (first seen, or again).
    pub fn welcome(
        &mut self,
        name: &str,
        host: &str,
        slots: u32,
        serving: (&BuildId, u64),
        now_ms: u64,
    ) {
        let key = (name.to_string(), host.to_string());
        let seen = self
            .workers
            .entry(key.clone())
            .or_insert_with(|| WorkerSeen {
                name: name.to_string(),
                host: host.to_string(),
                slots,
                serving: None,
                jobs_done: 0,
                demos_done: 0,
                first_seen_ms: now_ms,
                last_seen_ms: now_ms,
                connected: None,
            });
        seen.slots = slots;
        seen.serving = Some((serving.0.clone(), serving.1));
        seen.last_seen_ms = now_ms;
        seen.connected.get_or_insert((Instant::now(), 0));
        self.changed.insert(key);
    }

    /// Worker `worker` of `build` finished a job of `units` demos.
    pub fn credit(&mut self, build: &str, worker: u64, units: u64, now_ms: u64) {
        self.update(build, worker, |w| {
            w.jobs_done += 1;
            w.demos_done += units;
            w.last_seen_ms = now_ms;
            if let Some((_, d)) = w.connected.as_mut() {
                *d += units;
            }
        });
    }

    /// Worker `worker` of `build` was sent to another build (it says hello again).
    pub fn moved(&mut self, build: &str, worker: u64) {
        self.update(build, worker, |w| w.serving = None);
    }

    /// Worker `worker` of `build` is gone (its liveliness token vanished).
    pub fn gone(&mut self, build: &str, worker: u64) {
        self.update(build, worker, |w| {
            w.serving = None;
            w.connected = None;
        });
    }

    /// `build` ended: its workers serve nothing until they say hello again.
    pub fn build_ended(&mut self, build: &str) {
        for (key, w) in &mut self.workers {
            if w.serving.as_ref().is_some_and(|(id, _)| id == build) {
                w.serving = None;
                self.changed.insert(key.clone());
            }
        }
    }

    /// The worker of this name on this host.
    pub fn get(&self, name: &str, host: &str) -> Option<&WorkerSeen> {
        self.workers.get(&(name.to_string(), host.to_string()))
    }

    /// Every worker, by (name, host).
    pub fn iter(&self) -> impl Iterator<Item = &WorkerSeen> {
        self.workers.values()
    }

    /// The workers whose records changed since the last call.
    pub fn take_changed(&mut self) -> Vec<WorkerSeen> {
        std::mem::take(&mut self.changed)
            .into_iter()
            .filter_map(|key| self.workers.get(&key).cloned())
            .collect()
    }

    fn update(&mut self, build: &str, worker: u64, change: impl FnOnce(&mut WorkerSeen)) {
        let found = self.workers.iter_mut().find(|(_, w)| {
            w.serving
                .as_ref()
                .is_some_and(|(b, id)| b == build && *id == worker)
        });
        if let Some((key, w)) = found {
            change(w);
            self.changed.insert(key.clone());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_worker_is_followed_across_builds_and_reconnections() {
        let mut roster = Roster::default();
        roster.welcome("w1", "h", 2, (&BuildId::named("river-v1"), 4), 10);
        roster.welcome("w2", "h", 1, (&BuildId::named("river-v1"), 5), 10);
        assert_eq!(roster.take_changed().len(), 2);
        assert!(roster.take_changed().is_empty(), "taken");
        roster.credit("river-v1", 4, 30, 20);
        roster.credit("hanoi-v1", 4, 99, 20); // another build's worker 4: nobody here
        let changed = roster.take_changed();
        assert_eq!(changed.len(), 1);
        let w1 = &changed[0];
        assert_eq!(
            (
                w1.name.as_str(),
                w1.jobs_done,
                w1.demos_done,
                w1.last_seen_ms
            ),
            ("w1", 1, 30, 20)
        );
        assert_eq!(w1.connected.map(|(_, d)| d), Some(30));
        // Moved: serves nothing, still connected; gone: not connected either.
        roster.moved("river-v1", 4);
        assert_eq!(roster.get("w1", "h").and_then(|w| w.serving.clone()), None);
        assert!(roster.get("w1", "h").is_some_and(|w| w.connected.is_some()));
        roster.gone("river-v1", 5);
        assert!(
            roster
                .get("w2", "h")
                .is_some_and(|w| w.connected.is_none() && w.serving.is_none())
        );
        assert_eq!(roster.take_changed().len(), 2);
        // Back in another build: the same record, its totals kept.
        roster.welcome("w1", "h", 3, (&BuildId::named("hanoi-v1"), 1), 30);
        roster.build_ended("hanoi-v1");
        let w1 = roster.get("w1", "h").expect("kept");
        assert_eq!((w1.slots, w1.jobs_done, w1.first_seen_ms), (3, 1, 10));
        assert!(w1.serving.is_none());
        assert_eq!(roster.iter().count(), 2);
    }
}
