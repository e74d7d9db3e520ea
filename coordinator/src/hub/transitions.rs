//! How far each transition's demos are in a build being served: what the
//! status page's drawing colours its edges by. The hub decides it; the
//! drawing (`crate::graph`) only shows it.

use leap_common::jobs::{Job, JobKind};

/// How far a transition's demos are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransitionStatus {
    /// No demo of it has been recorded yet.
    Pending,
    /// Its demos are being recorded.
    Running,
    /// All its demos are recorded.
    Done,
    /// Recording its demos failed.
    Failed,
}

impl TransitionStatus {
    /// Every status, in legend order.
    pub const ALL: [TransitionStatus; 4] = [
        TransitionStatus::Pending,
        TransitionStatus::Running,
        TransitionStatus::Done,
        TransitionStatus::Failed,
    ];

    /// Its name: `pending`, `running`, `done`, `failed`.
    pub fn name(self) -> &'static str {
        match self {
            TransitionStatus::Pending => "pending",
            TransitionStatus::Running => "running",
            TransitionStatus::Done => "done",
            TransitionStatus::Failed => "failed",
        }
    }
}

/// Each transition's status from its demo jobs' (every seed records each
/// transition once): failed if a job recording it failed, else running if one
/// runs, else done once every one is committed. `job_status(i)` is job `i`'s.
pub fn statuses(
    jobs: &[Job],
    job_status: impl Fn(usize) -> TransitionStatus,
) -> Vec<TransitionStatus> {
    use TransitionStatus::*;
    let mut out: Vec<Option<TransitionStatus>> = Vec::new();
    for (i, job) in jobs.iter().enumerate() {
        let JobKind::Demos { first, count, .. } = job.kind else {
            continue;
        };
        let this = job_status(i);
        let end = (first + count) as usize;
        if out.len() < end {
            out.resize(end, None);
        }
        for slot in &mut out[first as usize..end] {
            *slot = Some(match (*slot, this) {
                (None, s) => s,
                (Some(Failed), _) | (_, Failed) => Failed,
                (Some(Running), _) | (_, Running) => Running,
                (Some(Done), Done) => Done,
                _ => Pending,
            });
        }
    }
    out.into_iter().map(|s| s.unwrap_or(Pending)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use TransitionStatus::*;
    use leap_common::jobs::JobId;

    fn demos(seed: u64, first: u32, count: u32) -> Job {
        Job {
            id: JobId(format!("{seed}-{first}")),
            kind: JobKind::Demos {
                seed,
                first,
                count,
                file_index: 0,
                first_episode: 0,
            },
            inputs: Vec::new(),
            output: String::new(),
        }
    }

    /// Two seeds record transitions 0-3 in shards of two; a stage-1 job counts for none.
    #[test]
    fn a_transition_is_as_far_as_its_least_finished_demo() {
        let jobs = vec![
            Job {
                id: JobId("walk".into()),
                kind: JobKind::StateConfigs { seed: 0 },
                inputs: Vec::new(),
                output: String::new(),
            },
            demos(0, 0, 2),
            demos(0, 2, 2),
            demos(1, 0, 2),
            demos(1, 2, 2),
        ];
        let all = |s: TransitionStatus| statuses(&jobs, |_| s);
        assert_eq!(all(Done), [Done; 4]);
        assert_eq!(all(Pending), [Pending; 4]);
        // Seed 0 done; seed 1: first shard running, second failed.
        let mixed = statuses(&jobs, |i| [Done, Done, Done, Running, Failed][i]);
        assert_eq!(mixed, [Running, Running, Failed, Failed]);
        // Done only once every seed's demo is: one pending seed holds it back.
        let half = statuses(&jobs, |i| [Done, Done, Done, Pending, Done][i]);
        assert_eq!(half, [Pending, Pending, Done, Done]);
        assert_eq!(statuses(&[], |_| Done), []);
    }
}
