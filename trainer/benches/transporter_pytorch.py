"""The trainer's Transporter, written in PyTorch, for the speed comparison in
`cargo bench -p leap-trainer --bench train_step` (which runs this script with
the tests venv's python and the same sizes). Same layers, same losses, same
FFT correlation, Adam; synthetic inputs. Prints `steps/s: X`."""

import argparse
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Unet(nn.Module):
    def __init__(self, c, out):
        super().__init__()
        w = c.width
        self.stem = nn.Conv2d(6, w, 3, padding=1)
        self.down = nn.ModuleList(nn.Conv2d(w << s, w << (s + 1), 3, stride=2, padding=1) for s in range(c.depth))
        self.up = nn.ModuleList(nn.Conv2d(w << (s + 1), w << s, 3, padding=1) for s in range(c.depth))
        self.film = nn.ModuleList(nn.Linear(c.lang_dim, w << s) for s in range(c.depth + 1))
        self.head = nn.Conv2d(w, out, 1)

    def forward(self, x, lang):
        def scale(h, s):
            return h * (torch.tanh(self.film[s](lang)) + 1.0)[:, :, None, None]
        skips = [F.relu(self.stem(x))]
        for d in self.down:
            skips.append(F.relu(d(skips[-1])))
        depth = len(self.down)
        h = scale(skips[depth], depth)
        for s in reversed(range(depth)):
            up = F.interpolate(h, size=skips[s].shape[2:], mode="nearest")
            h = scale(F.relu(self.up[s](up)) + skips[s], s)
        return self.head(h)


def correlate(key, kernels, h, w, c):
    half = c // 2
    ph, pw = h + c, w + c
    key_p = F.pad(key, (half, half, half, half))
    kernel_p = F.pad(kernels, (0, pw - c, 0, ph - c))
    kf = torch.fft.rfft2(key_p).unsqueeze(1)
    qf = torch.fft.rfft2(kernel_p)
    out = torch.fft.irfft2((kf * qf.conj()).sum(2), s=(ph, pw))
    return out[:, :, :h, :w]


class Transporter(nn.Module):
    def __init__(self, c, vocab):
        super().__init__()
        self.c = c
        self.words = nn.Embedding(vocab, c.word_dim)
        self.lang = nn.Linear(c.max_words * c.word_dim, c.lang_dim)
        self.attention = Unet(c, 1)
        self.key = Unet(c, c.features)
        self.query = Unet(c, c.features)

    def losses(self, x, tokens, picks, places):
        c = self.c
        b, _, h, w = x.shape
        lang = F.relu(self.lang(self.words(tokens).reshape(b, -1)))
        pick_logits = self.attention(x, lang).reshape(b, -1)
        targets = picks[:, 0] * w + picks[:, 1]
        attention = F.cross_entropy(pick_logits, targets)
        key = self.key(x, lang)
        half = c.crop // 2
        padded = F.pad(x, (half, half, half, half))
        crops = torch.stack([padded[i, :, r:r + c.crop, q:q + c.crop] for i, (r, q) in enumerate(picks.tolist())])
        kernels = self.query(crops, lang).reshape(b, 1, c.features, c.crop, c.crop)
        logits = correlate(key, kernels, h, w, c.crop) / math.sqrt(c.features * c.crop * c.crop)
        transport = F.cross_entropy(logits.reshape(b, -1), places)
        return attention, transport


def main():
    p = argparse.ArgumentParser()
    for name, default in [("scale", 2), ("width", 16), ("depth", 3), ("crop", 32), ("features", 8),
                          ("word_dim", 16), ("lang_dim", 64), ("max_words", 16), ("vocab", 20),
                          ("batch", 8), ("steps", 20), ("warmup", 3), ("threads", 2)]:
        p.add_argument("--" + name, type=int, default=default)
    c = p.parse_args()
    torch.set_num_threads(c.threads)
    torch.manual_seed(0)
    h, w = 320 // c.scale, 160 // c.scale
    net = Transporter(c, c.vocab)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x = torch.randn(c.batch, 6, h, w)
    tokens = torch.randint(0, c.vocab, (c.batch, c.max_words))
    picks = torch.stack([torch.randint(0, h, (c.batch,)), torch.randint(0, w, (c.batch,))], 1)
    places = torch.randint(0, h * w, (c.batch,))
    for step in range(c.warmup + c.steps):
        if step == c.warmup:
            started = time.perf_counter()
        a, t = net.losses(x, tokens, picks, places)
        opt.zero_grad()
        (a + t).backward()
        opt.step()
    print(f"steps/s: {c.steps / (time.perf_counter() - started):.3f}")


if __name__ == "__main__":
    main()
