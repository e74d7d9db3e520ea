//! leap as the checker of a drafted job file, in three stages, each as the
//! real program runs it: the loader (`JobFile`), the planner (`smsl::plan`)
//! and the scripted expert in the simulator (`worker run-one`, a child
//! process: the coordinator links no simulator). A stage's findings are
//! written for the model to act on.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use leap_common::job_file::JobFile;
use leap_common::smsl::{self, Smsl};
use serde::Serialize;

use crate::pipeline::check::PlanLimits;
use crate::pipeline::worker_call::{self, Called};

/// The stages, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Parse, keys, names, expressions.
    Load,
    /// States, operations, transitions, reachability.
    Plan,
    /// The scripted expert on a sample of transitions.
    Expert,
}

impl Stage {
    /// Its name, as `--json` and the transcript give it.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Load => "load",
            Stage::Plan => "plan",
            Stage::Expert => "expert",
        }
    }

    fn title(self) -> &'static str {
        match self {
            Stage::Load => "check 1 of 3 (the loader)",
            Stage::Plan => "check 2 of 3 (the planner)",
            Stage::Expert => "check 3 of 3 (the expert in the simulator)",
        }
    }
}

/// The planner's counts of a draft.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Valid states.
    pub states: usize,
    /// Operations.
    pub operations: usize,
    /// Valid transitions.
    pub transitions: usize,
    /// States not reachable from the initial one.
    pub unreachable_states: usize,
    /// Steps of the shortest solution, when the job names a goal.
    pub solution_steps: Option<usize>,
}

/// What the checks made of one draft.
#[derive(Clone, Debug, Serialize)]
pub struct Verdict {
    /// The last stage run (the failing one, or `expert` when all passed).
    pub stage: Stage,
    /// Whether every stage passed.
    pub passed: bool,
    /// What goes back to the model (and into the job file's header when it passed).
    pub feedback: String,
    /// The planner's counts, once it ran.
    pub counts: Option<Counts>,
    /// Expert demos that succeeded, and how many ran.
    pub demos: Option<(usize, usize)>,
}

impl Verdict {
    fn failed(stage: Stage, findings: String, counts: Option<Counts>) -> Verdict {
        Verdict {
            stage,
            passed: false,
            feedback: format!("{} failed: {findings}", stage.title()),
            counts,
            demos: None,
        }
    }
}

/// How a draft is checked.
pub struct Checker {
    /// The `worker` program (`run-one`).
    pub worker: PathBuf,
    /// Where drafts are written to be checked: beside the output, so that
    /// `scene.assets` resolves as it will in the written file.
    pub scratch: PathBuf,
    /// The name the model knows the file by (the output path), for messages.
    pub shown_as: String,
    /// Transitions the expert runs, spread over the plan.
    pub sample: usize,
    /// Seeds per sampled transition.
    pub seeds: u64,
    /// The longest one expert run may take.
    pub run_timeout: Duration,
    /// The assets folder drafts may use (`--assets`), canonical: a draft
    /// naming another is not checked against the machine's files.
    pub assets: PathBuf,
    /// How the job file names it (`scene.assets = "..."`), for feedback.
    pub assets_setting: String,
    /// How far a draft's plan may grow, whatever its `[plan]` says: a
    /// service's limits.
    pub limits: PlanLimits,
}

/// The scratch file goes when the check is over, whatever happened.
struct Scratch<'a>(&'a Path);

impl Drop for Scratch<'_> {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(self.0);
    }
}

impl Checker {
    /// Runs the stages on `text` until one fails.
    pub fn check(&self, text: &str) -> anyhow::Result<Verdict> {
        std::fs::write(&self.scratch, text).map_err(|e| {
            anyhow::anyhow!("cannot write the draft to {}: {e}", self.scratch.display())
        })?;
        let _scratch = Scratch(&self.scratch);
        let shown =
            |message: String| message.replace(&self.scratch.display().to_string(), &self.shown_as);
        // 1. The loader.
        let job = match JobFile::load(&self.scratch, &[]) {
            Ok(job) => job,
            Err(e) => return Ok(Verdict::failed(Stage::Load, shown(e.to_string()), None)),
        };
        let mut job = job;
        let capped = self.limits.clamp(&mut job.spec.plan);
        let task = match job.compile() {
            Ok(task) => task,
            Err(e) => return Ok(Verdict::failed(Stage::Load, shown(e.to_string()), None)),
        };
        // 2. The planner.
        let started = Instant::now();
        let machine = match smsl::plan(&task) {
            Ok(m) => m,
            Err(e) => {
                let limits = if capped {
                    format!(
                        " Drafts are planned within {} candidates, {} states and {} transitions, whatever [plan] says: make the task smaller.",
                        self.limits.max_candidates,
                        self.limits.max_states,
                        self.limits.max_transitions
                    )
                } else {
                    String::new()
                };
                return Ok(Verdict::failed(
                    Stage::Plan,
                    format!("{}{limits}", shown(format!("{e:#}"))),
                    None,
                ));
            }
        };
        let counts = counts(&machine);
        let mut findings = plan_findings(&machine);
        // Replanning once per constraint is cheap for a task that plans fast.
        if started.elapsed() < Duration::from_secs(1) {
            findings.extend(idle_constraints(&job, &counts));
        }
        let summary = plan_summary(&counts);
        if machine.transitions.is_empty() {
            return Ok(Verdict::failed(
                Stage::Plan,
                format!(
                    "{summary}. There is no transition: no operation can run in any valid state \
                     (check the operations' `requires`, the transition constraints and the \
                     initial state).{}",
                    bullets(&findings)
                ),
                Some(counts),
            ));
        }
        // 3. The expert.
        if job.spec.scene.is_none() {
            return Ok(Verdict::failed(
                Stage::Expert,
                format!(
                    "{summary}. The job has no [scene]: the simulator needs one (fixed objects, \
                     entity assets, positions' slots, tolerance).{}",
                    bullets(&findings)
                ),
                Some(counts),
            ));
        }
        if !self.within_assets(&job) {
            return Ok(Verdict::failed(
                Stage::Expert,
                format!(
                    "{summary}. [scene] assets must be \"{}\", the only folder this draft may name assets in; set it so and name only the listed assets.{}",
                    self.assets_setting,
                    bullets(&findings)
                ),
                Some(counts),
            ));
        }
        let runs = self.expert_runs(&machine);
        let mut failures = Vec::new();
        for &(transition, seed) in &runs {
            match self.run_one(transition, seed) {
                Ok(None) => {}
                Ok(Some(why)) => failures.push(format!(
                    "transition {transition} `{}` (seed {seed}): {why}",
                    machine.transitions[transition as usize].goal
                )),
                // The scene does not build: every run would say the same.
                Err(why) => {
                    return Ok(Verdict::failed(
                        Stage::Expert,
                        format!(
                            "{summary}. The simulator cannot run transition {transition}: {}{}",
                            shown(why),
                            bullets(&findings)
                        ),
                        Some(counts),
                    ));
                }
            }
        }
        let passed_demos = runs.len() - failures.len();
        let demos = format!(
            "the expert succeeded in {passed_demos} of {} demos ({} transitions x {} seeds)",
            runs.len(),
            runs.len() / self.seeds.max(1) as usize,
            self.seeds
        );
        if !failures.is_empty() {
            let mut v = Verdict::failed(
                Stage::Expert,
                format!(
                    "{summary}; {demos}. Fix the [scene] (slots, fixed objects, tolerance, \
                     assets) or the task so that these succeed:{}{}",
                    bullets(&failures),
                    bullets(&findings)
                ),
                Some(counts),
            );
            v.demos = Some((passed_demos, runs.len()));
            return Ok(v);
        }
        Ok(Verdict {
            stage: Stage::Expert,
            passed: true,
            feedback: format!(
                "every check passed: {summary}; {demos}.{}",
                bullets(&findings)
            ),
            counts: Some(counts),
            demos: Some((passed_demos, runs.len())),
        })
    }

    /// Whether the draft's `scene.assets` is the allowed folder or inside it.
    /// Whether another folder exists is not said: that would tell the model
    /// about the machine's files.
    fn within_assets(&self, job: &JobFile) -> bool {
        let leap_scene::assets::AssetSource::Dir(dir) =
            leap_scene::assets::AssetSource::of_job(job)
        else {
            return false;
        };
        dir.canonicalize()
            .is_ok_and(|d| d.starts_with(&self.assets))
    }

    /// (transition, seed) pairs: `sample` transitions spread evenly over the
    /// plan, each with seeds 0..`seeds`.
    fn expert_runs(&self, m: &Smsl) -> Vec<(u32, u64)> {
        let n = m.transitions.len();
        let k = self.sample.min(n).max(1);
        let mut picked: Vec<u32> = (0..k).map(|i| (i * n / k) as u32).collect();
        picked.dedup();
        picked
            .into_iter()
            .flat_map(|t| (0..self.seeds).map(move |s| (t, s)))
            .collect()
    }

    /// `Ok(None)`: the expert succeeded; `Ok(Some(why))`: it failed;
    /// `Err(why)`: the program could not run the transition at all.
    fn run_one(&self, transition: u32, seed: u64) -> Result<Option<String>, String> {
        let called = worker_call::call(
            Command::new(&self.worker)
                .arg("run-one")
                .arg(&self.scratch)
                .args(["--transition", &transition.to_string()])
                .args(["--seed", &seed.to_string(), "--json"]),
            None,
            self.run_timeout,
        )
        .map_err(|e| format!("cannot start {}: {e}", self.worker.display()))?;
        let output = match called {
            Called::Exited(answer) => answer,
            Called::TimedOut => {
                return Ok(Some(format!(
                    "the demo did not end within {} s",
                    self.run_timeout.as_secs()
                )));
            }
        };
        if let Some(why) = output.failure() {
            return Err(why);
        }
        let outcome: serde_json::Value = serde_json::from_slice(&output.stdout)
            .map_err(|e| format!("the worker's answer is not JSON: {e}"))?;
        if outcome["success"].as_bool() == Some(true) {
            return Ok(None);
        }
        Ok(Some(
            outcome["failure"]
                .as_str()
                .unwrap_or("the expert failed without a reason")
                .to_string(),
        ))
    }
}

fn counts(m: &Smsl) -> Counts {
    Counts {
        states: m.states.len(),
        operations: m.operations.len(),
        transitions: m.transitions.len(),
        unreachable_states: m.coverage.unreachable_states.len(),
        solution_steps: m.goal_state.map(|_| m.whole_puzzle().len()),
    }
}

fn plan_summary(c: &Counts) -> String {
    let goal = match c.solution_steps {
        Some(steps) => format!(", the goal {steps} steps from the initial state"),
        None => ", no [goal]".to_string(),
    };
    format!(
        "{} states, {} operations, {} transitions, {} unreachable states{goal}",
        c.states, c.operations, c.transitions, c.unreachable_states
    )
}

/// What the planner would warn about.
fn plan_findings(m: &Smsl) -> Vec<String> {
    let mut out = Vec::new();
    let mut used = vec![false; m.operations.len()];
    for t in &m.transitions {
        used[t.operation.0 as usize] = true;
    }
    let idle: Vec<&str> = m
        .operations
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(o, _)| o.name.as_str())
        .collect();
    if !idle.is_empty() {
        out.push(format!(
            "{} of {} operations have no transition: {}",
            idle.len(),
            m.operations.len(),
            names(&idle)
        ));
    }
    let unreachable = &m.coverage.unreachable_states;
    if !unreachable.is_empty() {
        let states: Vec<&str> = unreachable
            .iter()
            .map(|s| m.states[s.0 as usize].name.as_str())
            .collect();
        out.push(format!(
            "{} states cannot be reached from the initial state: {}",
            unreachable.len(),
            names(&states)
        ));
    }
    if m.goal_state.is_none() {
        out.push(
            "the job names no [goal]: whole puzzles would end at the farthest state".to_string(),
        );
    }
    out
}

/// Constraints that change nothing (always true where the others allow) or
/// that reject everything: found by planning once without each.
fn idle_constraints(job: &JobFile, with_all: &Counts) -> Vec<String> {
    let mut out = Vec::new();
    let constraints = &job.spec.constraints;
    let names: Vec<(bool, String)> = constraints
        .state
        .keys()
        .map(|k| (true, k.clone()))
        .chain(constraints.transition.keys().map(|k| (false, k.clone())))
        .collect();
    for (is_state, name) in names.into_iter().take(16) {
        let mut without = job.clone();
        let kind = if is_state {
            without.spec.constraints.state.remove(&name);
            "state"
        } else {
            without.spec.constraints.transition.remove(&name);
            "transition"
        };
        let Some(c) = without
            .compile()
            .ok()
            .and_then(|t| smsl::plan(&t).ok())
            .map(|m| counts(&m))
        else {
            continue;
        };
        if (c.states, c.transitions) == (with_all.states, with_all.transitions) {
            out.push(format!(
                "constraints.{kind}.{name} rejects nothing the others allow (the same {} states \
                 and {} transitions without it): it is always true here, or it does not say what \
                 was meant",
                c.states, c.transitions
            ));
        } else if (with_all.states == 0 && c.states > 0)
            || (with_all.transitions == 0 && c.transitions > 0)
        {
            out.push(format!(
                "constraints.{kind}.{name} rejects everything: without it there are {} states \
                 and {} transitions",
                c.states, c.transitions
            ));
        }
    }
    out
}

/// A few names, and how many more.
fn names(all: &[&str]) -> String {
    let shown: Vec<&str> = all.iter().take(5).copied().collect();
    match all.len() - shown.len() {
        0 => shown.join(", "),
        more => format!("{} and {more} more", shown.join(", ")),
    }
}

fn bullets(items: &[String]) -> String {
    items.iter().map(|i| format!("\n- {i}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker(dir: &Path) -> Checker {
        Checker {
            worker: PathBuf::from("/nonexistent/worker"),
            scratch: dir.join(".draft.toml"),
            shown_as: "jobs/draft.toml".into(),
            sample: 4,
            seeds: 2,
            run_timeout: Duration::from_secs(5),
            assets: repo_assets().canonicalize().expect("the assets folder"),
            assets_setting: repo_assets().display().to_string(),
            limits: PlanLimits::default(),
        }
    }

    fn repo_assets() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets")
    }

    /// Hanoi naming the repository's assets by their absolute path.
    fn hanoi_here() -> String {
        hanoi().replace(
            "[scene]\n",
            &format!("[scene]\nassets = \"{}\"\n", repo_assets().display()),
        )
    }

    /// A tester's draft named `assets = "/etc"` and was checked against the
    /// machine's files; one raising `plan.max_states` had a 14-ring Hanoi
    /// planned for 95 s. Drafts stay inside --assets and the service's limits.
    #[test]
    fn a_draft_stays_inside_its_assets_folder_and_the_services_limits() {
        let dir = tempfile::tempdir().expect("temp dir");
        for elsewhere in ["/etc", "/", "/nonexistent"] {
            let text =
                hanoi().replace("[scene]\n", &format!("[scene]\nassets = \"{elsewhere}\"\n"));
            let v = checker(dir.path()).check(&text).expect("checked");
            assert_eq!(
                (v.stage, v.passed),
                (Stage::Expert, false),
                "{}",
                v.feedback
            );
            assert!(
                v.feedback
                    .contains("the only folder this draft may name assets in")
                    && !v.feedback.contains("cannot start"),
                "{elsewhere}: {}",
                v.feedback
            );
        }
        let mut small = checker(dir.path());
        small.limits.max_states = 20;
        let raised = hanoi_here().replace("[plan]\n", "[plan]\nmax_states = 100000\n");
        let v = small.check(&raised).expect("checked");
        assert_eq!((v.stage, v.passed), (Stage::Plan, false), "{}", v.feedback);
        assert!(
            v.feedback
                .contains("Drafts are planned within 10000000 candidates, 20 states"),
            "{}",
            v.feedback
        );
    }

    fn hanoi() -> String {
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/hanoi.toml"))
            .expect("hanoi")
    }

    #[test]
    fn a_load_error_names_the_output_with_its_line() {
        let dir = tempfile::tempdir().expect("temp dir");
        let v = checker(dir.path())
            .check("[task]\nname = \"x\"\nbogus = 1\n")
            .expect("checked");
        assert_eq!((v.stage, v.passed), (Stage::Load, false));
        assert!(
            v.feedback
                .starts_with("check 1 of 3 (the loader) failed: jobs/draft.toml:"),
            "{}",
            v.feedback
        );
        assert!(
            !dir.path().join(".draft.toml").exists(),
            "the scratch file goes"
        );
    }

    #[test]
    fn a_plan_without_transitions_fails_with_its_counts() {
        let dir = tempfile::tempdir().expect("temp dir");
        // Without a goal (one the planner could not reach would be its error).
        let text = hanoi()
            .replace(
                "requires = \"is_empty(to) || radius(top(to)) > radius(entity)\"",
                "requires = \"false\"",
            )
            .replace("[goal]\nblue = [\"green\", \"yellow\", \"gray\"]\n", "");
        let v = checker(dir.path()).check(&text).expect("checked");
        assert_eq!((v.stage, v.passed), (Stage::Plan, false), "{}", v.feedback);
        assert!(v.feedback.contains("27 states"), "{}", v.feedback);
        assert!(v.feedback.contains("no transition"), "{}", v.feedback);
        assert!(
            v.feedback.contains("have no transition: move_gray_to_blue"),
            "{}",
            v.feedback
        );
    }

    #[test]
    fn a_constraint_that_rejects_nothing_is_reported() {
        let dir = tempfile::tempdir().expect("temp dir");
        let text = hanoi().replace(
            "[[operations]]",
            "[constraints.state]\nalways = \"true\"\n\n[[operations]]",
        );
        let job = JobFile::parse(Path::new("hanoi.toml"), &text, &[]).expect("parses");
        let m = smsl::plan(&job.compile().expect("compiles")).expect("plans");
        let found = idle_constraints(&job, &counts(&m));
        assert!(
            found.len() == 1 && found[0].contains("constraints.state.always rejects nothing"),
            "{found:?}"
        );
        let _ = dir;
    }

    #[test]
    fn a_worker_that_cannot_run_stops_the_expert_check() {
        let dir = tempfile::tempdir().expect("temp dir");
        let v = checker(dir.path()).check(&hanoi_here()).expect("checked");
        assert_eq!((v.stage, v.passed), (Stage::Expert, false));
        assert!(
            v.feedback.contains("cannot start /nonexistent/worker"),
            "{}",
            v.feedback
        );
        assert_eq!(v.counts.map(|c| c.transitions), Some(78));
    }

    #[test]
    fn the_sample_spreads_over_the_plan() {
        let dir = tempfile::tempdir().expect("temp dir");
        let job = JobFile::parse(Path::new("hanoi.toml"), &hanoi(), &[]).expect("parses");
        let m = smsl::plan(&job.compile().expect("compiles")).expect("plans");
        let runs = checker(dir.path()).expert_runs(&m);
        assert_eq!(
            runs,
            vec![
                (0, 0),
                (0, 1),
                (19, 0),
                (19, 1),
                (39, 0),
                (39, 1),
                (58, 0),
                (58, 1)
            ]
        );
    }
}
