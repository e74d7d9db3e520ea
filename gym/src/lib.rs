//! `leap_env._native`: leap's simulator for Python, the core of the
//! Gymnasium environments in `gym/python/leap_env` (which own the spaces,
//! the seeding and the registration).
//!
//! A [`Simulation`] is one job file's planned machine and scene; its
//! episodes ([`leap_sim::episode`]) step one trajectory action at a time.
//! Arrays cross the boundary as bytes (little-endian `f32` actions and
//! states, `u8` colour, `u16` depth in millimetres) that the Python side
//! views with numpy. Physics and rendering run without the GIL, so a
//! [`Batch`] steps its episodes on threads of their own. Every error is a
//! Python exception; a panic is caught and raised as `RuntimeError`.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::{Arc, Mutex};

use leap_common::ids::TransitionId;
use leap_common::job_file::JobFile;
use leap_sim::encode;
use leap_sim::episode::{self, Episode as NativeEpisode, Goal, Settings};
use leap_sim::pose::PoseDict;
use leap_sim::render::{self, Image};
use leap_sim::runner::Simulator;
use leap_sim::trajectory::{ACTION_LEN, ACTION_NAMES, STATE_NAMES};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

/// Depth crosses as the datasets store it: whole millimetres.
const DEPTH_UNIT_M: f64 = 0.001;

/// Runs `f`, turning a panic into a `RuntimeError` that says so.
fn guarded<T>(what: &str, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| panic.downcast_ref::<&str>().copied())
            .unwrap_or("no message");
        Err(PyRuntimeError::new_err(format!(
            "internal error while {what}: {why}; please report it with the job file"
        )))
    })
}

/// One job file's machine and scene.
#[pyclass(module = "leap_env._native", frozen)]
struct Simulation {
    sim: Arc<Simulator>,
    fps: u32,
    steps_per_frame: u64,
    resolution: [u32; 2],
}

#[pymethods]
impl Simulation {
    /// Loads, plans and resolves `job` (a job file's path) with `--set`
    /// style overrides.
    #[new]
    #[pyo3(signature = (job, overrides = Vec::new()))]
    fn new(py: Python<'_>, job: String, overrides: Vec<String>) -> PyResult<Simulation> {
        py.detach(|| {
            guarded("loading the job file", || {
                let file = JobFile::load(Path::new(&job), &overrides)
                    .map_err(|e| PyValueError::new_err(e.to_string()))?;
                let sim =
                    Simulator::new(&file).map_err(|e| PyValueError::new_err(e.to_string()))?;
                let dataset = &file.spec.dataset;
                Ok(Simulation {
                    sim: Arc::new(sim),
                    fps: dataset.fps,
                    steps_per_frame: dataset.steps_per_frame(),
                    resolution: dataset.resolution,
                })
            })
        })
    }

    /// The task's name.
    #[getter]
    fn task(&self) -> String {
        self.sim.machine.task.clone()
    }

    /// Frames per second of an episode (the job's `dataset.fps`).
    #[getter]
    fn fps(&self) -> u32 {
        self.fps
    }

    /// The job's camera resolution, `(width, height)`.
    #[getter]
    fn resolution(&self) -> (u32, u32) {
        (self.resolution[0], self.resolution[1])
    }

    /// The cameras' names, in order.
    #[getter]
    fn cameras(&self) -> Vec<&'static str> {
        render::ravens_cameras().iter().map(|c| c.name).collect()
    }

    /// Names of the state's numbers.
    #[getter]
    fn state_names(&self) -> Vec<&'static str> {
        STATE_NAMES.to_vec()
    }

    /// Names of the action's numbers.
    #[getter]
    fn action_names(&self) -> Vec<&'static str> {
        ACTION_NAMES.to_vec()
    }

    /// Operation names, in id order.
    #[getter]
    fn operations(&self) -> Vec<String> {
        self.sim
            .machine
            .operations
            .iter()
            .map(|o| o.name.clone())
            .collect()
    }

    /// Per transition, `(operation id, language goal, source state, next
    /// state)`.
    #[getter]
    fn transitions(&self) -> Vec<(u32, String, u32, u32)> {
        self.sim
            .machine
            .transitions
            .iter()
            .map(|t| (t.operation.0, t.goal.clone(), t.from.0, t.to.0))
            .collect()
    }

    /// A state's readable name.
    fn state_name(&self, state: u32) -> PyResult<String> {
        self.sim
            .machine
            .states
            .get(state as usize)
            .map(|s| s.name.clone())
            .ok_or_else(|| PyValueError::new_err(format!("state {state} does not exist")))
    }

    /// An episode: of `transition` (an id), or with `transition=None` of the
    /// whole puzzle, from the scene `seed` draws; `cameras` by name, drawn at
    /// `width` x `height`; truncated after `max_steps`.
    /// With `scene` (a pose dictionary as JSON, a dataset's stored scene of
    /// the transition's source state) the episode starts there instead.
    #[pyo3(signature = (transition, seed, cameras, width, height, max_steps, scene = None))]
    #[allow(clippy::too_many_arguments)] // reason: Python calls it with keywords
    fn episode(
        &self,
        py: Python<'_>,
        transition: Option<u32>,
        seed: u64,
        cameras: Vec<String>,
        width: usize,
        height: usize,
        max_steps: u32,
        scene: Option<String>,
    ) -> PyResult<Episode> {
        if width == 0 || height == 0 || width > 4096 || height > 4096 {
            return Err(PyValueError::new_err(format!(
                "a camera is 1 to 4096 pixels a side, not {width} x {height}"
            )));
        }
        let all = render::ravens_cameras_at(width, height);
        let chosen = cameras
            .iter()
            .map(|name| {
                all.iter().find(|c| c.name == name).cloned().ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "no camera `{name}`; the cameras: {}",
                        self.cameras().join(", ")
                    ))
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let settings = Settings {
            cameras: chosen,
            steps_per_frame: self.steps_per_frame,
            max_steps: max_steps.max(1),
        };
        let sim = self.sim.clone();
        let native = py.detach(|| {
            guarded("starting an episode", || {
                match (transition, scene) {
                    (Some(t), Some(scene)) => {
                        let dict: PoseDict = serde_json::from_str(&scene).map_err(|e| {
                            PyValueError::new_err(format!(
                                "the stored scene is no pose dictionary: {e}"
                            ))
                        })?;
                        NativeEpisode::of_transition_from(sim, TransitionId(t), &dict, settings)
                    }
                    (Some(t), None) => {
                        NativeEpisode::of_transition(sim, TransitionId(t), seed, settings)
                    }
                    (None, Some(_)) => {
                        return Err(PyValueError::new_err(
                            "a stored scene starts a transition's episode, not a whole puzzle's",
                        ));
                    }
                    (None, None) => NativeEpisode::of_puzzle(sim, seed, settings),
                }
                .map_err(|e| PyValueError::new_err(e.to_string()))
            })
        })?;
        Ok(Episode {
            inner: Mutex::new(Running {
                episode: native,
                views: Vec::new(),
            }),
        })
    }
}

/// An episode and its views' buffers.
struct Running {
    episode: NativeEpisode,
    views: Vec<(&'static str, Image)>,
}

impl Running {
    fn step(&mut self, action: &[f32]) -> PyResult<episode::Step> {
        self.episode.step(action).map_err(|e| match e {
            episode::StepError::Action(_) => PyValueError::new_err(e.to_string()),
            episode::StepError::Ended => PyRuntimeError::new_err(e.to_string()),
        })
    }
}

/// Views as drawn: per camera its name, colour and depth (if asked) bytes.
type Drawn = Vec<(&'static str, Vec<u8>, Option<Vec<u8>>)>;

/// Views as Python unpacks them.
type PyViews<'py> = Vec<(
    &'static str,
    Bound<'py, PyBytes>,
    Option<Bound<'py, PyBytes>>,
)>;

impl Running {
    fn draw(&mut self, depth: bool) -> Drawn {
        self.episode.views(&mut self.views);
        self.views
            .iter()
            .map(|(name, image)| {
                let d = depth.then(|| {
                    encode::units(&image.depth, DEPTH_UNIT_M)
                        .iter()
                        .flat_map(|u| u.to_le_bytes())
                        .collect()
                });
                (*name, image.rgb.clone(), d)
            })
            .collect()
    }
}

fn to_python(py: Python<'_>, drawn: Drawn) -> PyViews<'_> {
    drawn
        .into_iter()
        .map(|(name, rgb, d)| {
            (
                name,
                PyBytes::new(py, &rgb),
                d.map(|d| PyBytes::new(py, &d)),
            )
        })
        .collect()
}

/// One episode in progress.
#[pyclass(module = "leap_env._native", frozen)]
struct Episode {
    inner: Mutex<Running>,
}

fn floats(bytes: &[u8]) -> PyResult<Vec<f32>> {
    if !bytes.len().is_multiple_of(4) {
        return Err(PyValueError::new_err(
            "an action is little-endian float32 bytes",
        ));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

fn float_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// A step's outcome for Python: `(terminated, truncated, success, failure)`.
type StepTuple = (bool, bool, bool, Option<String>);

fn tuple(step: episode::Step) -> StepTuple {
    (step.terminated, step.truncated, step.success, step.failure)
}

impl Episode {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Running>> {
        self.inner
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the episode failed in an earlier call; reset"))
    }
}

#[pymethods]
impl Episode {
    /// Applies one action (`ACTION_LEN` little-endian float32: six joint
    /// targets in radians, then suction, on above 0.5) over one frame.
    fn step(&self, py: Python<'_>, action: &[u8]) -> PyResult<StepTuple> {
        let action = floats(action)?;
        let mut guard = self.lock()?;
        let running: &mut Running = &mut guard;
        py.detach(|| guarded("stepping", || running.step(&action).map(tuple)))
    }

    /// The robot's state now (`observation.state`), as float32 bytes.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let state = self.lock()?.episode.state();
        Ok(PyBytes::new(py, &float_bytes(&state)))
    }

    /// The cameras' views now: per camera `(name, colour bytes (H, W, 3)
    /// uint8, depth bytes (H, W) uint16 millimetres or None)`.
    #[pyo3(signature = (depth = false))]
    fn views<'py>(&self, py: Python<'py>, depth: bool) -> PyResult<PyViews<'py>> {
        let mut guard = self.lock()?;
        let running: &mut Running = &mut guard;
        let drawn = py.detach(|| guarded("drawing the cameras", || Ok(running.draw(depth))))?;
        Ok(to_python(py, drawn))
    }

    /// The language goal.
    #[getter]
    fn text(&self) -> PyResult<String> {
        Ok(self.lock()?.episode.text().to_string())
    }

    /// The transition id, or None for a whole puzzle.
    #[getter]
    fn transition(&self) -> PyResult<Option<u32>> {
        Ok(match self.lock()?.episode.goal() {
            Goal::Transition(t) => Some(t.0),
            Goal::Puzzle(_) => None,
        })
    }

    /// The state the episode must reach: the transition's next state, or
    /// the puzzle's goal.
    #[getter]
    fn target_state(&self) -> PyResult<u32> {
        let running = self.lock()?;
        Ok(match running.episode.goal() {
            Goal::Transition(t) => {
                running.episode.simulator().machine.transitions[t.0 as usize]
                    .to
                    .0
            }
            Goal::Puzzle(s) => s.0,
        })
    }

    /// The state the classifier sees now, if it is one of the machine's.
    fn seen_state(&self, py: Python<'_>) -> PyResult<Option<u32>> {
        let running = self.lock()?;
        py.detach(|| {
            guarded("classifying", || {
                Ok(running.episode.seen_state().map(|s| s.0))
            })
        })
    }

    /// Steps taken.
    #[getter]
    fn steps(&self) -> PyResult<u32> {
        Ok(self.lock()?.episode.steps())
    }
}

/// Episodes stepped together, each on a thread of its own, without the GIL.
#[pyclass(module = "leap_env._native", frozen)]
struct Batch {
    episodes: Vec<Py<Episode>>,
}

#[pymethods]
impl Batch {
    #[new]
    fn new(episodes: Vec<Py<Episode>>) -> Batch {
        Batch { episodes }
    }

    /// Steps episode k with action k (`len(episodes) * ACTION_LEN` float32
    /// bytes, row k for episode k) and draws its views, each episode on a
    /// thread; per episode `(step, state bytes, views)` as `Episode.step`,
    /// `Episode.state` and `Episode.views` give them. A step's error is
    /// raised once every episode has stepped.
    #[pyo3(signature = (actions, depth = false))]
    #[allow(clippy::type_complexity)] // reason: the tuple is what Python unpacks
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: &[u8],
        depth: bool,
    ) -> PyResult<Vec<(StepTuple, Bound<'py, PyBytes>, PyViews<'py>)>> {
        let actions = floats(actions)?;
        if actions.len() != self.episodes.len() * ACTION_LEN {
            return Err(PyValueError::new_err(format!(
                "{} episodes take {} x {ACTION_LEN} numbers, not {}",
                self.episodes.len(),
                self.episodes.len(),
                actions.len()
            )));
        }
        let mut guards = self
            .episodes
            .iter()
            .map(|e| e.get().lock())
            .collect::<PyResult<Vec<_>>>()?;
        let mut running: Vec<&mut Running> = guards.iter_mut().map(|g| &mut **g).collect();
        type Stepped = (StepTuple, Vec<u8>, Drawn);
        let results: Vec<PyResult<Stepped>> = py.detach(|| {
            std::thread::scope(|scope| {
                let handles: Vec<_> = running
                    .iter_mut()
                    .zip(actions.chunks_exact(ACTION_LEN))
                    .map(|(running, action)| {
                        scope.spawn(move || {
                            guarded("stepping", || {
                                let step = tuple(running.step(action)?);
                                let state = float_bytes(&running.episode.state());
                                Ok((step, state, running.draw(depth)))
                            })
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    .map(|h| {
                        h.join().unwrap_or_else(|_| {
                            Err(PyRuntimeError::new_err(
                                "internal error: a stepping thread panicked",
                            ))
                        })
                    })
                    .collect()
            })
        });
        results
            .into_iter()
            .map(|r| {
                r.map(|(step, state, drawn)| (step, PyBytes::new(py, &state), to_python(py, drawn)))
            })
            .collect()
    }
}

/// The module: `Simulation`, `Episode`, `Batch`, and the action's length.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Simulation>()?;
    m.add_class::<Episode>()?;
    m.add_class::<Batch>()?;
    m.add("ACTION_LEN", ACTION_LEN)?;
    m.add("STATE_LEN", leap_sim::trajectory::STATE_LEN)?;
    Ok(())
}
