//! leap's simulator: a UR5 with a suction gripper over a tabletop (rapier3d),
//! worlds rebuilt from pose dictionaries, a scripted pick-and-place expert and
//! CPU rendering of RGB-D cameras and top-down heightmaps. What a scene *is*
//! (assets, poses, the scene model, the classifier) lives in `leap-scene`,
//! re-exported here. No Zenoh, no Parquet, no tch: the worker and the evaluation
//! both build on it.

pub use leap_scene::{assets, check, classify, kinematics, model, pose, surface};

pub mod collider;

pub mod deflate_rows;
pub mod disk_cache;
pub mod encode;
pub mod episode;
pub mod expert;
pub mod h264;
pub mod primitive;
pub mod profile;
pub mod render;
pub mod runner;
pub mod settling;
pub mod trajectory;
pub mod world;
