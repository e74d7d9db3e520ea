//! CPU rendering: the scene as triangles ([`scene_mesh`]), rasterised with a depth
//! buffer into the three Ravens RealSense views ([`render_camera`]) and, with an
//! orthographic top-down projection, into the heightmap and colour map the
//! Transporter consumes ([`render_heightmap`]). PNG export for both (through
//! [`crate::encode`]).
//!
//! The rasteriser fills each triangle span by span (the pixel centres of a row
//! inside its three edges), testing depth before writing colour, and skips
//! triangles facing away from the view where the mesh's parts are closed; three
//! 640x480 views take about 5 ms on one core, 1.5 ms a view, a third of it
//! allocating and faulting in the fresh images ([`observe_into`] reuses them).
//! `benches/render.rs` times it; `tests/render_reference.rs` compares its images
//! with the rasteriser it replaced.
//!
//! One file per stage: `mesh.rs` (the scene as triangles, each object's
//! meshes within a triangle budget by `simplify.rs`), `raster.rs` (the
//! span rasteriser both projections share), `camera.rs` (perspective RGB-D
//! views over cached backgrounds), `heightmap.rs` (the top-down view); this
//! file puts them together as an [`Observation`].

mod camera;
mod heightmap;
mod mesh;
mod raster;
mod simplify;

use leap_scene::kinematics::Joints;
use leap_scene::model::SceneModel;
use leap_scene::pose::PoseDict;

pub use crate::encode::{png_depth, png_rgb};
pub use camera::{
    BackgroundImage, Camera, Image, Overlay, ravens_cameras, ravens_cameras_at, render_camera,
    render_camera_into, views_into,
};
pub use heightmap::{
    BOUNDS, Heightmap, PIXEL_M, png_height_preview, render_heightmap, render_heightmap_into,
};
pub use mesh::{Mesh, scene_mesh};

/// What the policy sees before an action: the heightmap and colour map, and the
/// three camera views when asked for.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    /// The fused top-down view.
    pub heightmap: Heightmap,
    /// Front, left and right RGB-D images (empty unless requested).
    pub cameras: Vec<(&'static str, Image)>,
}

/// Renders the observation of a scene with the arm at `joints`.
pub fn observe(
    model: &SceneModel,
    poses: &PoseDict,
    joints: &Joints,
    with_cameras: bool,
) -> Observation {
    let mut observation = Observation::default();
    observe_into(model, poses, joints, with_cameras, &mut observation);
    observation
}

/// [`observe`] into `observation`, reusing its images' buffers (a caller
/// rendering one observation after another saves allocating and faulting in
/// some 6 MB each time).
pub fn observe_into(
    model: &SceneModel,
    poses: &PoseDict,
    joints: &Joints,
    with_cameras: bool,
    observation: &mut Observation,
) {
    let mesh = scene_mesh(model, poses, joints);
    if with_cameras {
        let cameras = ravens_cameras();
        observation.cameras.truncate(cameras.len());
        for (k, camera) in cameras.iter().enumerate() {
            if k == observation.cameras.len() {
                observation.cameras.push((camera.name, Image::default()));
            }
            let (name, image) = &mut observation.cameras[k];
            *name = camera.name;
            render_camera_into(&mesh, camera, image);
        }
    } else {
        observation.cameras.clear();
    }
    render_heightmap_into(&mesh, &mut observation.heightmap);
}

impl Observation {
    /// PNG files: `heightmap.png` (16-bit, mm), `heightmap_preview.png` (8-bit),
    /// `colormap.png`, and per camera `NAME_rgb.png` and `NAME_depth.png` (16-bit, mm).
    pub fn pngs(&self) -> Vec<(String, Vec<u8>)> {
        let h = &self.heightmap;
        let mut files = vec![
            (
                "heightmap.png".to_string(),
                png_depth(h.cols, h.rows, &h.height, 1e-3),
            ),
            ("heightmap_preview.png".to_string(), png_height_preview(h)),
            ("colormap.png".to_string(), png_rgb(h.cols, h.rows, &h.rgb)),
        ];
        for (name, image) in &self.cameras {
            files.push((
                format!("{name}_rgb.png"),
                png_rgb(image.width, image.height, &image.rgb),
            ));
            files.push((
                format!("{name}_depth.png"),
                png_depth(image.width, image.height, &image.depth, 1e-3),
            ));
        }
        files
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_encodes() {
        let bytes = png_depth(2, 1, &[0.5, 1.0], 0.001);
        assert_eq!(&bytes[1..4], b"PNG");
    }
}
