//! leap's simulator: a UR5 with a suction gripper over a tabletop (rapier3d), scenes
//! rebuilt from pose dictionaries, a scripted pick-and-place expert, a state
//! classifier and CPU rendering of RGB-D cameras and top-down heightmaps.
//! No Zenoh, no Parquet, no tch: the worker and the evaluation both build on it.

pub mod assets;
pub mod classify;
pub mod expert;
pub mod kinematics;
pub mod pose;
pub mod render;
pub mod runner;
pub mod scene;
