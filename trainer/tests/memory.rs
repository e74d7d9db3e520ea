//! The trainer keeps freed tensor memory mapped (`memory::retain_freed_memory`):
//! training steps of the default model fault in fresh pages under glibc's
//! default settings and next to none with the trainer's. Page-fault counts,
//! not timings, so the machine's load cannot sway it. A test binary of its own
//! without the test harness: the setting is process-wide, and the steps must
//! run on the main thread, as the trainer's do (glibc gives other threads
//! arenas of their own, which it manages differently).

use leap_trainer::config::ModelConfig;
use leap_trainer::data::CHANNELS;
use leap_trainer::memory;
use leap_trainer::model::Transporter;
use leap_trainer::train::Adam;
use tch::{Device, Kind, Tensor, nn};

/// Minor page faults per step over `steps` steps, after three warm-up steps
/// (the heap settles into its size in the first).
fn faults_per_step(steps: u64) -> u64 {
    tch::manual_seed(0);
    let c = ModelConfig::default();
    let vs = nn::VarStore::new(Device::Cpu);
    let net = Transporter::new(&vs.root(), &c, 20);
    let mut adam = Adam::new(&vs);
    let (h, w) = c.image_size();
    let batch = 4;
    let x = Tensor::randn([batch, CHANNELS, h, w], (Kind::Float, Device::Cpu));
    let tokens = Tensor::randint(20, [batch, c.max_words], (Kind::Int64, Device::Cpu));
    let picks: Vec<(i64, i64)> = (0..batch).map(|i| ((i * 37) % h, (i * 11) % w)).collect();
    let places = Tensor::randint(h * w, [batch], (Kind::Int64, Device::Cpu));
    let mut step = || {
        let (a, t) = net.losses(&x, &tokens, &picks, &places);
        adam.backward_step(&(a + t), 1e-3);
    };
    for _ in 0..3 {
        step();
    }
    let before = memory::minor_page_faults().expect("/proc/self/stat");
    for _ in 0..steps {
        step();
    }
    (memory::minor_page_faults().expect("/proc/self/stat") - before) / steps
}

fn main() {
    tch::set_num_threads(1);
    let default = faults_per_step(3);
    assert!(memory::retain_freed_memory(), "glibc refused the settings");
    let retained = faults_per_step(3);
    eprintln!("page faults per step: {default} with glibc's defaults, {retained} retained");
    assert!(
        retained * 10 < default,
        "{retained} faults per step with freed memory retained, {default} without"
    );
    println!("memory: training steps stop faulting in pages ... ok");
}
