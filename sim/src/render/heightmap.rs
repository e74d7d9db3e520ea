//! The orthographic top-down heightmap and colour map the Transporter reads.

use super::mesh::Mesh;
use super::raster::{Setup, pack, unpack, with_colors};

/// Workspace bounds of the heightmap (Ravens): x, y, z ranges in metres.
pub const BOUNDS: [[f64; 2]; 3] = [[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]];
/// Metres per heightmap pixel.
pub const PIXEL_M: f64 = 0.003125;

/// A top-down heightmap and colour map: 320 rows (y) x 160 columns (x).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Heightmap {
    /// Rows (along y).
    pub rows: usize,
    /// Columns (along x).
    pub cols: usize,
    /// Height above the table, metres, row-major.
    pub height: Vec<f32>,
    /// RGB, row-major.
    pub rgb: Vec<u8>,
}

/// Renders the orthographic top-down heightmap: highest point wins; geometry above
/// the workspace's z range (the arm at home) is left out, as Ravens does.
pub fn render_heightmap(mesh: &Mesh) -> Heightmap {
    let mut map = Heightmap::default();
    render_heightmap_into(mesh, &mut map);
    map
}

/// [`render_heightmap`] into `map`, reusing its buffers.
pub fn render_heightmap_into(mesh: &Mesh, map: &mut Heightmap) {
    let cols = ((BOUNDS[0][1] - BOUNDS[0][0]) / PIXEL_M).round() as usize;
    let rows = ((BOUNDS[1][1] - BOUNDS[1][0]) / PIXEL_M).round() as usize;
    map.rows = rows;
    map.cols = cols;
    let height = &mut map.height;
    height.clear();
    height.resize(rows * cols, f32::NEG_INFINITY);
    // Every byte is written below.
    map.rgb.resize(rows * cols * 3, 0);
    with_colors(rows * cols, |color| {
        draw_heightmap(mesh, cols, rows, height, color);
        unpack(color, height, f32::is_finite, &mut map.rgb);
    });
    for v in height {
        *v = if v.is_finite() {
            (*v - BOUNDS[2][0] as f32).max(0.0)
        } else {
            0.0
        };
    }
}

/// Draws `mesh` from above into `height` (highest wins, up to the workspace's
/// top) and `color`, a `cols` x `rows` grid.
fn draw_heightmap(mesh: &Mesh, cols: usize, rows: usize, height: &mut [f32], color: &mut [u32]) {
    let top = BOUNDS[2][1];
    // Seen from above, a closed surface's highest point is on a triangle facing
    // up, so those facing down may be skipped - unless a closed part reaches
    // through the top over the workspace (then its inside shows).
    let through_top = mesh.triangles.iter().any(|t| {
        let (lo, hi) = t
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v.z), hi.max(v.z))
            });
        let over = |axis: usize| {
            t.iter().any(|v| v[axis] >= BOUNDS[axis][0])
                && t.iter().any(|v| v[axis] <= BOUNDS[axis][1])
        };
        lo <= top && hi > top && over(0) && over(1)
    });
    let cull = mesh.closed && !through_top;
    for (i, (tri, rgb)) in mesh.triangles.iter().zip(&mesh.colors).enumerate() {
        if tri.iter().all(|v| v.z > top) {
            continue;
        }
        if cull && mesh.cullable(i) && (tri[1] - tri[0]).cross(&(tri[2] - tri[0])).z < 0.0 {
            continue;
        }
        let screen = tri.map(|v| {
            [
                (v.x - BOUNDS[0][0]) / PIXEL_M,
                (v.y - BOUNDS[1][0]) / PIXEL_M,
            ]
        });
        let Some(t) = Setup::new(screen, tri.map(|v| v.z), cols, rows) else {
            continue;
        };
        let packed = pack(*rgb);
        // Below the top everywhere: no per-pixel test against it.
        let below = tri.iter().all(|v| v.z <= top);
        for y in t.rows[0]..t.rows[1] {
            let (x0, x1) = t.span(y);
            if x0 >= x1 {
                continue;
            }
            let (v0, step) = t.value(x0, y);
            let row = y * cols;
            let heights = &mut height[row + x0..row + x1];
            let colors = &mut color[row + x0..row + x1];
            for (k, (d, c)) in heights.iter_mut().zip(colors.iter_mut()).enumerate() {
                let v = v0 + step * f64::from(k as i32);
                if (below || v <= top) && v as f32 > *d {
                    *d = v as f32;
                    *c = packed;
                }
            }
        }
    }
}

/// An 8-bit preview of heights for people: 0 m black, the workspace top white.
pub fn png_height_preview(map: &Heightmap) -> Vec<u8> {
    let grey: Vec<u8> = map
        .height
        .iter()
        .map(|&h| {
            ((f64::from(h) / BOUNDS[2][1]) * 255.0 * 4.0)
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect();
    crate::encode::png_grey(map.cols, map.rows, &grey)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::mesh::tests::block_mesh;

    #[test]
    fn heightmap_sees_a_block_where_it_is() {
        let map = render_heightmap(&block_mesh(0.5, 0.0, 0.04));
        assert_eq!((map.rows, map.cols), (320, 160));
        let row = ((0.0 - BOUNDS[1][0]) / PIXEL_M) as usize;
        let col = ((0.5 - BOUNDS[0][0]) / PIXEL_M) as usize;
        assert!((map.height[row * map.cols + col] - 0.04).abs() < 1e-6);
        assert_eq!(map.height[0], 0.0);
        let covered = map.height.iter().filter(|&&h| h > 0.03).count();
        let expected = (0.04 / PIXEL_M).powi(2);
        assert!(
            (covered as f64 - expected).abs() < 2.0 * 0.04 / PIXEL_M * 2.0,
            "{covered} vs {expected}"
        );
    }
}
