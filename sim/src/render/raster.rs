//! The span rasteriser both projections share: near-plane clipping, triangle
//! set-up (rows, spans, an affine attribute) and the thread's colour buffer.

use std::cell::RefCell;

use nalgebra::Vector3;

/// Clips a camera-frame triangle against the near plane (Sutherland-Hodgman): the
/// polygon (up to four corners) and its length.
pub(super) fn clip_near(tri: &[Vector3<f64>; 3], near: f64) -> ([Vector3<f64>; 4], usize) {
    let mut out = [Vector3::zeros(); 4];
    let mut n = 0;
    for i in 0..3 {
        let (a, b) = (tri[i], tri[(i + 1) % 3]);
        let (ina, inb) = (a.z >= near, b.z >= near);
        if ina {
            out[n] = a;
            n += 1;
        }
        if ina != inb {
            let t = (near - a.z) / (b.z - a.z);
            out[n] = a + (b - a) * t;
            n += 1;
        }
    }
    (out, n)
}

/// A screen-space triangle set up for rasterising: its pixel rows and, per row,
/// the span of pixel centres inside all three edges; an attribute (depth or
/// height) that is affine in screen space, as a plane through its vertices.
pub(super) struct Setup {
    p0: [f64; 2],
    /// Per edge not parallel to x, the pixel-centre bound along x of a row at
    /// `py`, `x = c0 + c1 py`, and whether it bounds from below.
    bounds: [(f64, f64, bool); 3],
    n_bounds: usize,
    /// Per edge parallel to x: inside where `s (py - ay) >= 0`.
    flats: [(f64, f64); 3],
    n_flats: usize,
    pub(super) rows: [usize; 2],
    cols: [usize; 2],
    /// The attribute: `value(px, py) = v0 + ax (px - p0x) + ay (py - p0y)`.
    plane: [f64; 3],
}

/// `ceil(v)` of a non-negative `v` without the libm call.
#[inline]
fn ceil_non_negative(v: f64) -> usize {
    let t = v as usize;
    t + usize::from((t as f64) < v)
}

impl Setup {
    /// `None` when it is degenerate or covers no pixel centre of the `width` x `height` grid.
    pub(super) fn new(
        p: [[f64; 2]; 3],
        value: [f64; 3],
        width: usize,
        height: usize,
    ) -> Option<Setup> {
        let area =
            (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[2][0] - p[0][0]) * (p[1][1] - p[0][1]);
        if area.abs() < 1e-12 {
            return None;
        }
        let (lo_x, hi_x) = (
            p[0][0].min(p[1][0]).min(p[2][0]),
            p[0][0].max(p[1][0]).max(p[2][0]),
        );
        let (lo_y, hi_y) = (
            p[0][1].min(p[1][1]).min(p[2][1]),
            p[0][1].max(p[1][1]).max(p[2][1]),
        );
        // The same bounding box as a per-pixel loop, in whole pixels.
        let clamp = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
        let cols = [clamp(lo_x.floor(), width), clamp(hi_x.ceil(), width)];
        let rows = [clamp(lo_y.floor(), height), clamp(hi_y.ceil(), height)];
        if cols[0] >= cols[1] || rows[0] >= rows[1] {
            return None;
        }
        let s = area.signum();
        let mut setup = Setup {
            p0: p[0],
            bounds: [(0.0, 0.0, false); 3],
            n_bounds: 0,
            flats: [(0.0, 0.0); 3],
            n_flats: 0,
            rows,
            cols,
            plane: [0.0; 3],
        };
        for (a, b) in [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])] {
            // Inside: s ((bx - ax) (py - ay) - (by - ay) (px - ax)) >= 0.
            let (dx, dy) = (s * (b[0] - a[0]), s * (b[1] - a[1]));
            if dy == 0.0 {
                setup.flats[setup.n_flats] = (dx, a[1]);
                setup.n_flats += 1;
            } else {
                // px = ax + dx / dy (py - ay), pixel x = px - 0.5; from below when dy < 0.
                let c1 = dx / dy;
                setup.bounds[setup.n_bounds] = (a[0] - c1 * a[1] - 0.5, c1, dy < 0.0);
                setup.n_bounds += 1;
            }
        }
        let (d1, d2) = (
            [value[1] - value[0], p[1][0] - p[0][0], p[1][1] - p[0][1]],
            [value[2] - value[0], p[2][0] - p[0][0], p[2][1] - p[0][1]],
        );
        setup.plane = [
            value[0],
            (d1[0] * d2[2] - d2[0] * d1[2]) / area,
            (d2[0] * d1[1] - d1[0] * d2[1]) / area,
        ];
        Some(setup)
    }

    /// Pixel centres `x0..x1` of row `y` inside the triangle (empty: `x0 >= x1`).
    #[inline]
    pub(super) fn span(&self, y: usize) -> (usize, usize) {
        let py = y as f64 + 0.5;
        for &(dx, ay) in &self.flats[..self.n_flats] {
            if dx * (py - ay) < 0.0 {
                return (0, 0);
            }
        }
        // Bounds on pixel x, both inclusive.
        let (mut lo, mut hi) = (self.cols[0] as f64, self.cols[1] as f64 - 1.0);
        for &(c0, c1, below) in &self.bounds[..self.n_bounds] {
            let x = c0 + c1 * py;
            if below {
                lo = lo.max(x);
            } else {
                hi = hi.min(x);
            }
        }
        if hi < lo {
            return (0, 0);
        }
        // Both are within [0, width) here: casts truncate, i.e. floor.
        (ceil_non_negative(lo), hi as usize + 1)
    }

    /// The attribute at the centre of pixel (`x`, `y`) and its step per pixel along x.
    #[inline]
    pub(super) fn value(&self, x: usize, y: usize) -> (f64, f64) {
        let [v0, ax, ay] = self.plane;
        (
            v0 + ax * (x as f64 + 0.5 - self.p0[0]) + ay * (y as f64 + 0.5 - self.p0[1]),
            ax,
        )
    }
}

/// A colour packed into a pixel word.
pub(super) fn pack(c: [u8; 3]) -> u32 {
    u32::from_le_bytes([c[0], c[1], c[2], 0])
}

thread_local! {
    /// Packed colour per pixel, kept between renders on a thread (fresh pages
    /// cost more than the drawing): read only where the depth buffer says a
    /// triangle was drawn, so it is never cleared.
    static COLORS: RefCell<Vec<u32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with the thread's colour buffer of `n` pixels (stale contents).
pub(super) fn with_colors<R>(n: usize, f: impl FnOnce(&mut [u32]) -> R) -> R {
    COLORS.with_borrow_mut(|colors| {
        if colors.len() < n {
            colors.resize(n, 0);
        }
        f(&mut colors[..n])
    })
}

/// Packed colours to RGB bytes in `rgb`, black where `drawn(value)` is false.
pub(super) fn unpack(colors: &[u32], values: &[f32], drawn: impl Fn(f32) -> bool, rgb: &mut [u8]) {
    assert!(values.len() == colors.len() && rgb.len() == colors.len() * 3);
    let word = |c: u32, v: f32| if drawn(v) { c & 0xff_ffff } else { 0 };
    // Four pixels into twelve bytes at a time.
    let mut out = rgb.chunks_exact_mut(12);
    let (mut c, mut v) = (colors.chunks_exact(4), values.chunks_exact(4));
    for ((out, c), v) in (&mut out).zip(&mut c).zip(&mut v) {
        let (a, b) = (word(c[0], v[0]), word(c[1], v[1]));
        let (c, d) = (word(c[2], v[2]), word(c[3], v[3]));
        out[..4].copy_from_slice(&(a | b << 24).to_le_bytes());
        out[4..8].copy_from_slice(&(b >> 8 | c << 16).to_le_bytes());
        out[8..].copy_from_slice(&(c >> 16 | d << 8).to_le_bytes());
    }
    let rest = out.into_remainder().chunks_exact_mut(3);
    for ((out, &c), &v) in rest.zip(c.remainder()).zip(v.remainder()) {
        out.copy_from_slice(&word(c, v).to_le_bytes()[..3]);
    }
}
