//! Training speed on a CPU: steps/s of the trainer's Transporter (tch) on a
//! fixed model and batch, against the same model written in PyTorch
//! (`benches/transporter_pytorch.py`) run in the same venv with the same
//! threads; and the loader's samples/s against what a training step consumes.
//! `cargo bench -p leap-trainer --bench train_step` (the figures are kept in
//! docs/BENCHMARKS.md).

use std::path::Path;
use std::time::Instant;

use leap_common::job_file::JobFile;
use leap_sim::render;
use leap_sim::runner::Simulator;
use leap_trainer::config::{ModelConfig, TrainConfig};
use leap_trainer::data::{self, Demo};
use leap_trainer::memory;
use leap_trainer::model::Transporter;
use leap_trainer::train::Adam;
use leap_trainer::vocab::Vocabulary;
use tch::{Device, Kind, Tensor, nn};

const STEPS: u32 = 20;
const ROUNDS: usize = 7;
const WARMUP: u32 = 3;

fn tch_steps_per_second(c: &ModelConfig, batch: i64, vocab: i64) -> f64 {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Transporter::new(&vs.root(), c, vocab);
    let mut adam = Adam::new(&vs);
    let (h, w) = c.image_size();
    let x = Tensor::randn([batch, data::CHANNELS, h, w], (Kind::Float, Device::Cpu));
    let tokens = Tensor::randint(vocab, [batch, c.max_words], (Kind::Int64, Device::Cpu));
    let picks: Vec<(i64, i64)> = (0..batch).map(|i| ((i * 37) % h, (i * 11) % w)).collect();
    let places = Tensor::randint(h * w, [batch], (Kind::Int64, Device::Cpu));
    let mut started = Instant::now();
    for step in 0..WARMUP + STEPS {
        if step == WARMUP {
            started = Instant::now();
        }
        let (a, t) = net.losses(&x, &tokens, &picks, &places);
        adam.backward_step(&(a + t), 1e-3);
    }
    f64::from(STEPS) / started.elapsed().as_secs_f64()
}

/// glibc's environment names for the settings `memory::retain_freed_memory`
/// makes in the trainer, so PyTorch can be measured with them too.
fn retained_env() -> [(&'static str, String); 2] {
    [
        ("MALLOC_MMAP_THRESHOLD_", memory::MMAP_THRESHOLD.to_string()),
        ("MALLOC_TRIM_THRESHOLD_", memory::TRIM_THRESHOLD.to_string()),
    ]
}

fn pytorch_steps_per_second(
    c: &ModelConfig,
    batch: i64,
    vocab: i64,
    threads: i32,
    retained: bool,
) -> Option<f64> {
    let python = std::env::var_os("VIRTUAL_ENV")
        .map(|v| Path::new(&v).join("bin/python"))
        .unwrap_or_else(|| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/transporter_pytorch.py");
    let mut command = std::process::Command::new(python);
    if retained {
        command.envs(retained_env());
    }
    let out = command
        .arg(script)
        .args([
            "--scale",
            &c.scale.to_string(),
            "--width",
            &c.width.to_string(),
        ])
        .args([
            "--depth",
            &c.depth.to_string(),
            "--crop",
            &c.crop.to_string(),
        ])
        .args([
            "--features",
            &c.features.to_string(),
            "--batch",
            &batch.to_string(),
        ])
        .args(["--vocab", &vocab.to_string(), "--steps", &STEPS.to_string()])
        .args([
            "--warmup",
            &WARMUP.to_string(),
            "--threads",
            &threads.to_string(),
        ])
        .output()
        .ok()?;
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("steps/s: ")?.trim().parse().ok())
}

/// Demos rendered from Hanoi scenes, as a dataset would hold them.
fn demos(n: u64) -> Vec<Demo> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../jobs/hanoi.toml");
    let sim = Simulator::new(&JobFile::load(&path, &[]).expect("hanoi")).expect("simulator");
    (0..n)
        .map(|seed| {
            let t = &sim.machine.transitions[seed as usize % sim.machine.transitions.len()];
            let world = sim.world(&sim.spawn(t.from, seed).expect("spawns"));
            let h = render::observe(&sim.model, &world.poses(&sim.model), &world.joints, false)
                .heightmap;
            let action = sim.expert_action(t.id, &world).expect("an action");
            Demo {
                colormap_png: render::png_rgb(h.cols, h.rows, &h.rgb),
                heightmap_png: render::png_depth(h.cols, h.rows, &h.height, 1e-3),
                goal: t.goal.clone(),
                pick: [action.pick[0], action.pick[1], action.pick_yaw],
                place: [action.place[0], action.place[1], action.place_yaw],
                seed: seed as i64,
            }
        })
        .collect()
}

fn main() {
    // As the trainer binary does.
    let retained = memory::retain_freed_memory();
    let c = ModelConfig::default();
    let batch = 8;
    let vocab = 20;
    let threads = tch::get_num_threads();
    // Set explicitly, as the Python side does: libtorch's default leaves its
    // intra-op pool uninitialised for this thread.
    tch::set_num_threads(threads);
    println!(
        "model: scale {} ({}x{}), width {}, depth {}, crop {}, {} rotation(s); batch {batch}; {threads} threads",
        c.scale,
        c.image_size().0,
        c.image_size().1,
        c.width,
        c.depth,
        c.crop,
        c.rotations
    );
    // Interleaved rounds, medians: this machine's speed drifts over a minute.
    // The ratio is taken per round (the two runs of a round see the same
    // machine) and its median reported.
    // PyTorch runs twice a round: as it ships, and with the trainer's
    // allocator settings (glibc reads them from the environment).
    let (mut tch_runs, mut py_runs, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    let (mut py_retained_runs, mut retained_ratios) = (Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        let ours = tch_steps_per_second(&c, batch, vocab);
        tch_runs.push(ours);
        let py = pytorch_steps_per_second(&c, batch, vocab, threads, false);
        let py_retained = pytorch_steps_per_second(&c, batch, vocab, threads, true);
        if let (Some(py), Some(py_retained)) = (py, py_retained) {
            py_runs.push(py);
            ratios.push(ours / py);
            py_retained_runs.push(py_retained);
            retained_ratios.push(ours / py_retained);
            println!(
                "  round: tch {ours:.3}, PyTorch {py:.3} ({:.2}x), PyTorch with the trainer's allocator settings {py_retained:.3} steps/s ({:.2}x)",
                ours / py,
                ours / py_retained
            );
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let ours = median(tch_runs);
    println!(
        "tch (this trainer)   {ours:.3} steps/s (median of {ROUNDS}; allocator settings {})",
        if retained { "on" } else { "refused" }
    );
    if py_runs.is_empty() {
        println!(
            "PyTorch (same model) not run: no python with torch (source scripts/torch-env.sh)"
        );
    } else {
        let n = py_runs.len();
        println!(
            "PyTorch (same model) {:.3} steps/s (median of {n})  -> tch is {:.2}x PyTorch's speed (median of per-round ratios)",
            median(py_runs),
            median(ratios)
        );
        println!(
            "PyTorch, same allocator settings {:.3} steps/s (median of {n})  -> tch is {:.2}x",
            median(py_retained_runs),
            median(retained_ratios)
        );
    }
    let demos = demos(64);
    let words: Vec<&str> = demos.iter().map(|d| d.goal.as_str()).collect();
    let vocab = Vocabulary::of(words);
    let pool: Vec<usize> = (0..demos.len()).collect();
    let train = TrainConfig {
        batch: batch as usize,
        ..TrainConfig::default()
    };
    let started = Instant::now();
    let batches = 20u64;
    for step in 0..batches {
        std::hint::black_box(
            data::batch_of(step, &demos, &pool, &vocab, &c, &train).expect("a batch"),
        );
    }
    let per_thread = (batches * batch as u64) as f64 / started.elapsed().as_secs_f64();
    let demand = ours * batch as f64;
    println!(
        "loader: {per_thread:.0} samples/s per thread (PNG decode, downscale, SE(2) augmentation); the step consumes {demand:.0} samples/s: {:.1}x headroom per thread",
        per_thread / demand
    );
}
