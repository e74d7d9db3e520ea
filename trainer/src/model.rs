//! A language-conditioned Transporter in CLIPort's spirit, on tch.
//!
//! - Attention: a fully convolutional encoder-decoder over the 6-channel input
//!   gives one logit per pixel; the softmax is the pick distribution.
//! - Transport: a key network over the whole input and a query network over
//!   the crop around the pick, turned into `rotations` orientations; the
//!   cross-correlation of each turned query with the key, computed with FFTs,
//!   gives `rotations x H x W` place logits.
//! - Language: the goal's words are embedded (learned, in order) into one
//!   vector that scales every decoder stage's features (FiLM-like:
//!   `x * (1 + W lang)`), in all three networks.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::config::ModelConfig;
use crate::data::CHANNELS;

/// An encoder-decoder with skip connections and language-scaled decoder stages.
#[derive(Debug)]
struct Unet {
    stem: nn::Conv2D,
    down: Vec<nn::Conv2D>,
    up: Vec<nn::Conv2D>,
    film: Vec<nn::Linear>,
    head: nn::Conv2D,
}

/// PyTorch's default initialisation (uniform within 1/sqrt(fan in)), so that
/// the same architecture starts from the same distribution in both.
fn uniform(fan_in: i64) -> nn::Init {
    let b = 1.0 / (fan_in as f64).sqrt();
    nn::Init::Uniform { lo: -b, up: b }
}

fn conv(p: nn::Path, i: i64, o: i64, stride: i64) -> nn::Conv2D {
    nn::conv2d(
        p,
        i,
        o,
        3,
        nn::ConvConfig {
            stride,
            padding: 1,
            ws_init: uniform(i * 9),
            bs_init: uniform(i * 9),
            ..Default::default()
        },
    )
}

fn linear(p: nn::Path, i: i64, o: i64) -> nn::Linear {
    nn::linear(
        p,
        i,
        o,
        nn::LinearConfig {
            ws_init: uniform(i),
            bs_init: Some(uniform(i)),
            bias: true,
        },
    )
}

impl Unet {
    fn new(p: &nn::Path, c: &ModelConfig, out: i64) -> Unet {
        let w = c.width;
        let stem = conv(p / "stem", CHANNELS, w, 1);
        let mut down = Vec::new();
        let mut up = Vec::new();
        let mut film = Vec::new();
        for s in 0..c.depth {
            let (a, b) = (w << s, w << (s + 1));
            down.push(conv(p / format!("down{s}"), a, b, 2));
            up.push(conv(p / format!("up{s}"), b, a, 1));
        }
        // One scaling per decoder stage, the bottleneck included.
        for s in 0..=c.depth {
            film.push(linear(p / format!("film{s}"), c.lang_dim, w << s));
        }
        let head = nn::conv2d(
            p / "head",
            w,
            out,
            1,
            nn::ConvConfig {
                ws_init: uniform(w),
                bs_init: uniform(w),
                ..Default::default()
            },
        );
        Unet {
            stem,
            down,
            up,
            film,
            head,
        }
    }

    fn forward(&self, x: &Tensor, lang: &Tensor) -> Tensor {
        let scale = |h: &Tensor, s: usize| {
            let f = self.film[s].forward(lang);
            h * (f.tanh() + 1.0).unsqueeze(-1).unsqueeze(-1)
        };
        let mut skips = vec![self.stem.forward(x).relu()];
        for d in &self.down {
            let h = d.forward(skips.last().expect("a stage")).relu();
            skips.push(h);
        }
        let depth = self.down.len();
        let mut h = scale(&skips[depth], depth);
        for s in (0..depth).rev() {
            let skip = &skips[s];
            let size = skip.size();
            let up = h.upsample_nearest2d([size[2], size[3]], None, None);
            h = scale(&(self.up[s].forward(&up).relu() + skip), s);
        }
        self.head.forward(&h)
    }
}

/// The policy network.
#[derive(Debug)]
pub struct Transporter {
    words: nn::Embedding,
    lang: nn::Linear,
    attention: Unet,
    key: Unet,
    query: Unet,
    config: ModelConfig,
}

impl Transporter {
    /// A fresh network in `vs` for a vocabulary of `vocab` ids.
    pub fn new(vs: &nn::Path, config: &ModelConfig, vocab: i64) -> Transporter {
        Transporter {
            words: nn::embedding(vs / "words", vocab, config.word_dim, Default::default()),
            lang: linear(
                vs / "lang",
                config.max_words * config.word_dim,
                config.lang_dim,
            ),
            attention: Unet::new(&(vs / "attention"), config, 1),
            key: Unet::new(&(vs / "key"), config, config.features),
            query: Unet::new(&(vs / "query"), config, config.features),
            config: config.clone(),
        }
    }

    /// The goal vector of `[B, L]` word ids.
    pub fn language(&self, tokens: &Tensor) -> Tensor {
        let b = tokens.size()[0];
        self.lang
            .forward(&self.words.forward(tokens).reshape([b, -1]))
            .relu()
    }

    /// Pick logits `[B, H * W]`.
    pub fn attention(&self, input: &Tensor, lang: &Tensor) -> Tensor {
        let b = input.size()[0];
        self.attention.forward(input, lang).reshape([b, -1])
    }

    /// Crops `[B, 6, c, c]` around `picks` (row, col), zero-padded at the borders.
    fn crops(&self, input: &Tensor, picks: &[(i64, i64)]) -> Tensor {
        let c = self.config.crop;
        let half = c / 2;
        let padded = input.constant_pad_nd([half, half, half, half]);
        let crops: Vec<Tensor> = picks
            .iter()
            .enumerate()
            .map(|(i, &(r, col))| padded.get(i as i64).narrow(1, r, c).narrow(2, col, c))
            .collect();
        Tensor::stack(&crops, 0)
    }

    /// The crops turned into every rotation: `[B * k, 6, c, c]`, rotation-major
    /// within each sample. Rotation `i` turns the crop by `i * 2 pi / k`.
    fn rotated(&self, crops: &Tensor) -> Tensor {
        let k = self.config.rotations;
        let size = crops.size();
        let (b, c) = (size[0], size[2]);
        if k == 1 {
            return crops.shallow_clone();
        }
        let device = crops.device();
        let angles: Vec<f32> = (0..k)
            .map(|i| (i as f64 * std::f64::consts::TAU / k as f64) as f32)
            .collect();
        let theta: Vec<f32> = angles
            .iter()
            .flat_map(|&a| [a.cos(), -a.sin(), 0.0, a.sin(), a.cos(), 0.0])
            .collect();
        let theta = Tensor::from_slice(&theta)
            .reshape([1, k, 2, 3])
            .expand([b, k, 2, 3], false)
            .reshape([b * k, 2, 3])
            .to_device(device);
        let repeated = crops
            .unsqueeze(1)
            .expand([b, k, CHANNELS, c, c], false)
            .reshape([b * k, CHANNELS, c, c]);
        let grid = Tensor::affine_grid_generator(&theta, [b * k, CHANNELS, c, c], false);
        // Nearest: heights stay heights.
        repeated.grid_sampler(&grid, 1, 0, false)
    }

    /// Place logits `[B, k * H * W]` for picks at `picks`.
    pub fn transport(&self, input: &Tensor, lang: &Tensor, picks: &[(i64, i64)]) -> Tensor {
        let k = self.config.rotations;
        let size = input.size();
        let (b, h, w) = (size[0], size[2], size[3]);
        let c = self.config.crop;
        let f = self.config.features;
        let key = self.key.forward(input, lang);
        let crops = self.rotated(&self.crops(input, picks));
        let lang_k = lang
            .unsqueeze(1)
            .expand([b, k, self.config.lang_dim], false)
            .reshape([b * k, self.config.lang_dim]);
        let kernels = self.query.forward(&crops, &lang_k).reshape([b, k, f, c, c]);
        // Scaled as a dot product of f * c * c terms, so that logits start near 1.
        let scale = ((f * c * c) as f64).sqrt();
        (correlate(&key, &kernels, h, w, c) / scale).reshape([b, -1])
    }

    /// Both heads' losses on a batch: (attention, transport) cross-entropies.
    pub fn losses(
        &self,
        input: &Tensor,
        tokens: &Tensor,
        picks: &[(i64, i64)],
        places: &Tensor,
    ) -> (Tensor, Tensor) {
        let lang = self.language(tokens);
        let (_, cols) = self.config.image_size();
        let pick_targets: Vec<i64> = picks.iter().map(|&(r, c)| r * cols + c).collect();
        let pick_targets = Tensor::from_slice(&pick_targets).to_device(input.device());
        let attention = cross_entropy(&self.attention(input, &lang), &pick_targets);
        let transport = cross_entropy(&self.transport(input, &lang, picks), places);
        (attention, transport)
    }

    /// The most likely pick (row, col), then the most likely place (rotation,
    /// row, col) for it, for one input `[1, 6, H, W]`.
    pub fn act(&self, input: &Tensor, tokens: &Tensor) -> ((i64, i64), (i64, i64, i64)) {
        let (rows, cols) = self.config.image_size();
        let lang = self.language(tokens);
        let p = self
            .attention(input, &lang)
            .argmax(-1, false)
            .int64_value(&[0]);
        let pick = (p / cols, p % cols);
        let q = self
            .transport(input, &lang, &[pick])
            .argmax(-1, false)
            .int64_value(&[0]);
        let plane = rows * cols;
        (pick, (q / plane, (q % plane) / cols, q % cols))
    }
}

/// Cross-correlation of `key` `[B, F, H, W]` with kernels `[B, k, F, c, c]`,
/// centred: output `[B, k, H, W]`, where `out[i, j]` sums
/// `key[i + u - c/2, j + v - c/2] * kernel[u, v]`. By FFT on the key padded by
/// c/2 (no wrap-around): a direct convolution with per-sample kernels costs
/// ~100x more on a CPU.
pub fn correlate(key: &Tensor, kernels: &Tensor, h: i64, w: i64, c: i64) -> Tensor {
    let half = c / 2;
    let (ph, pw) = (h + c, w + c);
    let key_p = key.constant_pad_nd([half, half, half, half]);
    let kernel_p = kernels.constant_pad_nd([0, pw - c, 0, ph - c]);
    let kf = key_p
        .fft_rfft2(None::<&[i64]>, [-2, -1], "backward")
        .unsqueeze(1);
    let qf = kernel_p.fft_rfft2(None::<&[i64]>, [-2, -1], "backward");
    let prod = (kf * qf.conj()).sum_dim_intlist([2i64].as_slice(), false, None::<Kind>);
    let out = prod.fft_irfft2(Some([ph, pw].as_slice()), [-2, -1], "backward");
    out.narrow(2, 0, h).narrow(3, 0, w)
}

/// Mean cross-entropy of `[B, N]` logits against class indices, in one fused op.
fn cross_entropy(logits: &Tensor, targets: &Tensor) -> Tensor {
    logits.cross_entropy_loss::<Tensor>(targets, None, tch::Reduction::Mean, -100, 0.0)
}

/// The device `auto` resolves to.
pub fn device(choice: &str) -> anyhow::Result<Device> {
    match choice {
        "auto" => Ok(Device::cuda_if_available()),
        "cpu" => Ok(Device::Cpu),
        "cuda" => {
            anyhow::ensure!(
                tch::Cuda::is_available(),
                "--device cuda, but libtorch sees no CUDA device"
            );
            Ok(Device::Cuda(0))
        }
        other => anyhow::bail!("--device {other}: use auto, cpu or cuda"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fft_correlation_matches_a_direct_one() {
        tch::manual_seed(1);
        let (h, w, c, f) = (12i64, 10i64, 4i64, 3i64);
        let key = Tensor::randn([1, f, h, w], (Kind::Float, Device::Cpu));
        let kernel = Tensor::randn([1, 1, f, c, c], (Kind::Float, Device::Cpu));
        let fast = correlate(&key, &kernel, h, w, c);
        // Direct: the kernel's centre at (i, j).
        let padded = key.constant_pad_nd([c / 2, c / 2, c / 2, c / 2]);
        let direct = padded.conv2d(&kernel.get(0), None::<Tensor>, [1, 1], [0, 0], [1, 1], 1);
        let direct = direct.narrow(2, 0, h).narrow(3, 0, w);
        let diff = (fast.get(0) - direct.get(0)).abs().max().double_value(&[]);
        assert!(diff < 1e-4, "FFT and direct correlation differ by {diff}");
    }
}
